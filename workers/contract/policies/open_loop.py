"""An open-loop sequence of actions: what samcon reconstructs (a tracking task's PD-target offsets)
and what mpc executes."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, PositiveInt

from workers.contract.motion import FROM_CLIP_START
from workers.contract.policies.base import Acting, PolicySpecBase, PolicyType


class OpenLoopPolicy(PolicySpecBase):
    """a = offsets[k] at control step k of the episode (zero after the last), whatever the
    character does. A tracking task's episodes start at the clip's start; another task's at its
    seeded reset, so the seed its actions were planned from reproduces them."""

    type: Literal["open_loop"] = "open_loop"
    steps: PositiveInt = Field(le=100_000, description="control steps of the sequence (30 per second by default)")


class OpenLoop:
    def __init__(self, acting: Acting, offsets: np.ndarray):
        assert acting.bounds is not None
        self.physics, self.offsets, (self.low, self.high) = acting.physics, offsets, acting.bounds
        self.horizon = len(offsets)  # what was planned, not more
        self.reset_options = None if acting.reference is None else FROM_CLIP_START
        self._zero = np.zeros(offsets.shape[1])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        k = self.physics.control_step()
        return np.clip(self.offsets[k] if k < len(self.offsets) else self._zero, self.low, self.high)


POLICY = PolicyType(
    spec=OpenLoopPolicy,
    layout=lambda spec, obs_dim, act_dim: [("offsets", (spec.steps, act_dim))],
    actor=lambda spec, arrays, acting: OpenLoop(acting, arrays["offsets"]),
)
