"""LQR: the linear-quadratic regulator of the task's dynamics at an operating point.

Iteration 1 asks a worker for one control step linearized (a `linearize` job) at the model's
reference configuration at rest (qpos0, zero velocity) with zero action: dx' = A dx + B du on
MuJoCo's tangent space of the state. Its tell solves the infinite-horizon discrete Riccati equation

    P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA

by iterating it from P = Q to its fixed point, with Q and R diagonal from params, and sets the gain
K = -(R + B'PB)^-1 B'PA. With `horizon` N > 0 it runs the same recursion N times from P_N = Q
instead (the finite-horizon problem over N control steps) and keeps the first step's gain, the one
receding-horizon control over N steps applies at every step. The output is a `state_feedback`
policy a = a0 + K (x - x0), the best policy from then on. Every later iteration evaluates it on
`eval_episodes` episodes from seeded resets: their mean return is the iteration's, the best of
them `best_return`.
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
from algorithms.common.lq import RICCATI_ITERATIONS, quadratic_costs, riccati
from workers.contract.kinds import Evaluate, Evaluated
from workers.contract.planning import Linearize, Linearized
from workers.contract.policies import pack
from workers.contract.policies.state_feedback import StateFeedbackPolicy
from workers.contract.wire import Request, Result


class LqrParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    position_cost: float = Field(1.0, gt=0, description="Q's diagonal on the position tangent (nv entries)")
    velocity_cost: float = Field(0.1, gt=0, description="Q's diagonal on the velocities and activations")
    action_cost: float = Field(0.01, gt=0, description="R's diagonal on the actions")
    horizon: int = Field(
        0, ge=0, le=RICCATI_ITERATIONS, description="0: the infinite-horizon gain; N: the first gain over N steps"
    )
    eval_episodes: int = Field(1, ge=1, description="episodes from seeded resets per evaluation iteration")


@dataclass(frozen=True)
class LqrMetrics(Metrics):
    riccati_residual: float = reported("largest |P - Riccati(P)| at the solution (0: exact)")
    spectral_radius: float = internal("largest |eigenvalue| of A + B K: below 1, the closed loop is stable")


class Lqr:
    def __init__(self, params: LqrParams, shape: TrialShape):
        if not isinstance(shape.policy, StateFeedbackPolicy):
            raise ValueError("lqr computes a state_feedback policy")
        self.params, self.shape = params, shape
        self.rng = np.random.default_rng(shape.seed)
        self.policy: Policy | None = None  # the regulator, once linearized
        self.best_policy: Policy | None = None
        self.solved = (float("nan"), float("nan"))  # riccati_residual, spectral_radius

    def ask(self) -> list[Request]:
        if self.policy is None:
            return [Linearize(start=np.zeros(0), action=np.zeros(self.shape.act_dim))]
        seeds = self.rng.integers(0, 2**31, size=self.params.eval_episodes, dtype=np.int64)
        p = self.policy
        return [Evaluate(params=p.params, obs_mean=p.obs_mean, obs_std=p.obs_std, seeds=seeds)]

    def tell(self, answers: Sequence[Result]) -> Told:
        if self.policy is None:
            [linear] = expect(answers, Linearized)
            self.policy = self._regulator(linear)
            metrics = LqrMetrics(0, 0, None, None, *self.solved)
            return Told(metrics, ())
        [evaluated] = expect(answers, Evaluated)
        mean_return = float(evaluated.returns.mean())
        best = self.best_policy
        improved = best is None or best.mean_return is None or mean_return > best.mean_return
        if improved:
            self.best_policy = dataclasses.replace(self.policy, mean_return=mean_return)
        metrics = LqrMetrics(
            episodes=len(evaluated.returns),
            env_steps=int(evaluated.lengths.sum()),
            best_return=self.best_policy.mean_return if self.best_policy else None,
            mean_return=mean_return,
            riccati_residual=self.solved[0],
            spectral_radius=self.solved[1],
        )
        return Told(metrics, ("best",) if improved else ())

    def _regulator(self, linear: Linearized) -> Policy:
        p, shape = self.params, self.shape
        spec = shape.policy
        assert isinstance(spec, StateFeedbackPolicy)
        q, r = quadratic_costs(shape, p.position_cost, p.velocity_cost, p.action_cost)
        K, _, residual = riccati(linear.A, linear.B, np.diag(q), np.diag(r), p.horizon)
        self.solved = (residual, float(np.abs(np.linalg.eigvals(linear.A + linear.B @ K)).max()))
        arrays = {"gain": K, "state": linear.point, "action": np.zeros(shape.act_dim)}
        params = pack(spec, shape.obs_dim, shape.act_dim, arrays)
        return Policy(params, np.zeros(shape.obs_dim), np.ones(shape.obs_dim), None)

    def stop(self) -> str | None:
        return None

    def policies(self) -> dict[str, Policy]:
        return {} if self.best_policy is None else {"best": self.best_policy}

    def state_dict(self) -> dict[str, Any]:
        return copy.deepcopy(
            {
                "rng": self.rng.bit_generator.state,
                "policy": None if self.policy is None else dataclasses.asdict(self.policy),
                "best_policy": None if self.best_policy is None else dataclasses.asdict(self.best_policy),
                "solved": list(self.solved),
            }
        )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        self.rng.bit_generator.state = state["rng"]
        self.policy = None if state["policy"] is None else Policy(**state["policy"])
        self.best_policy = None if state["best_policy"] is None else Policy(**state["best_policy"])
        self.solved = (float(state["solved"][0]), float(state["solved"][1]))


ALGORITHM = AlgorithmSpec(
    summary="LQR: the Riccati gain of the task's dynamics linearized at rest, as state feedback",
    params=LqrParams,
    metrics=LqrMetrics,
    build=Lqr,
    policies=("state_feedback",),
)
