"""What every policy type declares, and what its actor is built from.

A policy type is one module of this package that declares `POLICY`, a `PolicyType`: its spec (the
sweep file's `policy:` block, a pydantic model with a literal `type`), the layout of its parameters
in the flat vector optimizers see, its actor (the function a rollout calls each step), and whether
it needs a tracking task. The actor is built from the parameters and the facts a task offers
(`Acting`), so it needs nothing of the simulation's own code: a tracking task's reference is seen
only through `Reference`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict

Layout = list[tuple[str, tuple[int, ...]]]  # parameter arrays' names and shapes, in packing order


class PolicySpecBase(BaseModel):
    """A policy type's spec; each type narrows `type` to its own literal name."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    type: str


class Actor(Protocol):
    """What a rollout calls once per step: the policy's action for an observation."""

    @property
    def reset_options(self) -> dict | None:
        """What an episode's reset is given (tracking policies: the clip's start)."""

    @property
    def horizon(self) -> int | None:
        """Steps after which the policy has nothing more to say."""

    def __call__(self, obs: np.ndarray) -> np.ndarray: ...


class Reference(Protocol):
    """What a tracking task offers the policies that act on it rather than on its observation."""

    def control_step(self) -> int:
        """The control step now, counted from the clip's start."""

    def cycle_steps(self) -> int:
        """Control steps in one cycle of a looping clip (0: the clip does not loop)."""

    def deviation(self) -> np.ndarray:
        """The reduced state of the character less the reference's (feedback's 12 numbers)."""


class Physics(Protocol):
    """What a task offers the policies that act on its physics state rather than its observation."""

    def deviation_from(self, point: np.ndarray) -> np.ndarray:
        """The state now less `point` (qpos, qvel, act) in MuJoCo's tangent space (2 nv + na)."""

    def control_step(self) -> int:
        """Control steps since the episode's reset (a tracking task's: since the clip's start)."""


@dataclass(frozen=True)
class StateSize:
    """The sizes of a task's physics state: what a policy on it is laid out by."""

    nq: int
    nv: int
    na: int


@dataclass(frozen=True)
class Acting:
    """What an actor is built from besides its spec and parameter arrays."""

    obs_mean: np.ndarray
    obs_std: np.ndarray
    obs_clip: float | None  # clip of normalized observations (None: none)
    bounds: tuple[np.ndarray, np.ndarray] | None  # the task's action bounds; None: the raw mean (PPO samples around it)
    reference: Reference | None  # the tracking task's, on a tracking task
    physics: Physics  # the task's physics state


@dataclass(frozen=True)
class PolicyType:
    spec: type[PolicySpecBase]
    layout: Callable[[Any, int, int], Layout]  # (spec, obs_dim, act_dim)
    actor: Callable[[Any, dict[str, np.ndarray], Acting], Actor]  # (spec, arrays, acting)
    needs_reference: bool = False  # acts on a tracking task's reference, so fits tracking tasks only
    # What the coordinator completes the sweep's spec with, from the task's state sizes (a policy
    # laid out by them); None: the spec is complete as the sweep gives it.
    complete: Callable[[Any, StateSize], Any] | None = None
