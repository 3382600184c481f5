"""Sweep files' schema: the keys a sweep file may hold, what each expects, and the few checks that
need no other key. orchestrator/sweep.py expands a file into trials; orchestrator/sweep_report.py
turns a validation error into lines naming the file, the line and the key."""

from __future__ import annotations

import difflib
import re
from typing import Annotated, Any

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    NonNegativeInt,
    PositiveInt,
    Tag,
    field_validator,
    model_validator,
)

import algorithms
from orchestrator.motion import ImitateConfig
from orchestrator.schedule import ScheduleSpec
from orchestrator.search import SearchSpec
from workers.contract.policies import PolicySpec
from workers.contract.policies.linear import LinearPolicy
from workers.simulation.tasks import task_ids

KeyPath = tuple[str | int, ...]


class Budget(BaseModel):
    """A trial stops at the first of these it reaches (checked after each iteration)."""

    model_config = ConfigDict(extra="forbid")
    episodes: PositiveInt | None = None
    env_steps: PositiveInt | None = None
    iterations: PositiveInt | None = None

    @model_validator(mode="after")
    def _at_least_one(self) -> Budget:
        if self.episodes is None and self.env_steps is None and self.iterations is None:
            raise ValueError("set at least one of episodes, env_steps, iterations")
        return self


class CheckpointSpec(BaseModel):
    """How often each trial's state is saved, and how many saves are kept (older ones are the
    fallback when the newest turns out damaged)."""

    model_config = ConfigDict(extra="forbid")
    every: PositiveInt = Field(10, description="iterations between checkpoints")
    keep: int = Field(3, ge=2, description="checkpoints kept per trial")


class DashboardSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    motion_every: NonNegativeInt = Field(
        25, description="record the motion of each trial's best policy every N iterations (0: never)"
    )


class VerifySpec(BaseModel):
    """Spot checks: this share of jobs also runs on a second worker, whose results must equal the
    first's bit for bit (orchestrator/scheduler.py)."""

    model_config = ConfigDict(extra="forbid")
    fraction: float = Field(0.0, ge=0, le=1, description="share of jobs run twice and compared (0: none)")


class SweepSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    zip: dict[str, list[Any]] = Field(default_factory=dict)

    @field_validator("grid", "zip")
    @classmethod
    def _non_empty(cls, axes: dict[str, list[Any]]) -> dict[str, list[Any]]:
        for key, values in axes.items():
            if not DOTTED.match(key):
                raise ValueError(f"{key!r} is not a dotted key path such as params.sigma0")
            if key.split(".")[0] in ("sweep", "seeds", "name", "checkpoint", "dashboard"):
                raise ValueError(f"{key!r} cannot be swept")
            if not values:
                raise ValueError(f"{key!r} needs at least one value")
        return axes

    @field_validator("zip")
    @classmethod
    def _equal_lengths(cls, axes: dict[str, list[Any]]) -> dict[str, list[Any]]:
        lengths = {key: len(values) for key, values in axes.items()}
        if len(set(lengths.values())) > 1:
            listed = ", ".join(f"{key} has {n}" for key, n in lengths.items())
            raise ValueError(f"zip lists must have equal lengths: {listed}")
        return axes


# A task is a gymnasium env id or a tracking task (a mapping with `imitate`).
TaskConfig = Annotated[
    Annotated[str, Tag("id")] | Annotated[ImitateConfig, Tag("imitate")],
    Discriminator(lambda value: "id" if isinstance(value, str) else "imitate"),
]


class TrialConfig(BaseModel):
    """What one trial runs: everything in a sweep file but the seeds list and the sweep."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,79}$")
    algorithm: str
    task: TaskConfig
    policy: PolicySpec = Field(default_factory=LinearPolicy)
    budget: Budget
    params: dict[str, Any] = Field(default_factory=dict)

    @field_validator("algorithm")
    @classmethod
    def _known_algorithm(cls, name: str) -> str:
        return one_of(name, list(algorithms.names()), "algorithm")

    @field_validator("task")
    @classmethod
    def _known_task(cls, task: str | ImitateConfig) -> str | ImitateConfig:
        if isinstance(task, ImitateConfig):
            return task
        return one_of(task, list(task_ids()), "gymnasium MuJoCo v5 env id")

    def params_model(self) -> type[BaseModel]:
        return algorithms.get(self.algorithm).params

    def algorithm_params(self) -> BaseModel:
        return self.params_model().model_validate(self.params)


# Keys of a sweep file that shape the run rather than any one trial.
RUN_KEYS = ("seeds", "sweep", "search", "schedule", "checkpoint", "dashboard", "verify")
# What a search may not vary: what the run's workers are checked for, and what names the params.
NOT_SEARCHED = ("name", "algorithm", "task", *RUN_KEYS)


class SweepFile(TrialConfig):
    seeds: list[NonNegativeInt] = Field(min_length=1)
    sweep: SweepSpec = Field(default_factory=SweepSpec)
    search: SearchSpec | None = None
    schedule: ScheduleSpec | None = None
    checkpoint: CheckpointSpec = Field(default_factory=CheckpointSpec)
    dashboard: DashboardSpec = Field(default_factory=DashboardSpec)
    verify: VerifySpec = Field(default_factory=VerifySpec)

    @field_validator("seeds")
    @classmethod
    def _unique(cls, seeds: list[int]) -> list[int]:
        if len(set(seeds)) != len(seeds):
            raise ValueError("seeds must be distinct")
        return seeds


DOTTED = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def one_of(value: str, choices: list[str], what: str) -> str:
    if value not in choices:
        hint = difflib.get_close_matches(value, choices, n=1)
        guess = f"; did you mean {hint[0]!r}?" if hint else ""
        raise ValueError(f"unknown {what} {value!r}; expected one of: {', '.join(choices)}{guess}")
    return value
