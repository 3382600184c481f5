"""Model-predictive control of any task: at every control step, plan `horizon` seconds ahead (by
sampling, or by an iLQR iteration), apply the plan's first action, and plan again from where it
leads.

With a sampling planner each iteration is one control step k. The action a_k that step applies was
chosen by the last iteration (zero at the start); the plan holds the actions of the `horizon`
seconds after it (rounded to control steps, at least one). A worker applies a_k from the state s_k
(empty: the task's start, a tracking task's clip start, another's reset from the trial's seed), the
executed step; `samples` others
simulate a_k and then the plan plus noise of standard deviation `sigma` (the first of them the plan
itself, noise-free) from s_k too, so that they plan from s_{k+1} without waiting for it: physics
is deterministic, and all of them pass through it. All are `simulate` jobs, the state travelling
in them as in samcon's. On a tracking task a sample's cost is the sum over its steps of 1 - reward
plus `root_cost` x root error, `body_cost` x body error and `end_effector_cost` x end-effector
error (metres); on another task it is the negative reward; on both, `fall_cost` for each step of
the window a termination took from it. The noise is drawn per
step, or with `knots` at that many knots over the horizon, linear between them (MJPC's splines).
The planner makes the next plan from the samples:

- `predictive_sampling` (MJPC's): the lowest-cost sample's actions.
- `mppi` (Williams et al. 2017): the samples' actions weighted by exp(-(cost - lowest) / temperature).
- `cem`: the mean of the `elites` lowest-cost samples' actions (the spread stays `sigma`).

Its first action is a_{k+1}, and the plan shifts by a step (a zero action, on a tracking task the
reference's PD targets alone, at its end).

The `ilqr` planner instead takes one iLQR iteration per control step (algorithms/common/lq.py), on
iLQR's quadratic cost of the residuals from the task's target (`position_cost`, `velocity_cost`,
`action_cost`, and on a tracking task `root_position_cost` on the root's translation, which a jump's
flight leaves to drift; the target is a tracking task's reference state, another task's model at
rest in its reference configuration: a reward has no derivatives to plan with), warm-started from the
shifted plan. It holds the plan and the trajectory it leads
to from s_k, so each control step is two of the trial's iterations: the linearization (one
`linearize` request per step of the horizon after a_k), whose backward pass gives gains, then the
line search (one `follow` request per step size, 0 among them: the plan itself), each from s_k
through a_k, the plan moved along the backward pass under its gains, and a zero action beyond the
horizon (so that the shifted plan's trajectory is known whole). The lowest-cost one is the next
plan; when it is the plan itself the regularization rises, else it falls. The executed step is
its first (deterministic physics: every candidate's first step is the same), then the plan shifts.

The trial stops when `policy.steps` steps have run, or the character
fell, or a clip that does not loop (a gymnasium task's time limit) ended. Its output, the executed
actions from the start, is the trial's best policy (an `open_loop` policy, best_policy.npz's
`offsets` with the `tracking` row of each step): `choreograph replay` plays it (another task's with
`--seed` the trial's), and a `feedback` policy takes a tracking task's as `a_hat`. Its tracking
metrics are the executed step's.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from algorithms.common.interface import AlgorithmSpec, Metrics, Policy, Told, TrialShape, expect, internal, reported
from algorithms.common.lq import (
    ROOT_TRANSLATION,
    Backward,
    Regularization,
    quadratic_costs,
    regularized_backward_pass,
    step_sizes,
    trajectory_cost,
)
from algorithms.common.tracking import open_loop, tracking_means
from workers.contract.kinds import WIDTH
from workers.contract.motion import TRACKING_COLUMNS
from workers.contract.planning import Follow, Followed, Linearize, Linearized, Simulate, Simulated
from workers.contract.policies.open_loop import OpenLoopPolicy
from workers.contract.wire import Request, Result

ERRORS = {name: TRACKING_COLUMNS.index(f"{name}_error") for name in ("root", "body", "end_effector")}


class MpcParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    planner: Literal["predictive_sampling", "mppi", "cem", "ilqr"] = Field(
        "predictive_sampling",
        description="how the next plan is made: the best sample, a weighted mean, elites, or an iLQR iteration",
    )
    horizon: float = Field(0.5, gt=0, le=30, description="seconds planned ahead (at least one control step)")
    samples: int = Field(32, ge=2, le=10_000, description="samples simulated per control step")
    sigma: float = Field(
        0.1, gt=0, description="standard deviation of the samples' actions around the plan (a tracking task's: rad)"
    )
    knots: int = Field(
        0, ge=0, le=1000, description="noise at this many knots over the horizon, linear between (0: each step)"
    )
    root_cost: float = Field(1.0, ge=0, description="tracking: cost per metre of root position error, per step")
    body_cost: float = Field(0.0, ge=0, description="tracking: cost per metre of mean body position error, per step")
    end_effector_cost: float = Field(
        0.0, ge=0, description="tracking: cost per metre of mean end-effector error, per step"
    )
    fall_cost: float = Field(3.0, ge=0, description="cost of each step of the window a fall (a termination) took")
    temperature: float = Field(0.1, gt=0, description="mppi: the weights' lambda, in units of cost")
    elites: int = Field(8, ge=1, description="cem: the lowest-cost samples averaged")
    position_cost: float = Field(1.0, ge=0, description="ilqr: Q's diagonal on the position tangent")
    root_position_cost: float = Field(
        1.0,
        ge=0,
        description="ilqr, tracking: Q's diagonal on the root's translation (metres), in place of position_cost",
    )
    velocity_cost: float = Field(0.003, ge=0, description="ilqr: Q's diagonal on the velocities and activations")
    action_cost: float = Field(0.01, gt=0, description="ilqr: R's diagonal on the actions")
    line_search: int = Field(8, ge=1, le=64, description="ilqr: step sizes tried besides 0, 1 down to 1e-3")

    @model_validator(mode="after")
    def _consistent(self) -> MpcParams:
        if self.planner == "cem" and self.elites > self.samples:
            raise ValueError(f"elites ({self.elites}) must not exceed samples ({self.samples})")
        if self.knots == 1:
            raise ValueError("knots: 0 (noise at each step) or at least 2")
        return self


@dataclass(frozen=True)
class MpcMetrics(Metrics):
    plan_cost: float = internal("cost of the plan made at this step (over its samples' window)")
    fell: float = internal("share of this step's samples that fell")
    steps_done: int = reported("control steps executed so far")
    regularization: float = internal("ilqr: mu, its backward pass's regularization (0 for the others)")


@dataclass
class _Executed:
    start: np.ndarray  # s_k: MuJoCo's integration state (empty: the clip's start)
    actions: np.ndarray  # (steps so far, act_dim)
    tracking: np.ndarray  # (steps so far, WIDTH)
    reward: float
    fell: bool = False
    clip_ended: bool = False


class _Receding:
    """What both kinds of planner share: the executed trajectory, the output, when to stop."""

    def __init__(self, params: MpcParams, shape: TrialShape):
        if not isinstance(shape.policy, OpenLoopPolicy):
            raise ValueError("mpc executes an open_loop policy")
        self.params, self.shape = params, shape
        self.steps = shape.policy.steps
        self.horizon = max(1, round(params.horizon / shape.frame_dt))  # control steps after a_k
        self.reset_seed = shape.seed % 2**31  # where the task starts (a tracking task: its clip's start)
        self.done = _Executed(np.zeros(0), np.zeros((0, shape.act_dim)), np.zeros((0, WIDTH)), 0.0)
        self.best_policy: Policy | None = None

    def _policy(self) -> Policy:
        done = self.done
        return open_loop(self.shape, self.steps, done.actions, done.tracking, done.fell, done.reward)

    def stop(self) -> str | None:
        if self.done.fell:
            return f"the character fell at step {len(self.done.actions)}"
        if len(self.done.actions) >= self.steps:
            return "the sequence is complete"
        if self.done.clip_ended:
            return "the clip ended" if self.shape.tracked else "the episode's time limit came"
        return None

    def policies(self) -> dict[str, Policy]:
        return {} if self.best_policy is None else {"best": self.best_policy}


class Mpc(_Receding):
    """mpc with a sampling planner."""

    def __init__(self, params: MpcParams, shape: TrialShape):
        super().__init__(params, shape)
        self.rng = np.random.default_rng(shape.seed)
        self.plan = np.zeros((self.horizon + 1, shape.act_dim))  # a_k, then the horizon after it
        self.asked: list[Simulate] = []

    def ask(self) -> list[Simulate]:
        p, start = self.params, self.done.start
        seeds = self.rng.integers(0, 2**63, size=p.samples, dtype=np.int64)
        executed = Simulate(start=start, seed=self.reset_seed, offsets=self.plan[:1], sigma=0.0, noise_seed=0)
        samples = [
            Simulate(
                start=start,
                seed=self.reset_seed,
                offsets=self.plan,
                sigma=p.sigma if j else 0.0,
                noise_seed=int(seed),
                fixed=1,
                knots=p.knots,
            )
            for j, seed in enumerate(seeds)
        ]
        self.asked = [executed, *samples]
        return self.asked

    def tell(self, answers: Sequence[Result]) -> Told:
        results = expect(answers, Simulated)
        if len(results) != len(self.asked):
            raise ValueError(f"expected {len(self.asked)} results, got {len(results)}")
        executed, samples = results[0], results[1:]
        costs = np.array([self._cost(q, r) for q, r in zip(self.asked[1:], samples)])
        chosen = self._next_plan(costs, [self._actions(q, r) for q, r in zip(self.asked[1:], samples)])
        done = self.done
        self.done = _Executed(
            executed.end,
            np.vstack([done.actions, executed.actions]),
            np.vstack([done.tracking, executed.tracking]),
            done.reward + executed.reward,
            fell=executed.ended,
            clip_ended=any(len(r.actions) == 1 and not r.ended for r in samples),
        )
        self.plan = np.vstack([chosen[1:], np.zeros((1, self.shape.act_dim))])
        self.asked = []
        self.best_policy = self._policy()
        metrics = MpcMetrics(
            episodes=0,
            env_steps=int(sum(len(r.actions) for r in results)),
            best_return=self.done.reward,
            mean_return=float(np.mean([r.reward for r in samples])),
            plan_cost=float(costs.min()),
            fell=float(np.mean([r.ended for r in samples])),
            steps_done=len(self.done.actions),
            regularization=0.0,
            tracking=tracking_means(executed.tracking, tracked=self.shape.tracked),
        )
        return Told(metrics, ("best",))  # the executed trajectory grew by a step

    def _cost(self, request: Simulate, r: Simulated) -> float:
        p = self.params
        lost = len(request.offsets) - len(r.actions) if r.ended else 0
        if not self.shape.tracked:
            return -r.reward + p.fall_cost * lost
        errors = r.tracking[:, list(ERRORS.values())].sum(axis=0)
        weighted = p.root_cost * errors[0] + p.body_cost * errors[1] + p.end_effector_cost * errors[2]
        return r.cost - lost + float(weighted) + p.fall_cost * lost  # r.cost counts a lost step as 1

    def _actions(self, request: Simulate, result: Simulated) -> np.ndarray:
        """The sample's actions over the whole window: those applied, then those a fall or the
        clip's end cut off, as drawn (`Simulate.sample` draws the same noise again)."""
        applied = len(result.actions)
        if applied == len(request.offsets):
            return result.actions
        return np.vstack([result.actions, request.sample()[applied:]])

    def _next_plan(self, costs: np.ndarray, actions: list[np.ndarray]) -> np.ndarray:
        p = self.params
        if p.planner == "predictive_sampling":
            return actions[int(np.argmin(costs))]  # the first of equals: the noise-free plan
        if p.planner == "mppi":
            weights = np.exp(-(costs - costs.min()) / p.temperature)
            return np.tensordot(weights / weights.sum(), np.stack(actions), axes=1)
        elites = np.argsort(costs, kind="stable")[: p.elites]
        return np.mean([actions[i] for i in elites], axis=0)

    def state_dict(self) -> dict[str, Any]:
        return copy.deepcopy({"rng": self.rng.bit_generator.state, "plan": self.plan, "done": vars(self.done)})

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        self.rng.bit_generator.state = state["rng"]
        self.plan = np.asarray(state["plan"], dtype=np.float64)
        self.done = _Executed(**state["done"])
        self.asked = []
        self.best_policy = self._policy() if len(self.done.actions) else None


