"""The kinds of request an algorithm can make of workers, and their results: each defined once, and
used as it is by the algorithm that asks, the wire (`wire.encode` derives the encoding from these
declarations) and the worker handler that answers (`workers/simulation/handlers.py`).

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


class Simulated(Result):
    """What one sampled window did: the actions applied, the tracking cost, the tracking row of each
    step, and the physics state it ended in."""

    actions: Matrix  # (steps, act_dim) the sampled offsets, clipped to the action bounds
    cost: float = Field(ge=0)  # sum over steps of 1 - reward, and 1 per step the window lost to a fall
    reward: float  # sum over the steps run
    tracking: Matrix  # (steps, WIDTH) after each step
    ended: bool  # the character fell (early termination) or the physics failed
    end: Vector  # MuJoCo's integration state after the window

    @model_validator(mode="after")
    def _consistent(self) -> Simulated:
        if self.actions.shape[0] < 1:
            raise ValueError("a window has at least one step of actions")
        check_tracking(self.tracking, (self.actions.shape[0],), "tracking")
        if not all_finite(self.actions, self.end, np.array(self.reward)):
            raise ValueError("a simulated window's numbers must be finite")
        return self


class Simulate(Request):
    """samcon's and mpc's sample: from physics state `start` (empty: the clip's start state), apply
    offsets + sigma * noise for one window of control steps, the noise drawn from `noise_seed`
    (none on the first `fixed` steps: mpc's action under way), on a tracking task. The noise is
    drawn for each step, or with `knots` at that many knots spread over the steps after the fixed
    ones and interpolated linearly between them (MJPC's splines)."""

    KIND: ClassVar[str] = "simulate"
    RESULT: ClassVar[type[Result]] = Simulated
    SHARED: ClassVar[tuple[str, ...]] = ("sigma",)
    start: Vector
    offsets: Matrix  # (window, act_dim) what the samples spread around
    sigma: float = Field(ge=0)
    noise_seed: int = Seed
    fixed: int = Field(0, ge=0)
    knots: int = Field(0, ge=0, le=1000)

    @model_validator(mode="after")
    def _consistent(self) -> Simulate:
        if not 1 <= self.offsets.shape[0] <= 1000 or not all_finite(self.offsets, self.start):
            raise ValueError("offsets must be finite, 1 to 1000 steps, and the start state finite")
        if self.fixed > self.offsets.shape[0]:
            raise ValueError(f"fixed ({self.fixed}) must not exceed the window's {self.offsets.shape[0]} steps")
        if self.knots == 1:
            raise ValueError("knots: 0 (noise per step) or at least 2")
        return self

    def sample(self) -> np.ndarray:
        rng = np.random.default_rng(self.noise_seed)
        steps, act_dim = self.offsets.shape
        noise = np.zeros((steps, act_dim))
        if not self.knots:
            noise = rng.standard_normal((steps, act_dim))
            noise[: self.fixed] = 0.0
        elif steps > self.fixed:
            at = rng.standard_normal((self.knots, act_dim))
            where = np.linspace(0.0, self.knots - 1, steps - self.fixed)
            left = np.minimum(where.astype(int), self.knots - 2)
            share = (where - left)[:, None]
            noise[self.fixed :] = (1 - share) * at[left] + share * at[left + 1]
        return self.offsets + self.sigma * noise

    def answered_by(self, result: Result) -> str | None:
        assert isinstance(result, Simulated)
        steps, act_dim = self.offsets.shape
        if result.actions.shape[1] != act_dim or result.actions.shape[0] > steps:
            return f"actions {result.actions.shape}, not up to {steps} steps of {act_dim}"
        return None


class Linearized(Result):
    """The task's dynamics over one control step, linearized where the request says: a deviation dx
    of the state and du of the action give dx' = A dx + B du one control step later, in MuJoCo's
    tangent space of the state (position tangent, velocity, actuator activation: 2 nv + na), and
    `end` is the integration state the unperturbed step ends in."""

    A: Matrix
    B: Matrix
    point: Vector  # the operating point's (qpos, qvel, act)
    end: Vector

    @model_validator(mode="after")
    def _consistent(self) -> Linearized:
        n = self.A.shape[0]
        if self.A.shape != (n, n) or self.B.shape[0] != n:
            raise ValueError(f"A must be square and B have its rows, got {self.A.shape} and {self.B.shape}")
        if not all_finite(self.A, self.B, self.point, self.end):
            raise ValueError("a linearization must be finite")
        return self


class Linearize(Request):
    """Linearize one control step of the task from physics state `start` (empty: the model's
    reference configuration at rest) with `action` held over its substeps, by finite differences of
    the whole control step (what `mjd_transitionFD` does for one physics step, for any integrator):
    what LQR and iLQR plan with."""

    KIND: ClassVar[str] = "linearize"
    RESULT: ClassVar[type[Result]] = Linearized
    SHARED: ClassVar[tuple[str, ...]] = ("eps", "centered")
    start: Vector
    action: Vector
    eps: float = Field(1e-6, gt=0, le=1e-2)  # the finite differences' step
    centered: bool = False  # centred differences (twice the cost) instead of forward ones

    @model_validator(mode="after")
    def _finite(self) -> Linearize:
        if not all_finite(self.start, self.action):
            raise ValueError("the start state and the action must be finite")
        return self

    def answered_by(self, result: Result) -> str | None:
        assert isinstance(result, Linearized)
        if result.B.shape[1] != self.action.shape[0]:
            return f"B has {result.B.shape[1]} columns for {self.action.shape[0]} actions"
        return None


class Followed(Result):
    """A trajectory followed: the states it passed through (MuJoCo's integration state, to start
    linearizations from, and (qpos, qvel, act)), the actions applied, each state less its target in
    the tangent space (what iLQR's costs weigh), each step's reward, where the episode would have
    ended and whether by a termination, whether the physics diverged, and on a tracking task the
    tracking row of each step."""

    states: Matrix  # (steps + 1, integration state) from the start on
    points: Matrix  # (steps + 1, nq + nv + na)
    actions: Matrix  # (steps, act_dim) clipped to the action bounds
    residuals: Matrix  # (steps + 1, 2 nv + na)
    rewards: Vector  # (steps,), past the episode's end too
    length: int = Field(ge=1)  # steps up to the first that ended the episode (all of them without one)
    terminated: bool  # that end was a termination (a fall), not a time limit or the clip's end
    diverged: bool  # the physics failed: the rows after it repeat the last finite state
    tracking: Matrix  # (steps or 0, WIDTH)

    @model_validator(mode="after")
    def _consistent(self) -> Followed:
        steps = self.actions.shape[0]
        if steps < 1 or any(len(m) != steps + 1 for m in (self.states, self.points, self.residuals)):
            raise ValueError("states, points and residuals need one row more than actions, which need one")
        if self.rewards.shape != (steps,) or self.length > steps:
            raise ValueError(f"{steps} rewards, and a length of at most {steps}")
        check_tracking(self.tracking, (steps, 0), "tracking")
        if not all_finite(self.states, self.points, self.actions, self.residuals, self.rewards):
            raise ValueError("a followed trajectory's numbers must be finite")
        return self

    @property
    def episode_return(self) -> float:
        return float(self.rewards[: self.length].sum())


class Follow(Request):
    """iLQR's rollout: from physics state `start` (empty: the task's reset from `seed`, a tracking
    task's clip start), apply actions[t] + gains[t] @ (x_t - states[t]) at step t, clipped to the
    action bounds (no gains: the actions as they are), and keep going past a termination (its
    quadratic costs judge the whole trajectory)."""

    KIND: ClassVar[str] = "follow"
    RESULT: ClassVar[type[Result]] = Followed
    SHARED: ClassVar[tuple[str, ...]] = ("start", "seed", "gains", "states")  # a line search's candidates'
    start: Vector
    seed: int = Field(0, ge=0, lt=2**31)
    actions: Matrix  # (steps, act_dim)
    gains: Tensor3  # (steps, act_dim, 2 nv + na), or (0, 0, 0)
    states: Matrix  # (steps, nq + nv + na), or (0, 0): the trajectory the gains act around

    @model_validator(mode="after")
    def _consistent(self) -> Follow:
        steps, act_dim = self.actions.shape
        if not 1 <= steps <= 10_000:
            raise ValueError("1 to 10,000 steps of actions")
        if self.gains.shape[0] != self.states.shape[0] or self.gains.shape[0] not in (0, steps):
            raise ValueError(f"gains and states need {steps} rows each, or none")
        if len(self.gains) and self.gains.shape[1] != act_dim:
            raise ValueError(f"gains need {act_dim} rows per step")
        if not all_finite(self.actions):
            raise ValueError("actions must be finite")
        return self

    def check_shared(self) -> None:
        if not all_finite(self.start, self.gains, self.states):
            raise ValueError("the start state, gains and states must be finite")

    def answered_by(self, result: Result) -> str | None:
        assert isinstance(result, Followed)
        return None if result.actions.shape == self.actions.shape else f"actions {result.actions.shape}"


class Pong(Result):
    """A ping's answer: nothing but the fact that it came back."""


class Ping(Request):
    """A job that does nothing: what the path between coordinator and worker costs by itself
    (encoding, Zenoh, the scheduler, the worker's loop), as benchmarks/dispatch_rtt.py and
    benchmarks/soak.py measure it. The job's task is built once, as for any job, and never stepped."""

    KIND: ClassVar[str] = "ping"
    RESULT: ClassVar[type[Result]] = Pong
