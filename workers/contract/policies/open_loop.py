"""An open-loop sequence of PD-target offsets on a tracking task: what samcon reconstructs."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, PositiveInt

from workers.contract.motion import FROM_CLIP_START
from workers.contract.policies.base import Acting, PolicySpecBase, PolicyType, Reference


class OpenLoopPolicy(PolicySpecBase):
    """a = offsets[k] at control step k from a tracking task's clip start (zero after the last),
    whatever the character does: what samcon reconstructs. Its episodes start at the clip's start."""

    type: Literal["open_loop"] = "open_loop"
    steps: PositiveInt = Field(le=100_000, description="control steps of the sequence (30 per second by default)")


class OpenLoop:
    reset_options = FROM_CLIP_START

    def __init__(self, reference: Reference, offsets: np.ndarray, low: np.ndarray, high: np.ndarray):
        self.reference, self.offsets, self.low, self.high = reference, offsets, low, high
        self.horizon = len(offsets)  # what samcon reconstructed, not more
        self._zero = np.zeros(offsets.shape[1])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        k = self.reference.control_step()
        return np.clip(self.offsets[k] if k < len(self.offsets) else self._zero, self.low, self.high)


def _actor(spec: OpenLoopPolicy, arrays: dict[str, np.ndarray], acting: Acting) -> OpenLoop:
    assert acting.reference is not None and acting.bounds is not None
    return OpenLoop(acting.reference, arrays["offsets"], *acting.bounds)


POLICY = PolicyType(
    spec=OpenLoopPolicy,
    layout=lambda spec, obs_dim, act_dim: [("offsets", (spec.steps, act_dim))],
    actor=_actor,
    needs_reference=True,
)