@dataclass
class _Plan:
    """The plan from s_k, a_k first, and the trajectory it leads to from s_k (one state more)."""

    states: np.ndarray  # (H + 2, integration state)
    points: np.ndarray  # (H + 2, nq + nv + na)
    residuals: np.ndarray  # (H + 2, 2 nv + na)
    actions: np.ndarray  # (H + 1, act_dim)

    @classmethod
    def of(cls, followed: Followed, first: int) -> _Plan:
        """The plan a follow's trajectory holds from its step `first` on."""
        f = followed
        return cls(f.states[first:], f.points[first:], f.residuals[first:], f.actions[first:])


class IlqrMpc(_Receding):
    """mpc with the `ilqr` planner (the module's docstring)."""

    def __init__(self, params: MpcParams, shape: TrialShape):
        super().__init__(params, shape)
        self.q, self.r = quadratic_costs(shape, params.position_cost, params.velocity_cost, params.action_cost)
        if shape.tracked:
            self.q[ROOT_TRANSLATION] = params.root_position_cost
        self.alphas = step_sizes(params.line_search, plan_itself=True)
        self.mu = Regularization()  # iLQG's schedule
        self.plan: _Plan | None = None
        self.backward: Backward | None = None  # the plan's, once linearized

    def ask(self) -> Sequence[Request]:
        H, nu, start = self.horizon, self.shape.act_dim, self.done.start
        if self.plan is None:  # the zero plan, no gains
            return [Follow(start=start, seed=self.reset_seed, actions=np.zeros((H + 1, nu)))]
        plan = self.plan
        if self.backward is None:
            return [Linearize(start=plan.states[i], action=plan.actions[i]) for i in range(1, H + 1)]
        b = self.backward
        gains = np.zeros((H + 2, nu, b.K.shape[2]))
        gains[1 : H + 1] = b.K
        return [
            Follow(
                start=start,
                seed=self.reset_seed,
                actions=np.vstack([plan.actions[:1], plan.actions[1:] + alpha * b.k, np.zeros((1, nu))]),
                gains=gains,
                states=plan.points,
            )
            for alpha in self.alphas
        ]

    def tell(self, answers: Sequence[Result]) -> Told:
        if self.plan is None:
            [followed] = expect(answers, Followed)
            self.plan = _Plan.of(followed, 0)
            return Told(self._metrics(len(followed.actions), self._cost(self.plan), float(followed.terminated)), ())
        plan = self.plan
        if self.backward is None:
            linear = expect(answers, Linearized)
            A, B = np.stack([r.A for r in linear]), np.stack([r.B for r in linear])
            residuals, actions = plan.residuals[1:], plan.actions[1:]
            backward = regularized_backward_pass(A, B, residuals, actions, self.q, self.r, self.q, self.mu)
            # past the regularization's bound the plan stands: no step along it
            zero = Backward(np.zeros_like(actions), np.zeros((*actions.shape, A.shape[1])), (0.0, 0.0))
            self.backward = backward or zero
            n, nu = A.shape[1], B.shape[2]
            return Told(self._metrics(len(linear) * (n + nu + 1), self._cost(plan), 0.0), ())
        candidates = expect(answers, Followed)
        # over the horizon after a_k, as the plan's: the plan itself (alpha 0) costs what it did
        costs = [self._cost(_Plan.of(c, 0)) if not c.diverged else np.inf for c in candidates]
        best = int(np.argmin(costs))  # the first of equals: the plan itself
        self.mu.fall() if best else self.mu.rise()
        chosen = candidates[best]
        done = self.done
        self.done = _Executed(
            chosen.states[1],
            np.vstack([done.actions, chosen.actions[:1]]),
            np.vstack([done.tracking, chosen.tracking[:1]]),
            done.reward + float(chosen.rewards[0]),
            fell=chosen.length == 1 and chosen.terminated,
            clip_ended=chosen.length == 1 and not chosen.terminated,
        )
        self.plan, self.backward = _Plan.of(chosen, 1), None
        self.best_policy = self._policy()
        env_steps = sum(len(c.actions) for c in candidates)
        fell = float(np.mean([c.terminated for c in candidates]))
        metrics = self._metrics(env_steps, float(costs[best]), fell, candidates, chosen.tracking[:1])
        return Told(metrics, ("best",))

    def _cost(self, plan: _Plan) -> float:
        """The plan's cost over the horizon after a_k (the state beyond its last action included)."""
        H = self.horizon
        return trajectory_cost(plan.residuals[1 : H + 2], plan.actions[1 : H + 1], self.q, self.r, self.q)

    def _metrics(
        self,
        env_steps: int,
        cost: float,
        fell: float,
        candidates: Sequence[Followed] = (),
        executed: np.ndarray | None = None,
    ) -> MpcMetrics:
        return MpcMetrics(
            episodes=0,
            env_steps=env_steps,
            best_return=self.done.reward,
            mean_return=float(np.mean([c.episode_return for c in candidates])) if candidates else None,
            plan_cost=cost,
            fell=fell,
            steps_done=len(self.done.actions),
            regularization=self.mu.mu,
            tracking=tracking_means(np.zeros((0, WIDTH)) if executed is None else executed, self.shape.tracked),
        )

    def state_dict(self) -> dict[str, Any]:
        b = self.backward
        return copy.deepcopy(
            {
                "plan": None if self.plan is None else vars(self.plan),
                "backward": None if b is None else {"k": b.k, "K": b.K, "dV": list(b.dV)},
                "regularization": self.mu.state(),
                "done": vars(self.done),
            }
        )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        self.plan = None if state["plan"] is None else _Plan(**state["plan"])
        b = state["backward"]
        self.backward = None if b is None else Backward(b["k"], b["K"], (float(b["dV"][0]), float(b["dV"][1])))
        self.mu.load(state["regularization"])
        self.done = _Executed(**state["done"])
        self.best_policy = self._policy() if len(self.done.actions) else None


def _build(params: MpcParams, shape: TrialShape) -> Mpc | IlqrMpc:
    return IlqrMpc(params, shape) if params.planner == "ilqr" else Mpc(params, shape)


ALGORITHM = AlgorithmSpec(
    summary="MPC: receding-horizon planners (predictive sampling, MPPI, CEM, iLQR) on any task",
    params=MpcParams,
    metrics=MpcMetrics,
    build=_build,
    policies=("open_loop",),
)
