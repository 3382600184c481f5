"""Schedules: early stopping at fixed budget milestones (successive halving, Hyperband's brackets),
and population-based training.

Decisions are made between the trials of one batch of configurations (a sampled search's batch of
`parallel`, or all of a grid), at milestones of one budget counter, once every configuration still
in the race has reached the milestone or ended: never by who got there first. A configuration's
value at a milestone is the mean over its seeds of the metric in the row where each seed first
reached it (a seed that ended before: its last row). The best `max(1, floor(n * keep))` of the `n`
configurations go on, ties going to the lower configuration number; the others' trials stop.

Hyperband runs len(milestones) brackets side by side: a batch's configuration number i is in
bracket i mod len(milestones), and bracket b makes its first decision at milestone b (bracket 0
is plain successive halving; the last one decides only at the last milestone).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, PositiveInt, field_validator

COUNTERS = ("episodes", "env_steps", "iterations")
Counter = Literal["episodes", "env_steps", "iterations"]


class _Counted(BaseModel):
    """A schedule whose decisions fall at values of one budget counter."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    def _by_counter(self) -> Mapping[Counter, Any]:
        raise NotImplementedError

    @property
    def counter(self) -> str:
        return next(iter(self._by_counter()))

    @property
    def row_key(self) -> str:
        """The counter's name in a metrics row."""
        return "iteration" if self.counter == "iterations" else self.counter


class Halving(_Counted):
    metric: str
    mode: Literal["max", "min"] = "max"
    milestones: dict[Counter, list[PositiveInt]]
    keep: float = Field(gt=0, lt=1, description="share of the configurations that go on at each milestone")
    continued: list[str] = Field(
        default_factory=list, description="trials that run to the budget whatever is decided (resume --continue)"
    )

    @field_validator("milestones")
    @classmethod
    def _one_counter(cls, milestones: dict[str, list[int]]) -> dict[str, list[int]]:
        if len(milestones) != 1:
            raise ValueError(f"give exactly one of {', '.join(COUNTERS)}, e.g. {{episodes: [200, 600]}}")
        [(counter, values)] = milestones.items()
        if not values or any(b <= a for a, b in zip(values, values[1:])):
            raise ValueError(f"{counter}: expected increasing values, got {values}")
        return milestones

    def _by_counter(self) -> Mapping[Counter, Any]:
        return self.milestones

    @property
    def counter_values(self) -> list[int]:
        return next(iter(self.milestones.values()))

    def first_decision(self, position: int) -> int:
        """The first milestone at which the configuration at this position of its batch is judged."""
        return 0

    def group(self, position: int) -> int:
        """Configurations are judged against those of their own group (Hyperband: bracket)."""
        return 0

    def kept(self, ranked: int) -> int:
        return max(1, math.floor(ranked * self.keep + 1e-9))


class SuccessiveHalving(Halving):
    type: Literal["successive_halving"]


class Hyperband(Halving):
    type: Literal["hyperband"]

    def first_decision(self, position: int) -> int:
        return self.group(position)

    def group(self, position: int) -> int:
        return position % len(self.counter_values)


class Pbt(_Counted):
    """Population-based training: every `every` of a budget counter, once all the sweep's running
    trials have got there, they are ranked by `metric` (at the row where each got there); each of
    the bottom `quantile` continues from the state of a top-`quantile` trial (its algorithm's
    state, as a checkpoint holds it), with that trial's params times a factor drawn from
    `perturb`. Donors and factors are drawn from a generator seeded by (`seed`, the interval's
    number), in trial order. The trials' own counts, rows and budgets stay their own."""

    type: Literal["pbt"]
    metric: str = "mean_return"
    mode: Literal["max", "min"] = "max"
    every: dict[Counter, PositiveInt]
    quantile: float = Field(0.25, gt=0, le=0.5, description="share of the population that copies, and that is copied")
    perturb: dict[str, list[PositiveFloat]] = Field(min_length=1, description="params.KEY: factors, e.g. [0.8, 1.25]")
    seed: int = Field(0, ge=0)

    @field_validator("every")
    @classmethod
    def _one(cls, every: dict[str, int]) -> dict[str, int]:
        if len(every) != 1:
            raise ValueError(f"give exactly one of {', '.join(COUNTERS)}, e.g. {{env_steps: 100000}}")
        return every

    @field_validator("perturb")
    @classmethod
    def _factors(cls, perturb: dict[str, list[float]]) -> dict[str, list[float]]:
        for key, factors in perturb.items():
            if not key.startswith("params.") or key.count(".") != 1:
                raise ValueError(f"{key}: only the algorithm's params are perturbed: expected params.KEY")
            if not factors:
                raise ValueError(f"{key}: expected at least one factor, e.g. [0.8, 1.25]")
        return perturb

    def _by_counter(self) -> Mapping[Counter, Any]:
        return self.every

    @property
    def interval(self) -> int:
        return next(iter(self.every.values()))


ScheduleSpec = Annotated[SuccessiveHalving | Hyperband | Pbt, Field(discriminator="type")]
