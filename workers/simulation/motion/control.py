"""Policies that act on a tracking task itself rather than on its observation: an open-loop
sequence of PD-target offsets (samcon's output), and linear feedback around one (Terrain Runner's
`delta a = M delta s + a_hat`). Both count control steps from the clip's start, where their
episodes begin."""

from __future__ import annotations

import numpy as np

from workers.simulation.motion.imitate import Imitation

FROM_CLIP_START = {"time": 0.0}  # reset options that start an episode at the clip's start


def control_step(env: Imitation) -> int:
    """The control step now, counted from the clip's start."""
    return int(env.data.time / env.dt + 0.5)


def a_hat_row(env: Imitation, steps: int) -> int | None:
    """The row of a `steps`-long sequence (from the clip's start) for the control step now: past the
    end of a looping clip's sequence that covers a cycle, its last cycle repeats; else none."""
    k = control_step(env)
    if k < steps:
        return k
    cycle = round(env.clip.duration / env.dt) if env.clip.loop else 0
    if 0 < cycle <= steps:
        return steps - cycle + (k - steps) % cycle
    return None


class OpenLoop:
    reset_options = FROM_CLIP_START

    def __init__(self, env: Imitation, offsets: np.ndarray, low: np.ndarray, high: np.ndarray):
        self.env, self.offsets, self.low, self.high = env, offsets, low, high
        self.horizon = len(offsets)  # what samcon reconstructed, not more
        self._zero = np.zeros(offsets.shape[1])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        k = control_step(self.env)
        return np.clip(self.offsets[k] if k < len(self.offsets) else self._zero, self.low, self.high)


class Feedback:
    reset_options = FROM_CLIP_START
    horizon = None

    def __init__(self, env: Imitation, gain: np.ndarray, a_hat: np.ndarray, low: np.ndarray, high: np.ndarray):
        self.env, self.gain, self.a_hat, self.low, self.high = env, gain, a_hat, low, high
        self._zero = np.zeros(a_hat.shape[1])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        row = a_hat_row(self.env, len(self.a_hat))
        base = self._zero if row is None else self.a_hat[row]
        return np.clip(self.gain @ self.env.deviation() + base, self.low, self.high)
