"""What a conductor (orchestrator/adaptive.py: searches, schedules, and on resume the trials as
their checkpoints left them) decides about trials, as values. The run loop (orchestrator/loop.py)
applies them in the order given, through the trials' own methods; nothing else changes a trial's
state.

A conductor judges as if its decisions were already applied, and the loop applies every one it
was given before it asks for more."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel

if TYPE_CHECKING:
    from orchestrator.trials import Trial


@dataclass(frozen=True)
class Added:
    """The trial joins the run (the first trials, or a search's next batch), with its metrics rows
    up to the checkpoint it was restored from (none for a fresh trial). One whose restored state
    already ends it (`Trial.ending`) ends as it joins."""

    trial: Trial
    rows: list[dict[str, Any]]


@dataclass(frozen=True)
class Wait:
    """Hold the trial at a milestone or generation that is not decided yet."""

    trial: Trial


@dataclass(frozen=True)
class GoOn:
    """A waiting trial's milestone or generation is decided: it runs on."""

    trial: Trial


@dataclass(frozen=True)
class Stop:
    """A schedule ends the trial before its budget."""

    trial: Trial
    reason: str


@dataclass(frozen=True)
class Adopt:
    """Population-based training: the trial continues from a donor's algorithm state (as it was
    when decided) with these params, as of this generation; `entry` goes to its lineage."""

    trial: Trial
    state: dict[str, Any]
    params: BaseModel
    generation: int
    entry: dict[str, Any]


Decision = Added | Wait | GoOn | Stop | Adopt
