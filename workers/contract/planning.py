"""The planners' kinds of request (samcon's, LQR's, iLQR's, mpc's and DAgger's expert's), and their
results: each starts from a physics state that travels in it, MuJoCo's integration state (empty:
the task's own start), and none runs a policy's actor. Defined as workers/contract/kinds.py defines
the others.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field, model_validator

from workers.contract.kinds import Seed, check_tracking
from workers.contract.wire import Matrix, Request, Result, Tensor3, Vector, all_finite


class Simulated(Result):
    """What one sampled window did: the actions applied, the tracking cost, the tracking row of each
    step (on a tracking task), and the physics state it ended in."""

    actions: Matrix  # (steps, act_dim) the sampled offsets, clipped to the action bounds
    cost: float  # sum over steps of 1 - reward, and 1 per step the window lost to a fall
    reward: float  # sum over the steps run
    tracking: Matrix  # (steps, WIDTH) after each step; (0, WIDTH) on another task
    ended: bool  # the character fell (early termination) or the physics failed
    end: Vector  # MuJoCo's integration state after the window

    @model_validator(mode="after")
    def _consistent(self) -> Simulated:
        if self.actions.shape[0] < 1:
            raise ValueError("a window has at least one step of actions")
        check_tracking(self.tracking, (self.actions.shape[0], 0), "tracking")
        if not all_finite(self.actions, self.end, np.array([self.reward, self.cost])):
            raise ValueError("a simulated window's numbers must be finite")
        return self


class Simulate(Request):
    """samcon's and mpc's sample: from physics state `start` (empty: the task's reset from `seed`,
    a tracking task's clip start), apply offsets + sigma * noise for one window of control steps,
    the noise drawn from `noise_seed` (none on the first `fixed` steps: mpc's action under way). The
    noise is drawn for each step, or with `knots` at that many knots spread over the steps after the
    fixed ones and interpolated linearly between them (MJPC's splines). The window ends early where
    the episode would: a fall, a clip that does not loop ending, a gymnasium task's time limit."""

    KIND: ClassVar[str] = "simulate"
    RESULT: ClassVar[type[Result]] = Simulated
    SHARED: ClassVar[tuple[str, ...]] = ("sigma", "seed")
    start: Vector
    seed: int = Field(0, ge=0, lt=2**31)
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
    ended and whether by a termination, whether the physics diverged, on a tracking task the
    tracking row of each step, and if asked the task's observation at each state."""

    states: Matrix  # (steps + 1, integration state) from the start on
    points: Matrix  # (steps + 1, nq + nv + na)
    actions: Matrix  # (steps, act_dim) clipped to the action bounds
    residuals: Matrix  # (steps + 1, 2 nv + na)
    rewards: Vector  # (steps,), past the episode's end too
    length: int = Field(ge=1)  # steps up to the first that ended the episode (all of them without one)
    terminated: bool  # that end was a termination (a fall), not a time limit or the clip's end
    diverged: bool  # the physics failed: the rows after it repeat the last finite state
    tracking: Matrix  # (steps or 0, WIDTH)
    obs: Matrix = Field(default_factory=lambda: np.zeros((0, 0)))  # (steps + 1, obs_dim), or none unasked

    @model_validator(mode="after")
    def _consistent(self) -> Followed:
        steps = self.actions.shape[0]
        if steps < 1 or any(len(m) != steps + 1 for m in (self.states, self.points, self.residuals)):
            raise ValueError("states, points and residuals need one row more than actions, which need one")
        if self.rewards.shape != (steps,) or self.length > steps:
            raise ValueError(f"{steps} rewards, and a length of at most {steps}")
        check_tracking(self.tracking, (steps, 0), "tracking")
        if len(self.obs) not in (0, steps + 1):
            raise ValueError(f"{steps + 1} observations, or none")
        if not all_finite(self.states, self.points, self.actions, self.residuals, self.rewards, self.obs):
            raise ValueError("a followed trajectory's numbers must be finite")
        return self

    @property
    def episode_return(self) -> float:
        return float(self.rewards[: self.length].sum())


class Follow(Request):
    """iLQR's rollout: from physics state `start` (empty: the task's reset from `seed`, a tracking
    task's clip start), apply actions[t] + gains[t] @ (x_t - states[t]) at step t, clipped to the
    action bounds (no gains: the actions as they are), and keep going past a termination (its
    quadratic costs judge the whole trajectory); with `observe`, return what a policy would see at
    each state."""

    KIND: ClassVar[str] = "follow"
    RESULT: ClassVar[type[Result]] = Followed
    SHARED: ClassVar[tuple[str, ...]] = ("start", "seed", "gains", "states")  # a line search's candidates'
    start: Vector
    seed: int = Field(0, ge=0, lt=2**31)
    actions: Matrix  # (steps, act_dim)
    gains: Tensor3 = Field(default_factory=lambda: np.zeros((0, 0, 0)))  # (steps, act_dim, 2 nv + na), or none
    states: Matrix = Field(default_factory=lambda: np.zeros((0, 0)))  # (steps, nq + nv + na): what the gains act around
    observe: bool = False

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
        if result.actions.shape != self.actions.shape:
            return f"actions {result.actions.shape}"
        return None if (len(result.obs) > 0) == self.observe else f"{len(result.obs)} observations"


class Observed(Result):
    """The task's observation at each moved state: what a policy would see there."""

    obs: Matrix  # (moves, obs_dim)

    @model_validator(mode="after")
    def _finite(self) -> Observed:
        if not all_finite(self.obs):
            raise ValueError("observations must be finite")
        return self


class Observe(Request):
    """The task's observations at physics state `start` moved by each row of `moves` in its tangent
    space (positions through `mj_integratePos`, velocities, activations): DAgger's perturbed copies
    of a state its expert labelled."""

    KIND: ClassVar[str] = "observe"
    RESULT: ClassVar[type[Result]] = Observed
    start: Vector
    moves: Matrix  # (moves, 2 nv + na)

    @model_validator(mode="after")
    def _consistent(self) -> Observe:
        if not 1 <= self.moves.shape[0] <= 10_000 or not all_finite(self.start, self.moves):
            raise ValueError("1 to 10,000 finite moves, and a finite start state")
        return self

    def answered_by(self, result: Result) -> str | None:
        assert isinstance(result, Observed)
        moves = self.moves.shape[0]
        return None if result.obs.shape[0] == moves else f"{result.obs.shape[0]} observations, not {moves}"
