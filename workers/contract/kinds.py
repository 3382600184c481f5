"""The kinds of request an algorithm can make of workers, and their results: each defined once, and
used as it is by the algorithm that asks, the wire (`wire.encode` derives the encoding from these
declarations) and the worker handler that answers (`workers/simulation/handlers.py`). The
planners' kinds, which start from a physics state, are in workers/contract/planning.py.

Every request runs on the job's task and policy spec. Observations are normalized by
(obs_mean, obs_std) and, where obs_clip > 0, clipped to +-obs_clip.

On a tracking task, results carry tracking rows: one row of TRACKING_COLUMNS
(workers/contract/motion.py) per episode (each error and term its mean over the episode's steps,
failed 1.0 when any step failed), per step or per frame, as each kind says; other tasks leave them
empty (0 rows).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field, model_validator

from workers.contract.motion import TRACKING_COLUMNS, TRACKING_ERRORS
from workers.contract.wire import (
    BoolVector,
    IntVector,
    Matrix,
    Part,
    Request,
    Result,
    Tensor3,
    Vector,
    all_finite,
    check_normalizer,
)

Seed = Field(ge=0, lt=2**63)
WIDTH = len(TRACKING_COLUMNS)
_TERMS = len(TRACKING_ERRORS)  # the column the reward terms start at; failed is the last


def no_tracking() -> np.ndarray:
    """The tracking rows of a task that is not a tracking one."""
    return np.zeros((0, WIDTH))


def check_tracking(rows: np.ndarray, counts: tuple[int, ...], what: str) -> None:
    """Tracking rows must be one of `counts` rows of TRACKING_COLUMNS, finite, the errors
    non-negative, the reward terms within [0, 1] and failed 0 or 1."""
    if rows.shape[1:] != (WIDTH,) or rows.shape[0] not in counts:
        raise ValueError(f"{what} must be ({' or '.join(map(str, sorted(set(counts))))}, {WIDTH}), not {rows.shape}")
    if not len(rows):  # a gymnasium task's: every reply a coordinator decodes pays for this check
        return
    errors, terms, failed = rows[:, :_TERMS], rows[:, _TERMS:-1], rows[:, -1]
    # NaN fails every comparison
    if not (errors.min() >= 0 and terms.min() >= 0 and terms.max() <= 1 and np.isfinite(errors).all()):
        raise ValueError(f"{what} must be finite, errors non-negative and reward terms within [0, 1]")
    if not ((failed == 0.0) | (failed == 1.0)).all():
        raise ValueError(f"{what}: failed must be 0 or 1")


class Evaluated(Result):
    """Episode returns and lengths, statistics of the observations the policy saw, and on a tracking
    task the tracking row of each episode."""

    returns: Vector
    lengths: IntVector
    obs_count: int = Field(ge=0)
    obs_mean: Vector
    obs_m2: Vector  # sums of squared deviations from obs_mean
    tracking: Matrix = Field(default_factory=no_tracking)  # (episodes or 0, WIDTH)

    @model_validator(mode="after")
    def _consistent(self) -> Evaluated:
        if self.lengths.shape != self.returns.shape or self.obs_m2.shape != self.obs_mean.shape:
            raise ValueError("returns and lengths, obs_mean and obs_m2 must match in shape")
        check_tracking(self.tracking, (0, len(self.returns)), "tracking")
        if (self.lengths < 1).any() or self.obs_count != int(self.lengths.sum()):
            raise ValueError("episode lengths must be positive and sum to obs_count")
        if not all_finite(self.returns, self.obs_mean, self.obs_m2) or (self.obs_m2 < 0).any():
            raise ValueError("returns and observation statistics must be finite, obs_m2 non-negative")
        return self


class Evaluate(Request):
    """Act on the policy's mean (no exploration noise) for one episode from `reset(seed)` per seed."""

    KIND: ClassVar[str] = "evaluate"
    RESULT: ClassVar[type[Result]] = Evaluated
    SHARED: ClassVar[tuple[str, ...]] = ("obs_mean", "obs_std", "obs_clip")
    params: Vector
    obs_mean: Vector
    obs_std: Vector
    obs_clip: float = Field(0.0, ge=0)
    seeds: IntVector

    @model_validator(mode="after")
    def _consistent(self) -> Evaluate:
        if self.seeds.shape[0] == 0 or (self.seeds < 0).any():
            raise ValueError("at least one non-negative episode seed")
        if not all_finite(self.params):
            raise ValueError("params must be finite")
        return self

    def check_shared(self) -> None:
        check_normalizer(self.obs_mean, self.obs_std)

    def answered_by(self, result: Result) -> str | None:
        assert isinstance(result, Evaluated)
        if result.returns.shape != self.seeds.shape:
            return f"{result.returns.shape[0]} episodes, not {len(self.seeds)}"
        return None


