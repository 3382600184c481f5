"""Time-varying linear feedback around a trajectory: a_t = a_bar_t + K_t (x - x_bar_t), what iLQR
computes (x - x_bar_t in MuJoCo's tangent space: positions, velocities, activations)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, NonNegativeInt, PositiveInt

from workers.contract.motion import FROM_CLIP_START
from workers.contract.policies.base import Acting, Layout, PolicySpecBase, PolicyType


class TimeVaryingPolicy(PolicySpecBase):
    """a_t = clip(actions[t] + gains[t] @ (x - states[t])) at control step t of the episode (a
    tracking task's: from the clip's start, where its episodes start), for `steps` steps: `states`
    the trajectory's (qpos, qvel, act), `gains` on their tangent (2 nv + na), `actions` its
    open-loop part. With `a_hat` (a samcon or mpc trial folder, on a tracking task), iLQR's first
    trajectory is that trial's sequence, not zero actions: its gains are then a time-varying LQR
    around it."""

    type: Literal["time_varying"] = "time_varying"
    steps: PositiveInt = Field(le=10_000, description="control steps of the trajectory")
    a_hat: str | None = Field(
        None, min_length=1, max_length=1000, description="a samcon or mpc trial folder: its sequence is the first plan"
    )
    # its first `steps` rows, read from `a_hat` by the coordinator (orchestrator/motion.py)
    offsets: tuple[tuple[float, ...], ...] = Field((), max_length=100_000)
    # the task's state sizes, filled in by the coordinator from the task
    nq: NonNegativeInt = Field(0, le=100_000)
    nv: NonNegativeInt = Field(0, le=100_000)
    na: NonNegativeInt = Field(0, le=100_000)


class TimeVarying:
    def __init__(self, acting: Acting, arrays: dict[str, np.ndarray]):
        assert acting.bounds is not None
        self.physics, self.low, self.high = acting.physics, *acting.bounds
        self.gains, self.states, self.actions = arrays["gains"], arrays["states"], arrays["actions"]
        self.horizon = len(self.actions)  # the trajectory's, not more
        self.reset_options = None if acting.reference is None else FROM_CLIP_START

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        t = min(self.physics.control_step(), self.horizon - 1)
        return np.clip(
            self.actions[t] + self.gains[t] @ self.physics.deviation_from(self.states[t]), self.low, self.high
        )


def _layout(spec: TimeVaryingPolicy, obs_dim: int, act_dim: int) -> Layout:
    tangent = 2 * spec.nv + spec.na
    return [
        ("gains", (spec.steps, act_dim, tangent)),
        ("states", (spec.steps, spec.nq + spec.nv + spec.na)),
        ("actions", (spec.steps, act_dim)),
    ]


POLICY = PolicyType(
    spec=TimeVaryingPolicy,
    layout=_layout,
    actor=lambda spec, arrays, acting: TimeVarying(acting, arrays),
    complete=lambda spec, size: spec.model_copy(update={"nq": size.nq, "nv": size.nv, "na": size.na}),
)
