"""Linear feedback around an open-loop sequence on a tracking task (Terrain Runner, Liu et al. 2012):
`delta a = M delta s + a_hat`."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, PositiveInt

from workers.contract.motion import FROM_CLIP_START
from workers.contract.policies.base import Acting, Layout, PolicySpecBase, PolicyType, Reference

# The deviation a feedback policy answers, of a tracking task's character from its reference: the
# root's height, tilt (a rotation vector), linear and angular velocity, and the centre of mass's
# horizontal offset from the root, in the root's heading frame (Terrain Runner's 12 numbers).
REDUCED_STATE = 12


class FeedbackPolicy(PolicySpecBase):
    """a = M @ delta_s + a_hat(t) on a tracking task (Terrain Runner): a_hat is a samcon trial's
    open-loop sequence, delta_s the reduced state's deviation from the reference, M = U @ V with
    `rank`. Its episodes start at the clip's start."""

    type: Literal["feedback"] = "feedback"
    a_hat: str = Field(min_length=1, max_length=1000, description="a samcon trial folder: its sequence is a_hat")
    rank: PositiveInt | None = Field(None, description="rank of M (none: full, act_dim x 12)")
    # the sequence itself, (steps, act_dim), read from `a_hat` by the coordinator; it travels in jobs
    offsets: tuple[tuple[float, ...], ...] = Field((), max_length=100_000)


def a_hat_row(reference: Reference, steps: int) -> int | None:
    """The row of a `steps`-long sequence (from the clip's start) for the control step now: past the
    end of a looping clip's sequence that covers a cycle, its last cycle repeats; else none."""
    k = reference.control_step()
    if k < steps:
        return k
    cycle = reference.cycle_steps()
    if 0 < cycle <= steps:
        return steps - cycle + (k - steps) % cycle
    return None


class Feedback:
    reset_options = FROM_CLIP_START
    horizon = None

    def __init__(self, reference: Reference, gain: np.ndarray, a_hat: np.ndarray, low: np.ndarray, high: np.ndarray):
        self.reference, self.gain, self.a_hat, self.low, self.high = reference, gain, a_hat, low, high
        self._zero = np.zeros(a_hat.shape[1])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        row = a_hat_row(self.reference, len(self.a_hat))
        base = self._zero if row is None else self.a_hat[row]
        return np.clip(self.gain @ self.reference.deviation() + base, self.low, self.high)


def _layout(spec: FeedbackPolicy, obs_dim: int, act_dim: int) -> Layout:
    """`gain` (M), or `left` and `right` (U and V) with a rank."""
    if spec.rank is None:
        return [("gain", (act_dim, REDUCED_STATE))]
    return [("left", (act_dim, spec.rank)), ("right", (spec.rank, REDUCED_STATE))]


def _actor(spec: FeedbackPolicy, arrays: dict[str, np.ndarray], acting: Acting) -> Feedback:
    assert acting.reference is not None and acting.bounds is not None
    low, high = acting.bounds
    a_hat = np.array(spec.offsets, dtype=np.float64).reshape(len(spec.offsets), -1)
    if a_hat.shape[1:] != low.shape or len(a_hat) == 0:
        raise ValueError(f"a feedback policy needs a_hat of (steps, {len(low)})")
    gain = arrays["gain"] if spec.rank is None else arrays["left"] @ arrays["right"]
    return Feedback(acting.reference, gain, a_hat, low, high)


POLICY = PolicyType(spec=FeedbackPolicy, layout=_layout, actor=_actor, needs_reference=True)