class Visited(Result):
    """The episodes of a visit, and the states the policy acted from: every `every`-th step's
    physics state (MuJoCo's integration state) and the observation there, episode by episode."""

    episodes: Evaluated
    states: Matrix  # (K, integration state)
    obs: Matrix  # (K, obs_dim)

    @model_validator(mode="after")
    def _consistent(self) -> Visited:
        if len(self.states) != len(self.obs) or self.obs.shape[1] != self.episodes.obs_mean.shape[0]:
            raise ValueError("a state per observation, and observations of the episodes' size")
        if not all_finite(self.states, self.obs):
            raise ValueError("visited states must be finite")
        return self


class Visit(Request):
    """Evaluate's episodes, keeping the states the policy acted from every `every` steps (the
    reset's first): where DAgger's student goes, for its expert to label."""

    KIND: ClassVar[str] = "visit"
    RESULT: ClassVar[type[Result]] = Visited
    SHARED: ClassVar[tuple[str, ...]] = ("params", "obs_mean", "obs_std", "obs_clip", "every")
    params: Vector
    obs_mean: Vector
    obs_std: Vector
    obs_clip: float = Field(0.0, ge=0)
    seeds: IntVector
    every: int = Field(ge=1, le=100_000)

    @model_validator(mode="after")
    def _consistent(self) -> Visit:
        if self.seeds.shape[0] == 0 or (self.seeds < 0).any():
            raise ValueError("at least one non-negative episode seed")
        return self

    def check_shared(self) -> None:
        check_normalizer(self.obs_mean, self.obs_std)
        if not all_finite(self.params):
            raise ValueError("params must be finite")

    def answered_by(self, result: Result) -> str | None:
        assert isinstance(result, Visited)
        if result.episodes.returns.shape != self.seeds.shape:
            return f"{result.episodes.returns.shape[0]} episodes, not {len(self.seeds)}"
        return None


class SlotState(Part):
    """Where an environment slot stands between collection jobs, so that any worker continues it."""

    started: bool  # False: the slot has not run yet and begins with a reset
    physics: Vector  # MuJoCo's integration state; empty before the slot first runs
    obs: Vector  # the observation the next action answers
    steps: int = Field(ge=0)  # into the current episode
    episodes: int = Field(ge=0)  # started in this slot
    episode_return: float
    # On a tracking task, the sums of the tracking rows of the current episode's steps (WIDTH); empty
    # before the slot first runs and on other tasks.
    tracking: Vector = Field(default_factory=lambda: np.zeros(0))

    @model_validator(mode="after")
    def _finite(self) -> SlotState:
        if not all_finite(self.physics, self.obs, np.array(self.episode_return), self.tracking):
            raise ValueError("a slot's state must be finite")
        if self.tracking.shape not in ((0,), (WIDTH,)) or (self.tracking < 0).any():
            raise ValueError(f"a slot's tracking sums must be {WIDTH} non-negative numbers, or none")
        return self


