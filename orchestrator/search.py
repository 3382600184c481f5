"""Sampled searches: configurations drawn by Optuna's samplers, in batches, reproducibly.

A search asks its sampler for `parallel` configurations at once, runs each for every seed of the
sweep, and tells the sampler their objectives (reduced over the seeds) in configuration order once
the whole batch has ended; only then does it ask for the next batch. Which configuration comes
next therefore depends only on the search's seed and on earlier results, never on which worker
finished first. A configuration that early stopping ended is told as pruned, with the values it
had at its milestones.

On resume the same calls are made again from the trials' checkpointed rows, so the sampler comes
back where it was. (Optuna offers no way to put a seeded sampler's generator back where it was,
and its `add_trial` does not advance it: re-inserting finished trials would draw other
configurations.)
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from typing import Annotated, Any, Literal

import optuna
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, model_validator

optuna.logging.set_verbosity(optuna.logging.WARNING)

REDUCE: dict[str, Callable[[list[float]], float]] = {
    "mean": statistics.fmean,
    "median": statistics.median,
    "min": min,
    "max": max,
}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _Range(_Strict):
    @property
    def range(self) -> tuple[float, float]:
        low, high = next(iter(self.model_dump().values()))
        return low, high

    @model_validator(mode="after")
    def _not_empty(self) -> _Range:
        low, high = self.range
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f"the range [{low}, {high}] is empty or not finite: expected low < high")
        return self


class Uniform(_Range):
    uniform: tuple[float, float]


class LogUniform(_Range):
    log_uniform: tuple[float, float]

    @model_validator(mode="after")
    def _positive(self) -> LogUniform:
        if self.range[0] <= 0:
            raise ValueError(f"a log_uniform range must be positive, got {list(self.range)}")
        return self


class IntUniform(_Range):
    int_uniform: tuple[int, int]


class Choice(_Strict):
    choice: list[Any] = Field(min_length=1)


def _kind(value: Any) -> str | None:
    return next(iter(value)) if isinstance(value, dict) and len(value) == 1 else None


Distribution = Annotated[
    Annotated[Uniform, Tag("uniform")]
    | Annotated[LogUniform, Tag("log_uniform")]
    | Annotated[IntUniform, Tag("int_uniform")]
    | Annotated[Choice, Tag("choice")],
    Discriminator(
        _kind,
        custom_error_type="distribution",
        custom_error_message="expected one distribution: {uniform: [low, high]}, {log_uniform: [low, high]}, "
        "{int_uniform: [low, high]} or {choice: [value, ...]}",
    ),
]


class Objective(_Strict):
    metric: str
    mode: Literal["max", "min"] = "max"
    reduce: Literal["mean", "median", "min", "max"] = "mean"


class SearchSpec(_Strict):
    sampler: Literal["random", "tpe"] = "tpe"
    trials: int = Field(ge=1)  # configurations, each run for every seed
    parallel: int = Field(1, ge=1)  # configurations running at once
    seed: int = Field(0, ge=0)
    # TPE: configurations drawn at random before it models the results (Optuna's n_startup_trials).
    startup: int = Field(10, ge=1)
    space: dict[str, Distribution] = Field(min_length=1)
    objective: Objective


def _optuna(dist: Distribution) -> optuna.distributions.BaseDistribution:
    if isinstance(dist, Uniform):
        return optuna.distributions.FloatDistribution(*dist.uniform)
    if isinstance(dist, LogUniform):
        return optuna.distributions.FloatDistribution(*dist.log_uniform, log=True)
    if isinstance(dist, IntUniform):
        return optuna.distributions.IntDistribution(*dist.int_uniform)
    # By position: Optuna's categories must be scalars, a choice may be a list (policy.hidden).
    return optuna.distributions.CategoricalDistribution(list(range(len(dist.choice))))


class Search:
    """The sampler's side of a search: `ask()` a batch of configurations (dotted keys to values),
    `report()` their values at milestones, `tell()` their objectives in the same order; `done` once
    `trials` configurations were told."""

    def __init__(self, spec: SearchSpec):
        self.spec = spec
        self._space = {key: _optuna(dist) for key, dist in spec.space.items()}
        sampler = (
            optuna.samplers.TPESampler(seed=spec.seed, n_startup_trials=spec.startup)
            if spec.sampler == "tpe"
            else optuna.samplers.RandomSampler(seed=spec.seed)
        )
        direction: Literal["maximize", "minimize"] = "maximize" if spec.objective.mode == "max" else "minimize"
        self._study = optuna.create_study(direction=direction, sampler=sampler)
        self._asked: list[optuna.trial.Trial] = []
        self.told = 0

    @property
    def done(self) -> bool:
        return self.told >= self.spec.trials

    def ask(self) -> list[dict[str, Any]]:
        if self._asked:
            raise RuntimeError("the last batch was not told yet")
        size = min(self.spec.parallel, self.spec.trials - self.told)
        self._asked = [self._study.ask(self._space) for _ in range(size)]
        return [self._values(trial.params) for trial in self._asked]

    def _values(self, params: dict[str, Any]) -> dict[str, Any]:
        chosen = {}
        for key, dist in self.spec.space.items():  # in the sweep file's order
            chosen[key] = dist.choice[params[key]] if isinstance(dist, Choice) else params[key]
        return chosen

    def report(self, position: int, value: float, step: int) -> None:
        """The value of the batch's configuration at `position` at a milestone (`step`: its budget)."""
        if math.isfinite(value):
            self._asked[position].report(value, step)

    def tell(self, objectives: Sequence[float], pruned: Sequence[bool]) -> None:
        if len(objectives) != len(self._asked) or len(pruned) != len(self._asked):
            raise ValueError(f"{len(objectives)} objectives for a batch of {len(self._asked)}")
        for trial, value, cut in zip(self._asked, objectives, pruned):
            if cut:
                self._study.tell(trial, state=optuna.trial.TrialState.PRUNED)
            else:
                self._study.tell(trial, value if math.isfinite(value) else None, state=_state(value))
        self.told += len(self._asked)
        self._asked = []

    def objective(self, rows_per_seed: Sequence[dict[str, Any] | None]) -> float:
        """A configuration's objective: its metric at the end of each seed's trial, reduced."""
        metric = self.spec.objective.metric
        values = [float(row[metric]) for row in rows_per_seed if row and row.get(metric) is not None]
        return REDUCE[self.spec.objective.reduce](values) if values else math.nan


def _state(value: float) -> optuna.trial.TrialState:
    # A configuration whose trials all failed has no objective: Optuna learns it failed.
    return optuna.trial.TrialState.COMPLETE if math.isfinite(value) else optuna.trial.TrialState.FAIL
