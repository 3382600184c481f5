"""iLQR: trajectory optimization from the task's start over the policy's `steps` control steps, with
DDP's regularization and line search (Tassa, Erez and Todorov 2012).

The cost of a trajectory x_0..x_N under actions u_0..u_{N-1} is

    J = sum_t 1/2 r_t' Q r_t + 1/2 u_t' R u_t  +  1/2 r_N' (terminal_cost Q) r_N

where r_t is the state less the task's target in MuJoCo's tangent space (a tracking task's target:
the reference's state at that step; another task's: its reference configuration at rest) and Q, R
are diagonal from params (on a tracking task, `drift_cost` in place of `position_cost` on where the
character stands on the floor, which its dynamics do not depend on, and its turn about the pelvis's
own axis). Its derivatives are Gauss-Newton's on those residuals, as MJPC's are: l_x = Q r,
l_xx = Q, l_u = R u, l_uu = R.

Every iLQR iteration is two of the trial's iterations:
1. the linearization: one `linearize` job request per time step of the trajectory (the scheduler
   packs consecutive steps into a job), A_t, B_t. Its tell runs the backward pass
       Q_uu = R + B'(V_xx + mu I)B,  Q_ux = B'(V_xx + mu I)A,  k = -Q_uu^-1 Q_u,  K = -Q_uu^-1 Q_ux
   (mu rises by Tassa's schedule until every Q_uu is positive definite), and the trial's policy
   becomes the `time_varying` one a_t = u_t + K_t (x - x_t) around the trajectory;
2. the line search: one `follow` request per step size alpha in 10^linspace(0, -3, line_search),
   each rolling out u_t + alpha k_t + K_t (x - x_t) from the start. The largest alpha whose actual
   cost reduction is more than `min_reduction_ratio` of the expected one, -(alpha dV_1 + alpha^2
   dV_2), is accepted: its trajectory is the next linearization's and mu falls. If none is, mu
   rises and the next iteration searches again along the new backward pass's (the linearization
   stands).

The trial's first iteration rolls out zero actions from the start, or the policy's `a_hat`: another
trial's sequence (samcon's, mpc's), so that the first linearization's gains are a time-varying LQR
around it (`budget: {iterations: 2}` stops there). It stops once an accepted step
reduced the cost by less than `tolerance` of it (after the linearization that follows, so that the
policy's gains are the final trajectory's), or when mu exceeds `regularization_max`. Actions are
clipped to the task's bounds in the rollouts; the clipped ones are the trajectory's.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from algorithms.common.interface import AlgorithmSpec, Metrics, Policy, Told, TrialShape, expect, internal, reported
from algorithms.common.lq import (
    ROOT_DRIFT,
    Backward,
    Regularization,
    quadratic_costs,
    regularized_backward_pass,
    step_sizes,
    trajectory_cost,
)
from algorithms.common.tracking import tracking_means
from workers.contract.planning import Follow, Followed, Linearize, Linearized
from workers.contract.policies import pack
from workers.contract.policies.time_varying import TimeVaryingPolicy
from workers.contract.wire import Request, Result


class IlqrParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    position_cost: float = Field(1.0, ge=0, description="Q's diagonal on the position tangent (nv entries)")
    velocity_cost: float = Field(0.1, ge=0, description="Q's diagonal on the velocities and activations")
    action_cost: float = Field(0.01, gt=0, description="R's diagonal on the actions")
    drift_cost: float | None = Field(
        None,
        ge=0,
        description="tracking: Q on the root's horizontal translation and its turn about its own vertical axis"
        " (none: position_cost)",
    )
    terminal_cost: float = Field(1.0, ge=0, description="the final state's Q, as a multiple of Q")
    line_search: int = Field(8, ge=1, le=64, description="step sizes tried per iteration, 1 down to 1e-3")
    min_reduction_ratio: float = Field(
        0.0, ge=0, lt=1, description="the share of the expected cost reduction a step must achieve"
    )
    regularization: float = Field(0.0, ge=0, description="mu at the start (0: Newton's step)")
    regularization_factor: float = Field(1.6, gt=1, description="Tassa's factor mu changes by")
    regularization_min: float = Field(1e-6, gt=0, description="the smallest non-zero mu")
    regularization_max: float = Field(1e10, gt=0, description="mu beyond which the trial stops")
    tolerance: float = Field(1e-7, ge=0, description="relative cost reduction below which it has converged")


@dataclass(frozen=True)
class IlqrMetrics(Metrics):
    cost: float = internal("the trajectory's cost J")
    regularization: float = internal("mu, the backward pass's regularization")
    step: float | None = reported("the accepted step size (0: none; none on a linearization)")
    expected_reduction: float | None = reported("the backward pass's expected reduction at step 1")
    accepted: int = reported("accepted iLQR iterations so far")


@dataclass
class _Trajectory:
    states: np.ndarray  # (N + 1, integration state)
    points: np.ndarray  # (N + 1, nq + nv + na)
    actions: np.ndarray  # (N, nu)
    residuals: np.ndarray  # (N + 1, n)
    reward: float
    cost: float
    tracking: np.ndarray  # (N or 0, WIDTH)


class Ilqr:
    def __init__(self, params: IlqrParams, shape: TrialShape):
        if not isinstance(shape.policy, TimeVaryingPolicy):
            raise ValueError("ilqr computes a time_varying policy")
        self.params, self.shape, self.spec = params, shape, shape.policy
        self.q, self.r = quadratic_costs(shape, params.position_cost, params.velocity_cost, params.action_cost)
        if shape.tracked and params.drift_cost is not None:
            self.q[ROOT_DRIFT] = params.drift_cost
        self.alphas = step_sizes(params.line_search)
        self.trajectory: _Trajectory | None = None
        self.linear: tuple[np.ndarray, np.ndarray] | None = None  # A, B along the trajectory
        self.backward: Backward | None = None
        self.mu = Regularization(
            params.regularization, params.regularization_factor, params.regularization_min, params.regularization_max
        )
        self.accepted, self.converged = 0, False
        self.best_policy: Policy | None = None

    # -- asking --------------------------------------------------------------------------------

    def ask(self) -> Sequence[Request]:
        start, seed, steps = np.zeros(0), self.shape.seed % 2**31, self.spec.steps
        if self.trajectory is None:
            first = np.array(self.spec.offsets) if self.spec.offsets else np.zeros((steps, self.shape.act_dim))
            return [Follow(start=start, seed=seed, actions=first)]
        trajectory = self.trajectory
        if self.backward is None:
            return [Linearize(start=trajectory.states[t], action=trajectory.actions[t]) for t in range(steps)]
        b = self.backward
        return [
            Follow(
                start=start,
                seed=seed,
                actions=trajectory.actions + alpha * b.k,
                gains=b.K,
                states=trajectory.points[:-1],
            )
            for alpha in self.alphas
        ]

    # -- telling -------------------------------------------------------------------------------

    def tell(self, answers: Sequence[Result]) -> Told:
        if self.trajectory is None:
            [followed] = expect(answers, Followed)
            self.trajectory = self._trajectory(followed)
            return Told(self._metrics(1, followed.length, None, None), ())
        if self.backward is None:
            linear = expect(answers, Linearized)
            self.linear = (np.stack([r.A for r in linear]), np.stack([r.B for r in linear]))
            self._backward()
            n, nu = self.linear[1].shape[1:]
            expected = None if self.backward is None else -sum(self.backward.dV)
            return Told(self._metrics(0, len(linear) * (n + nu + 1), None, expected), self._keep())
        return self._search(expect(answers, Followed))

    def _search(self, candidates: list[Followed]) -> Told:
        trajectory, b, p = self.trajectory, self.backward, self.params
        assert trajectory is not None and b is not None
        expected = -sum(b.dV)
        chosen: _Trajectory | None = None
        step = 0.0
        for alpha, followed in zip(self.alphas, candidates):
            candidate = self._trajectory(followed)
            predicted = -(alpha * b.dV[0] + alpha**2 * b.dV[1])
            reduction = trajectory.cost - candidate.cost
            if not followed.diverged and predicted > 0 and reduction > p.min_reduction_ratio * predicted:
                chosen, step = candidate, float(alpha)
                break
        env_steps = sum(len(f.actions) for f in candidates)
        mean_return = float(np.mean([f.episode_return for f in candidates]))
        if chosen is None:
            self.mu.rise()
            self._backward()  # the same linearization, regularized more
        else:
            self.converged = trajectory.cost - chosen.cost < p.tolerance * abs(trajectory.cost)
            self.trajectory, self.backward, self.accepted = chosen, None, self.accepted + 1
            self.mu.fall()
        metrics = self._metrics(len(candidates), env_steps, step, expected, mean_return)
        return Told(metrics, ())

    def _trajectory(self, followed: Followed) -> _Trajectory:
        p = self.params
        cost = trajectory_cost(followed.residuals, followed.actions, self.q, self.r, p.terminal_cost * self.q)
        if followed.diverged:
            cost = float("inf")
        return _Trajectory(
            followed.states,
            followed.points,
            followed.actions,
            followed.residuals,
            followed.episode_return,
            cost,
            followed.tracking,
        )

    def _backward(self) -> None:
        trajectory, p = self.trajectory, self.params
        assert trajectory is not None and self.linear is not None
        A, B = self.linear
        q, r, qf = self.q, self.r, p.terminal_cost * self.q
        self.backward = regularized_backward_pass(A, B, trajectory.residuals, trajectory.actions, q, r, qf, self.mu)

    def _keep(self) -> tuple[str, ...]:
        """The time-varying policy around the trajectory, with the gains of its backward pass."""
        trajectory, b, shape = self.trajectory, self.backward, self.shape
        if b is None:
            return ()
        assert trajectory is not None
        arrays = {"gains": b.K, "states": trajectory.points[:-1], "actions": trajectory.actions}
        params = pack(self.spec, shape.obs_dim, shape.act_dim, arrays)
        extras: dict[str, np.ndarray | np.generic] = {"tracking": trajectory.tracking.copy()}
        self.best_policy = Policy(params, np.zeros(shape.obs_dim), np.ones(shape.obs_dim), trajectory.reward, extras)
        return ("best",)

    def _metrics(
        self,
        episodes: int,
        env_steps: int,
        step: float | None,
        expected: float | None,
        mean_return: float | None = None,
    ) -> IlqrMetrics:
        trajectory = self.trajectory
        assert trajectory is not None
        tracked = len(trajectory.tracking) > 0
        return IlqrMetrics(
            episodes=episodes,
            env_steps=env_steps,
            best_return=trajectory.reward,
            mean_return=trajectory.reward if mean_return is None else mean_return,
            cost=trajectory.cost,
            regularization=self.mu.mu,
            step=step,
            expected_reduction=expected,
            accepted=self.accepted,
            tracking=tracking_means(trajectory.tracking, tracked=tracked),
        )

    # -- the rest of the seam --------------------------------------------------------------------

    def stop(self) -> str | None:
        if self.mu.exceeded:
            return f"the regularization exceeded {self.params.regularization_max:g}"
        if self.converged and self.backward is not None:
            return f"converged after {self.accepted} iterations"
        return None

    def policies(self) -> dict[str, Policy]:
        return {} if self.best_policy is None else {"best": self.best_policy}

    def state_dict(self) -> dict[str, Any]:
        asdict = dataclasses.asdict
        return copy.deepcopy(
            {
                "trajectory": None if self.trajectory is None else vars(self.trajectory),
                "linear": None if self.linear is None else list(self.linear),
                "backward": None if self.backward is None else asdict(self.backward),
                "regularization": self.mu.state(),
                "accepted": self.accepted,
                "converged": self.converged,
                "best_policy": None if self.best_policy is None else asdict(self.best_policy),
            }
        )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        self.trajectory = None if state["trajectory"] is None else _Trajectory(**state["trajectory"])
        self.linear = None if state["linear"] is None else (state["linear"][0], state["linear"][1])
        b = state["backward"]
        self.backward = None if b is None else Backward(b["k"], b["K"], (float(b["dV"][0]), float(b["dV"][1])))
        self.mu.load(state["regularization"])
        self.accepted, self.converged = int(state["accepted"]), state["converged"]
        self.best_policy = None if state["best_policy"] is None else Policy(**state["best_policy"])


ALGORITHM = AlgorithmSpec(
    summary="iLQR: trajectory optimization with DDP's regularization and line search, as time-varying feedback",
    params=IlqrParams,
    metrics=IlqrMetrics,
    build=Ilqr,
    policies=("time_varying",),
)