class Collected(Result):
    """What a slot collected, and where it now stands."""

    obs: Matrix  # (T, obs_dim) raw observation before each action
    actions: Matrix  # (T, act_dim) sampled actions, before clipping to the action bounds
    rewards: Vector
    terminated: BoolVector
    truncated: BoolVector  # the time limit ended the episode
    final_obs: Matrix  # (K, obs_dim) the observation after each step that ended an episode
    final_steps: IntVector  # (K,) the steps at which they happened
    episode_returns: Vector  # of the episodes completed in this stretch
    episode_lengths: IntVector
    end: SlotState
    tracking: Matrix = Field(default_factory=no_tracking)  # (K or 0, WIDTH) their tracking rows

    @model_validator(mode="after")
    def _consistent(self) -> Collected:
        frames, obs_dim = self.obs.shape
        if self.actions.shape[0] != frames or any(a.shape != (frames,) for a in self._per_step()):
            raise ValueError("obs, actions, rewards, terminated and truncated need one row per step")
        if (self.terminated & self.truncated).any():
            raise ValueError("a step is terminated or truncated, not both")
        if not np.array_equal(self.final_steps, np.flatnonzero(self.terminated | self.truncated)):
            raise ValueError("final_steps must list exactly the steps that ended an episode, in order")
        if self.final_obs.shape != (len(self.final_steps), obs_dim) or self.end.obs.shape != (obs_dim,):
            raise ValueError(f"final_obs must be ({len(self.final_steps)}, {obs_dim}), end.obs ({obs_dim},)")
        if self.episode_lengths.shape != self.episode_returns.shape or (self.episode_lengths < 1).any():
            raise ValueError("episode_returns and episode_lengths must match, lengths positive")
        if not all_finite(self.obs, self.actions, self.rewards, self.final_obs, self.episode_returns):
            raise ValueError("trajectories must be finite")
        check_tracking(self.tracking, (len(self.episode_returns) if len(self.end.tracking) else 0,), "tracking")
        return self

    def _per_step(self) -> tuple[np.ndarray, ...]:
        return self.rewards, self.terminated, self.truncated


class Collect(Request):
    """Continue slot `slot` for `frames` steps of the Gaussian policy N(mean(obs), exp(log_std)): a
    new episode resets from a seed of (reset_seed, slot, episode), action noise comes from
    (noise_seed, slot)."""

    KIND: ClassVar[str] = "collect"
    RESULT: ClassVar[type[Result]] = Collected
    SHARED: ClassVar[tuple[str, ...]] = (
        "frames",
        "params",
        "log_std",
        "obs_mean",
        "obs_std",
        "obs_clip",
        "reset_seed",
        "noise_seed",
    )
    slot: int = Field(ge=0)
    frames: int = Field(ge=1, le=100_000)
    params: Vector
    log_std: Vector
    obs_mean: Vector
    obs_std: Vector
    obs_clip: float = Field(gt=0)
    reset_seed: int = Seed
    noise_seed: int = Seed
    start: SlotState

    @model_validator(mode="after")
    def _consistent(self) -> Collect:
        if self.start.obs.shape != self.obs_mean.shape:
            raise ValueError("the slot's obs must be the normalizer's size")
        if self.frames * max(self.obs_mean.shape[0], 1) > 2**25:
            raise ValueError("the request would collect more than 2**25 observation values")
        return self

    def check_shared(self) -> None:
        check_normalizer(self.obs_mean, self.obs_std)
        if not all_finite(self.params, self.log_std):
            raise ValueError("params and log_std must be finite")

    def answered_by(self, result: Result) -> str | None:
        assert isinstance(result, Collected)
        return None if result.obs.shape[0] == self.frames else f"{result.obs.shape[0]} steps, not {self.frames}"


