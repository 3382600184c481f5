"""What every algorithm offers the trial loop, and the requests it can make of workers.

An algorithm never touches the network, files or a dashboard. Each iteration the trial loop asks it
for requests, has workers run them, and tells it the results in request order, so its numbers
depend only on its config and seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class Evaluate:
    """Roll out the policy with parameters `params` and normalizer (obs_mean, obs_std), one
    episode per seed."""

    params: np.ndarray  # (n_params,) float64
    obs_mean: np.ndarray  # (obs_dim,)
    obs_std: np.ndarray  # (obs_dim,)
    seeds: np.ndarray  # (episodes,) int64


@dataclass(frozen=True)
class Evaluated:
    returns: np.ndarray  # (episodes,) true episode returns
    lengths: np.ndarray  # (episodes,) env steps per episode
    obs_count: int
    obs_mean: np.ndarray  # (obs_dim,)
    obs_m2: np.ndarray  # (obs_dim,) sum of squared deviations from obs_mean


@dataclass(frozen=True)
class Policy:
    """A policy worth keeping: its flat parameters, the normalizer it ran with, how it did."""

    params: np.ndarray
    obs_mean: np.ndarray
    obs_std: np.ndarray
    mean_return: float | None
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # e.g. PPO's log_std and obs_clip
    torch_state: dict[str, Any] | None = None  # the learner's own module, where there is one


class Algorithm(Protocol):
    def ask(self) -> list[Evaluate]:
        """The requests of the next iteration."""

    def tell(self, results: list[Evaluated]) -> dict[str, float]:
        """Results in request order; returns the iteration's metrics (algorithm-specific keys)."""

    def policies(self) -> dict[str, Policy]:
        """The policies to keep, by name ("best": the best seen so far; PPO adds "latest")."""

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly where it is, between iterations: deep copies of plain
        data only (dicts, lists, tuples, numbers, strings, numpy arrays, torch tensors), so that it
        can be stored without pickling."""

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a state_dict() of an algorithm built with the same params and seed."""


@dataclass(frozen=True)
class SlotStart:
    """Where an environment slot stands between collection jobs (opaque physics state included)."""

    started: bool
    physics: np.ndarray  # MuJoCo integration state; empty before the slot first runs
    obs: np.ndarray
    steps: int  # into the current episode
    episodes: int  # started in this slot
    episode_return: float


@dataclass(frozen=True)
class Collect:
    """Continue slot `slot` for `frames` steps of the Gaussian policy N(mlp(obs), exp(log_std)),
    the MLP reading observations normalized by (obs_mean, obs_std) and clipped to +-obs_clip."""

    slot: int
    frames: int
    params: np.ndarray  # the MLP's flat parameters
    log_std: np.ndarray
    obs_mean: np.ndarray
    obs_std: np.ndarray
    obs_clip: float
    reset_seed: int
    noise_seed: int
    start: SlotStart


@dataclass(frozen=True)
class Collected:
    obs: np.ndarray  # (T, obs_dim) raw observations before each action
    actions: np.ndarray  # (T, act_dim) sampled actions, unclipped
    rewards: np.ndarray  # (T,)
    terminated: np.ndarray  # (T,) bool
    truncated: np.ndarray  # (T,) bool
    final_obs: np.ndarray  # (K, obs_dim) observation after each step that ended an episode
    final_steps: np.ndarray  # (K,)
    episode_returns: np.ndarray  # episodes completed in this stretch
    episode_lengths: np.ndarray
    end: SlotStart
