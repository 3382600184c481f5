"""How well a DAgger student's next labels can be guessed from the clip's phase alone, docs/tracking.md's
yardstick for whether the student learnt any feedback: on a tracking task the observation's last two
entries are the phase's sine and cosine, and a student that predicts its next labels no better than
the mean label at their phase has learnt nothing of how they depend on where the character is."""

from __future__ import annotations

import numpy as np

NEIGHBOURS = 20  # the earlier labels a guess averages


def phase_alone_error(obs: np.ndarray, labels: np.ndarray, earlier: int, labelled: int) -> float:
    """The mean squared error on rows earlier .. earlier + labelled of guessing each label as the mean
    of the NEIGHBOURS labels among the first `earlier` rows nearest it in phase."""
    new = slice(earlier, earlier + labelled)
    apart = ((obs[new, None, -2:] - obs[None, :earlier, -2:]) ** 2).sum(axis=-1)
    nearest = np.argsort(apart, axis=1, kind="stable")[:, :NEIGHBOURS]
    return float(np.mean((labels[:earlier][nearest].mean(axis=1) - labels[new]) ** 2))
