"""How well a DAgger student's next labels can be guessed from the clip's phase alone, docs/tracking.md's
yardstick for whether the student learnt any feedback: on a tracking task the observation's last two
entries are the phase's sine and cosine, and a student that predicts its next labels no better than
the mean label at their phase has learnt nothing of how they depend on where the character is."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator import checkpoints

NEIGHBOURS = 20  # the earlier labels a guess averages


def last_labelling(folder: Path, earlier: int, augment: int) -> tuple[np.ndarray, np.ndarray, int]:
    """A dagger trial's observations and labels, from its last checkpoint (written at its end), and
    how many states its last labelling labelled: the rows from `earlier` (the dataset's size before
    it), each state's `augment` copies following those states."""
    *_, newest = sorted((folder / "checkpoints").glob("*.ckpt"))
    _, state = checkpoints.decode(newest.read_bytes())
    obs, labels = state["algorithm"]["data"]
    return obs, labels, (len(obs) - earlier) // (1 + augment)


def phase_alone_error(obs: np.ndarray, labels: np.ndarray, earlier: int, labelled: int) -> float:
    """The mean squared error on rows earlier .. earlier + labelled of guessing each label as the mean
    of the NEIGHBOURS labels among the first `earlier` rows nearest it in phase."""
    new = slice(earlier, earlier + labelled)
    apart = ((obs[new, None, -2:] - obs[None, :earlier, -2:]) ** 2).sum(axis=-1)
    nearest = np.argsort(apart, axis=1, kind="stable")[:, :NEIGHBOURS]
    return float(np.mean((labels[:earlier][nearest].mean(axis=1) - labels[new]) ** 2))
