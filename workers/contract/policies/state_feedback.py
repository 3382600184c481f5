"""Linear feedback on a task's physics state around an operating point: a = a0 + K (x - x0), what
LQR computes (x - x0 in MuJoCo's tangent space: positions, velocities, activations)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, NonNegativeInt

from workers.contract.policies.base import Acting, Layout, Physics, PolicySpecBase, PolicyType


class StateFeedbackPolicy(PolicySpecBase):
    """a = clip(action + gain @ (x - state)): `state` the operating point's (qpos, qvel, act),
    `gain` on its tangent (2 nv + na), `action` the operating point's."""

    type: Literal["state_feedback"] = "state_feedback"
    # the task's state sizes, filled in by the coordinator from the task
    nq: NonNegativeInt = Field(0, le=100_000)
    nv: NonNegativeInt = Field(0, le=100_000)
    na: NonNegativeInt = Field(0, le=100_000)


class StateFeedback:
    reset_options = None
    horizon = None

    def __init__(self, physics: Physics, arrays: dict[str, np.ndarray], low: np.ndarray, high: np.ndarray):
        self.physics, self.gain, self.point, self.action = physics, arrays["gain"], arrays["state"], arrays["action"]
        self.low, self.high = low, high

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(self.action + self.gain @ self.physics.deviation_from(self.point), self.low, self.high)


def _layout(spec: StateFeedbackPolicy, obs_dim: int, act_dim: int) -> Layout:
    tangent = 2 * spec.nv + spec.na
    return [("gain", (act_dim, tangent)), ("state", (spec.nq + spec.nv + spec.na,)), ("action", (act_dim,))]


def _actor(spec: StateFeedbackPolicy, arrays: dict[str, np.ndarray], acting: Acting) -> StateFeedback:
    assert acting.bounds is not None
    return StateFeedback(acting.physics, arrays, *acting.bounds)


POLICY = PolicyType(
    spec=StateFeedbackPolicy,
    layout=_layout,
    actor=_actor,
    complete=lambda spec, size: spec.model_copy(update={"nq": size.nq, "nv": size.nv, "na": size.na}),
)