class Recorded(Result):
    """An episode's body poses (MuJoCo's xpos, and xquat as w x y z) per frame, the reset first, and
    the task's clock at the reset (a tracking task's is the clip's time; gymnasium's starts at 0);
    on a tracking task also the reference's poses (the ghost) and the tracking row of each frame,
    which other tasks leave empty."""

    episode_return: float
    frame_dt: float = Field(gt=0)
    start_time: float = Field(ge=0, le=1e6)  # seconds
    xpos: Tensor3
    xquat: Tensor3
    ghost_xpos: Tensor3
    ghost_xquat: Tensor3
    tracking: Matrix  # (frames or 0, WIDTH)

    @model_validator(mode="after")
    def _consistent(self) -> Recorded:
        frames, bodies, three = self.xpos.shape
        if frames < 1 or three != 3 or self.xquat.shape != (frames, bodies, 4):
            raise ValueError(f"xpos {self.xpos.shape} and xquat {self.xquat.shape} must be (frames, bodies, 3 and 4)")
        tracked = self.ghost_xpos.shape[0] > 0
        ghost = ((frames, bodies, 3), (frames, bodies, 4)) if tracked else ((0, 0, 3), (0, 0, 4))
        if (self.ghost_xpos.shape, self.ghost_xquat.shape) != ghost:
            raise ValueError(f"the ghost's poses must be {ghost}")
        check_tracking(self.tracking, (frames if tracked else 0,), "tracking")
        if not all_finite(self.xpos, self.xquat, self.ghost_xpos, self.ghost_xquat, np.array(self.episode_return)):
            raise ValueError("poses and the return must be finite")
        return self


class Record(Request):
    """Record one episode of the policy acting on its mean, from `reset(seed)`, for the dashboard."""

    KIND: ClassVar[str] = "record"
    RESULT: ClassVar[type[Result]] = Recorded
    params: Vector
    obs_mean: Vector
    obs_std: Vector
    obs_clip: float = Field(0.0, ge=0)
    seed: int = Field(ge=0, lt=2**31)

    @model_validator(mode="after")
    def _consistent(self) -> Record:
        if not all_finite(self.params):
            raise ValueError("params must be finite")
        check_normalizer(self.obs_mean, self.obs_std)
        return self


class Antithetic(Result):
    """The episodes of params + noise * delta and of params - noise * delta."""

    plus: Evaluated
    minus: Evaluated


class Perturb(Request):
    """ARS's antithetic pair: evaluate params +- noise * delta on the episodes seeded by `seeds`,
    where delta ~ N(0, I) is drawn from `direction_seed` (`direction()`), as ARS's shared noise
    table would give it: a job carries a seed per direction, never a vector."""

    KIND: ClassVar[str] = "perturb"
    RESULT: ClassVar[type[Result]] = Antithetic
    SHARED: ClassVar[tuple[str, ...]] = ("params", "obs_mean", "obs_std", "noise", "seeds")
    params: Vector
    obs_mean: Vector
    obs_std: Vector
    noise: float = Field(gt=0)
    seeds: IntVector
    direction_seed: int = Seed

    def check_shared(self) -> None:
        if self.seeds.shape[0] == 0 or (self.seeds < 0).any():
            raise ValueError("at least one non-negative episode seed")
        if not all_finite(self.params):
            raise ValueError("params must be finite")
        check_normalizer(self.obs_mean, self.obs_std)

    def direction(self) -> np.ndarray:
        return np.random.default_rng(self.direction_seed).standard_normal(self.params.shape[0])

    def answered_by(self, result: Result) -> str | None:
        assert isinstance(result, Antithetic)
        if result.plus.returns.shape != self.seeds.shape or result.minus.returns.shape != self.seeds.shape:
            return f"not {len(self.seeds)} episodes each way"
        return None


class Pong(Result):
    """A ping's answer: nothing but the fact that it came back."""


class Ping(Request):
    """A job that does nothing: what the path between coordinator and worker costs by itself
    (encoding, Zenoh, the scheduler, the worker's loop), as benchmarks/dispatch_rtt.py and
    benchmarks/soak.py measure it. The job's task is built once, as for any job, and never stepped."""

    KIND: ClassVar[str] = "ping"
    RESULT: ClassVar[type[Result]] = Pong
