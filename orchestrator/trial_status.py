"""A trial's status: its value is the string summary.json and `choreograph status` show."""

from __future__ import annotations

from enum import StrEnum


class TrialStatus(StrEnum):
    PENDING = "pending"  # no iteration submitted yet (in this coordinator)
    RUNNING = "running"
    WAITING = "waiting"  # at a milestone or generation not decided yet
    FINISHED = "finished"  # at its budget
    STOPPED = "stopped"  # earlier: its algorithm or a schedule said why
    FAILED = "failed"
    INTERRUPTED = "interrupted"  # the run stopped before the trial ended; it resumes

    @property
    def active(self) -> bool:
        """The run still drives it."""
        return self in _ACTIVE

    @property
    def ended(self) -> bool:
        """Over in this run (a resumed run may continue it: from its checkpoint after a failure, with
        a larger budget, or by --continue)."""
        return self in _ENDED


_ACTIVE = frozenset({TrialStatus.PENDING, TrialStatus.RUNNING, TrialStatus.WAITING})
_ENDED = frozenset({TrialStatus.FINISHED, TrialStatus.STOPPED, TrialStatus.FAILED})
