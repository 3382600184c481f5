"""The linear-quadratic pieces LQR, iLQR and mpc's ilqr planner share: the Riccati recursion, and
iLQR's backward pass and regularization (Tassa, Erez and Todorov 2012) on Gauss-Newton's cost
derivatives of quadratic residual costs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from algorithms.common.interface import TrialShape

RICCATI_ITERATIONS = 100_000
RICCATI_TOLERANCE = 1e-12  # relative change of P that ends the iteration


def riccati(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, steps: int = 0
) -> tuple[np.ndarray, np.ndarray, float]:
    """(K, P, residual): with `steps` 0, the gain and solution of the discrete algebraic Riccati
    equation by fixed-point iteration; else the gain of the first of `steps` control steps (the
    terminal cost Q) and the cost-to-go P it weighs the next state by. The residual is how far P is
    from the equation's fixed point."""
    P = Q.copy()
    for _ in range(steps - 1 if steps else RICCATI_ITERATIONS):
        BtP = B.T @ P
        gain = np.linalg.solve(R + BtP @ B, BtP @ A)
        following = Q + A.T @ P @ A - A.T @ P @ B @ gain
        done = np.abs(following - P).max() <= RICCATI_TOLERANCE * max(1.0, np.abs(following).max())
        P = following
        if done and not steps:
            break
    BtP = B.T @ P
    K = -np.linalg.solve(R + BtP @ B, BtP @ A)
    residual = float(np.abs(Q + A.T @ P @ A + A.T @ P @ B @ K - P).max())
    return K, P, residual


def step_sizes(count: int, plan_itself: bool = False) -> np.ndarray:
    """A line search's step sizes, 1 down to 1e-3 (Tassa et al.'s), after 0 (the plan itself) where asked."""
    sizes = 10.0 ** np.linspace(0.0, -3.0, count)
    return np.concatenate([[0.0], sizes]) if plan_itself else sizes


# A tracking character's free joint leads its state's tangent: x, y, z, then its rotation about its own x, y, z.
ROOT_TRANSLATION = [0, 1, 2]
ROOT_DRIFT = [0, 1, 5]  # where it stands on the floor and which way it faces


def quadratic_costs(
    shape: TrialShape, position: float, velocity: float, action: float
) -> tuple[np.ndarray, np.ndarray]:
    """The diagonals of Q (on the state's tangent: `position` on its nv position entries, `velocity`
    on the velocities and activations) and R."""
    q = np.full(2 * shape.state.nv + shape.state.na, velocity)
    q[: shape.state.nv] = position
    return q, np.full(shape.act_dim, action)


def trajectory_cost(residuals: np.ndarray, actions: np.ndarray, q: np.ndarray, r: np.ndarray, qf: np.ndarray) -> float:
    running = 0.5 * np.einsum("ti,i,ti->", residuals[:-1], q, residuals[:-1])
    effort = 0.5 * np.einsum("ti,i,ti->", actions, r, actions)
    return float(running + effort + 0.5 * residuals[-1] @ (qf * residuals[-1]))


@dataclass(frozen=True)
class Backward:
    k: np.ndarray  # (N, nu) feedforward
    K: np.ndarray  # (N, nu, n) feedback
    dV: tuple[float, float]  # the expected change's terms: alpha dV_1 + alpha^2 dV_2


def backward_pass(
    A: np.ndarray,
    B: np.ndarray,
    residuals: np.ndarray,
    actions: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    qf: np.ndarray,
    mu: float,
) -> Backward | None:
    """Tassa et al. 2012's backward pass (their eq. 10 and 11) on Gauss-Newton's cost derivatives;
    None where a regularized Q_uu is not positive definite."""
    steps, nu, n = B.shape[0], B.shape[2], A.shape[1]
    V_x, V_xx = qf * residuals[-1], np.diag(qf)
    k, K = np.empty((steps, nu)), np.empty((steps, nu, n))
    dV1 = dV2 = 0.0
    for t in reversed(range(steps)):
        At, Bt = A[t], B[t]
        Q_x = q * residuals[t] + At.T @ V_x
        Q_u = r * actions[t] + Bt.T @ V_x
        Q_xx = np.diag(q) + At.T @ V_xx @ At
        Q_uu = np.diag(r) + Bt.T @ V_xx @ Bt
        Q_ux = Bt.T @ V_xx @ At
        V_reg = V_xx + mu * np.eye(n)
        Q_uu_reg = np.diag(r) + Bt.T @ V_reg @ Bt
        Q_ux_reg = Bt.T @ V_reg @ At
        try:
            L = np.linalg.cholesky(Q_uu_reg)
        except np.linalg.LinAlgError:
            return None
        solve = np.linalg.solve  # through the Cholesky factor: L L' x = b
        kK = -solve(L.T, solve(L, np.column_stack([Q_u, Q_ux_reg])))
        k[t], K[t] = kK[:, 0], kK[:, 1:]
        dV1 += float(k[t] @ Q_u)
        dV2 += float(0.5 * k[t] @ Q_uu @ k[t])
        V_x = Q_x + K[t].T @ Q_uu @ k[t] + K[t].T @ Q_u + Q_ux.T @ k[t]
        V_xx = Q_xx + K[t].T @ Q_uu @ K[t] + K[t].T @ Q_ux + Q_ux.T @ K[t]
        V_xx = 0.5 * (V_xx + V_xx.T)
    return Backward(k, K, (dV1, dV2))


class Regularization:
    """Tassa's schedule for mu: on a failure mu grows by a rate that itself grows by `factor`; on a
    success it shrinks likewise, to 0 below `low`; past `high` the optimization gives up."""

    def __init__(self, mu: float = 0.0, factor: float = 1.6, low: float = 1e-6, high: float = 1e10):  # iLQG's
        self.mu, self.delta = mu, 1.0
        self.factor, self.low, self.high = factor, low, high

    @property
    def exceeded(self) -> bool:
        return self.mu > self.high

    def rise(self) -> None:
        self.delta = max(self.factor, self.delta * self.factor)
        self.mu = max(self.low, self.mu * self.delta)

    def fall(self) -> None:
        self.delta = min(1.0 / self.factor, self.delta / self.factor)
        self.mu = self.mu * self.delta if self.mu * self.delta > self.low else 0.0

    def state(self) -> list[float]:
        return [self.mu, self.delta]

    def load(self, state: list[float]) -> None:
        self.mu, self.delta = float(state[0]), float(state[1])


def regularized_backward_pass(
    A: np.ndarray,
    B: np.ndarray,
    residuals: np.ndarray,
    actions: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    qf: np.ndarray,
    regularization: Regularization,
) -> Backward | None:
    """The backward pass, mu raised until every Q_uu is positive definite; None once mu exceeded
    its bound."""
    while not regularization.exceeded:
        backward = backward_pass(A, B, residuals, actions, q, r, qf, regularization.mu)
        if backward is not None:
            return backward
        regularization.rise()
    return None
