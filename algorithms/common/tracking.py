"""What a trial's metrics rows report of a tracking task (the means of its tracking rows), and the
open-loop policy that samcon and mpc make of the steps they have."""

from __future__ import annotations

import numpy as np

from algorithms.common.interface import Policy, TrialShape
from workers.contract.motion import TRACKING_COLUMNS, TRACKING_METRICS


def open_loop(
    shape: TrialShape, steps: int, actions: np.ndarray, tracking: np.ndarray, fell: bool, reward: float
) -> Policy:
    """The actions so far as an `open_loop` policy of `steps` steps (zeros where none are yet), with
    the tracking row of each step and whether the character fell (best_policy.npz's `tracking` and
    `fell`)."""
    offsets = np.zeros((steps, shape.act_dim))
    offsets[: len(actions)] = actions
    extras: dict[str, np.ndarray | np.generic] = {"tracking": tracking.copy(), "fell": np.bool_(fell)}
    return Policy(offsets.ravel(), np.zeros(shape.obs_dim), np.ones(shape.obs_dim), reward, extras)


def tracking_means(rows: np.ndarray, tracked: bool) -> dict[str, float | None] | None:
    """Of tracking rows (episodes; samcon's: steps) of TRACKING_COLUMNS, each error's and reward
    term's mean and `success`, the share of rows that did not fail, in TRACKING_METRICS' order.
    None on a task that is not a tracking one (its rows gain no keys); all None on one where no row
    came (an iteration in which no episode ended)."""
    if not tracked:
        return None
    if not len(rows):
        return dict.fromkeys(TRACKING_METRICS)
    means = dict(zip(TRACKING_COLUMNS, rows.mean(axis=0).tolist()))
    means["success"] = 1.0 - means.pop("failed")
    return {name: means[name] for name in TRACKING_METRICS}
