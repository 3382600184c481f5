"""What an algorithm is to the trial loop: the seam every method plugs into.

An algorithm never touches the network, files or a dashboard. Each iteration the trial loop asks it
for requests (any mix of the kinds in workers/contract/kinds.py), has workers run them, and tells
it the results in request order, so its numbers depend only on its config and seed. Each algorithm
module declares `ALGORITHM`, an `AlgorithmSpec`: its params, its metrics, how to build it, and what
of the budget its numbers depend on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, Protocol, TypeVar

import numpy as np
from pydantic import BaseModel

from workers.contract.policies import PolicySpec
from workers.contract.policies.base import StateSize
from workers.contract.wire import Request, Result

R = TypeVar("R", bound=Result)


def expect(results: Sequence[Result], kind: type[R]) -> list[R]:
    """The results as the kind the algorithm asked for (the trial loop checked them already)."""
    if not all(isinstance(r, kind) for r in results):
        raise TypeError(f"expected {kind.__name__} results")
    return [r for r in results if isinstance(r, kind)]


@dataclass(frozen=True)
class Policy:
    """A policy worth keeping: its flat parameters, the normalizer it ran with, how it did."""

    params: np.ndarray
    obs_mean: np.ndarray
    obs_std: np.ndarray
    mean_return: float | None
    extras: dict[str, np.ndarray | np.generic] = field(default_factory=dict)  # e.g. PPO's log_std and obs_clip
    torch_state: dict[str, Any] | None = None  # the learner's own module, where there is one

    @property
    def obs_clip(self) -> float:
        """Clip of normalized observations (0: none), as workers apply it."""
        return float(self.extras.get("obs_clip", 0.0))


def internal(description: str) -> Any:
    """A metric of the algorithm's own state: in metrics.jsonl, and plotted by the dashboard."""
    return field(metadata={"description": description, "plot": "internals"})


def returns(description: str) -> Any:
    """A return besides best and mean: in metrics.jsonl, and plotted with them."""
    return field(metadata={"description": description, "plot": "returns"})


def reported(description: str) -> Any:
    """A metric that goes to metrics.jsonl only."""
    return field(metadata={"description": description})


def timing(description: str) -> Any:
    """A measurement of time: in metrics.jsonl only, and never judged by a search or a schedule
    (it differs between runs)."""
    return field(metadata={"description": description, "timing": True})


@dataclass(frozen=True)
class Metrics:
    """What every trial reports of an iteration; an algorithm's subclass adds its own fields
    (declared with `internal`, `returns` or `reported`), written in this order to metrics.jsonl,
    and on a tracking task the `tracking` means (algorithms/common/tracking.py) after them."""

    episodes: int  # completed in this iteration
    env_steps: int  # in this iteration
    best_return: float | None  # the best policy's so far
    mean_return: float | None  # of this iteration's episodes (None when none ended)
    # TRACKING_METRICS by name; None off tracking tasks, whose rows then have none of these keys.
    tracking: dict[str, float | None] | None = field(default=None, kw_only=True)

    @classmethod
    def plotted(cls, view: str) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls) if f.metadata.get("plot") == view)

    def row(self) -> dict[str, Any]:
        row = dataclasses.asdict(self)
        tracking = row.pop("tracking")
        return row | (tracking or {})


@dataclass(frozen=True)
class Told:
    """What a tell gives back: the iteration's metrics, and the names of the `policies()` it changed
    (the trial loop saves those, and only those)."""

    metrics: Metrics
    changed: tuple[str, ...]


class Algorithm(Protocol):
    def ask(self) -> Sequence[Request]:
        """The requests of the next iteration."""

    def tell(self, results: Sequence[Result]) -> Told:
        """The results, in request order; returns the iteration's metrics and which policies changed."""

    def stop(self) -> str | None:
        """Why the trial should end now, before its budget (None: go on)."""

    def policies(self) -> dict[str, Policy]:
        """The policies to keep, by name ("best": the best seen so far; "latest": the current one)."""

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly where it is, between iterations: deep copies of plain
        data only (dicts, lists, tuples, numbers, strings, numpy arrays, torch tensors), so that it
        can be stored without pickling."""

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a state_dict() of an algorithm built with the same params and seed."""


@dataclass(frozen=True)
class TrialShape:
    """What an algorithm knows of its trial besides its params."""

    obs_dim: int
    act_dim: int
    policy: PolicySpec
    n_params: int
    seed: int
    episodes: int | None  # budget
    env_steps: int | None  # budget
    iterations: int | None  # budget
    frame_dt: float  # seconds a control step lasts
    state: StateSize  # of the task's physics state
    tracked: bool = False  # a tracking task: its results carry tracking rows
    act_low: np.ndarray | None = None  # the task's action bounds (None: unbounded); workers clip to them
    act_high: np.ndarray | None = None
    initial: Policy | None = None  # the policy the sweep file's `policy.init` names, to start from


P = TypeVar("P", bound=BaseModel)
# What of the budget an algorithm's numbers depend on: (why, the value it depends on).
Horizon = tuple[str, object]


def no_horizon(params: Any, shape: TrialShape) -> Horizon | None:
    return None


@dataclass(frozen=True)
class AlgorithmSpec(Generic[P]):
    """Everything the orchestrator knows of an algorithm."""

    summary: str
    params: type[P]  # the sweep file's `params:`; every field has a description
    metrics: type[Metrics]
    build: Callable[[P, TrialShape], Algorithm]
    # A resumed run may extend a budget only where this stays the same.
    horizon: Callable[[P, TrialShape], Horizon | None] = no_horizon
    policies: tuple[str, ...] | None = None  # the policy types it takes (None: every registered one)
    tracking_only: bool = False  # it takes tracking tasks only
    starts_from_policy: bool = False  # it takes `policy.init`: a trained policy to start from (TrialShape.initial)
    # Params population-based training may change mid-trial: `load_state_dict` takes these from the
    # params the algorithm was built with, never from the state it loads.
    perturbable: tuple[str, ...] = ()
