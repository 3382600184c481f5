"""DAgger (Ross, Gordon and Bagnell 2011): an MLP student distilled from an iLQR planner, so that a
controller runs at simulation speed without one.

Every DAgger iteration runs the student from `episodes` seeded resets (a `visit` job: on a tracking
task with `reference_init`, each from a seeded time of the clip) and keeps every `every`-th state it
acted from; `states` of them, drawn without replacement, are labelled by the expert: iLQR
(algorithms/common/lq.py) over `horizon` seconds from that state, `expert_iterations` iterations
from the zero plan (a tracking task's reference PD targets alone), on the quadratic cost of the
state's deviation from the task's target (a tracking task's reference state), as mpc's ilqr planner,
but for where a tracking task's character stands and faces on the floor (`drift_cost`, 0 by
default): the student sees the character from its root, in its heading frame, and cannot learn a
label that steers it back to the clip's root; the label is its plan's first action. With `augment`,
each labelled state also has that many perturbed copies, moved by dx ~ N(0, diag(augment_position,
augment_velocity)^2) in the tangent space, each labelled by the expert's own feedback there, u_0 +
K_0 dx (K_0 from the last backward pass at that state) clipped to the task's action bounds: data
near the states the student visits, at the cost of an observation each, not a plan (Mordatch et al.
2015 trained their network on such copies). The labels join the dataset with the observations they
answer, and the student is trained on all of it: mean squared error, Adam, `epochs` passes in
minibatches of `batch_size`, its observation normalizer the dataset's statistics. With `policy.init`
(a trial folder the coordinator reads: TrialShape.initial) the student starts as that trial's best
policy of the same layers, PPO's walker say, and keeps its normalizer and observation clip, which its
layers learnt with: from its first visit it goes where a policy that already walks goes.

With `student_cost` c the expert's cost has one more term per step, 0.5 c |u_t - s_t|^2, s_t the
action the student would take at the plan's state x_t (guided policy search's agreement term;
Levine and Koltun 2013, Mordatch and Todorov 2014; its follows return their observations for it).
A humanoid's plans from nearby states end in different local optima, so the labels are rough in the
state and a student fits their average, which no plan chose; the term has the expert choose, of its
near-optimal plans, one the student can follow. The backward pass takes each s_t as a constant (the
student's derivatives are not in it); the line search weighs the whole term.

A DAgger iteration is 2 + 2 x `expert_iterations` of the trial's iterations: the visit, the zero
plans' rollouts (a `follow` each), then per expert iteration the linearizations (a `linearize` per
step of each plan) and the line search (a `follow` per step size per plan, 0 among them: the plan
itself, so no plan's cost rises); with `augment`, one more: the copies' observations (an `observe`
per labelled state). The visit's rows carry the student's returns and tracking metrics, a
labelling's last row the student's error on the states just labelled before it trains on them (what
DAgger measures: how far the student's learning carries to where it goes) and its fit after; `best`
is the student with the highest mean return of a visit, `latest` the current one.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from algorithms.common.interface import AlgorithmSpec, Metrics, Policy, Told, TrialShape, expect, internal, reported
from algorithms.common.lq import (
    ROOT_DRIFT,
    Regularization,
    quadratic_costs,
    regularized_backward_pass,
    step_sizes,
    trajectory_cost,
)
from algorithms.common.tracking import tracking_means
from workers.contract.kinds import WIDTH, Visit, Visited
from workers.contract.planning import Follow, Followed, Linearize, Linearized, Observe, Observed
from workers.contract.policies import layout, pack, unflatten
from workers.contract.wire import Request, Result


class DaggerParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    episodes: int = Field(8, ge=1, le=10_000, description="student episodes per DAgger iteration, seeded resets")
    every: int = Field(3, ge=1, le=100_000, description="control steps between the states kept of an episode")
    states: int = Field(64, ge=1, le=100_000, description="states labelled per DAgger iteration (at most those kept)")
    horizon: float = Field(0.5, gt=0, le=30, description="seconds the expert plans ahead (at least one control step)")
    expert_iterations: int = Field(3, ge=1, le=100, description="the expert's iLQR iterations per label, from zero")
    position_cost: float = Field(1.0, ge=0, description="the expert's Q on the position tangent")
    drift_cost: float = Field(
        0.0,
        ge=0,
        description="tracking: the expert's Q on the root's horizontal translation and its turn about its vertical"
        " axis, which the student's observation (from the root, in its heading frame) does not see",
    )
    velocity_cost: float = Field(0.01, ge=0, description="the expert's Q on the velocities and activations")
    action_cost: float = Field(0.01, gt=0, description="the expert's R on the actions")
    student_cost: float = Field(
        0.0,
        ge=0,
        description="the expert's cost on each planned action's distance from the student's at that step's state"
        " (guided policy search): of its near-optimal plans, it labels one the student can follow",
    )
    line_search: int = Field(8, ge=1, le=64, description="the expert's step sizes besides 0, 1 down to 1e-3")
    augment: int = Field(0, ge=0, le=1000, description="perturbed copies of each labelled state, labelled u_0 + K_0 dx")
    augment_position: float = Field(0.02, ge=0, description="the copies' standard deviation on the position tangent")
    augment_velocity: float = Field(0.2, ge=0, description="their standard deviation on the velocities and activations")
    epochs: int = Field(20, ge=1, le=10_000, description="passes over the dataset per DAgger iteration")
    batch_size: int = Field(256, ge=1, le=1_000_000, description="samples per minibatch")
    lr: float = Field(1e-3, gt=0, description="Adam's learning rate")


@dataclass(frozen=True)
class DaggerMetrics(Metrics):
    dataset: int = reported("labelled samples so far")
    label_cost: float | None = internal("the expert's mean plan cost over the states it labels")
    train_loss: float | None = internal("the student's mean squared error over its last epoch")
    label_error: float | None = internal(
        "the student's mean squared error on the states just labelled, before it trains on them"
    )


@dataclass
class _Labelling:
    """The expert's plans, one per state being labelled (H control steps each)."""

    starts: np.ndarray  # (M, integration state)
    obs: np.ndarray  # (M, obs_dim): what the student saw there
    done: int = 0  # iLQR iterations taken
    states: np.ndarray | None = None  # (M, H + 1, integration state) along each plan
    points: np.ndarray | None = None  # (M, H + 1, nq + nv + na)
    residuals: np.ndarray | None = None  # (M, H + 1, 2 nv + na)
    actions: np.ndarray | None = None  # (M, H, act_dim)
    student: np.ndarray | None = None  # (M, H, act_dim): the student's actions along each plan
    gains: tuple[np.ndarray, np.ndarray] | None = None  # k (M, H, act_dim), K (M, H, act_dim, n): to search along
    regularization: np.ndarray | None = None  # (M, 2): each plan's mu and its rate
    feedback: np.ndarray | None = None  # (M, act_dim, n): the expert's K_0 at each start, for the copies
    moves: np.ndarray | None = None  # (M, augment, n): the copies' moves, being observed


class Dagger:
    def __init__(self, params: DaggerParams, shape: TrialShape):
        self.params, self.shape = params, shape
        self.horizon = max(1, round(params.horizon / shape.frame_dt))
        self.q, self.r = quadratic_costs(shape, params.position_cost, params.velocity_cost, params.action_cost)
        if shape.tracked:
            self.q[ROOT_DRIFT] = params.drift_cost
        self.alphas = step_sizes(params.line_search, plan_itself=True)
        torch_seed, own_seed = np.random.SeedSequence(shape.seed).spawn(2)
        self.torch_rng = torch.Generator().manual_seed(int(torch_seed.generate_state(1)[0]))
        self.rng = np.random.default_rng(own_seed)
        sizes = [shape.obs_dim, *getattr(shape.policy, "hidden", []), shape.act_dim]
        layers: list[torch.nn.Module] = []
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            layers += [torch.nn.Linear(fan_in, fan_out, dtype=torch.float64), torch.nn.Tanh()]
        self.student = torch.nn.Sequential(*layers[:-1])  # no tanh on the output
        linears = [m for m in self.student if isinstance(m, torch.nn.Linear)]
        for linear in linears:
            torch.nn.init.orthogonal_(linear.weight, 2**0.5, generator=self.torch_rng)
            torch.nn.init.zeros_(linear.bias)
        torch.nn.init.orthogonal_(linears[-1].weight, 0.01, generator=self.torch_rng)  # near zero: PD alone
        self.obs_mean, self.obs_std = np.zeros(shape.obs_dim), np.ones(shape.obs_dim)
        self.obs_clip = 0.0
        if shape.initial is not None:
            self._start_from(shape.initial, linears)
        self.optimizer = torch.optim.Adam(self.student.parameters(), lr=params.lr)
        self.data_obs, self.data_labels = np.zeros((0, shape.obs_dim)), np.zeros((0, shape.act_dim))
        self.labelling: _Labelling | None = None
        self.tracked = False
        self.best_policy: Policy | None = None

    # -- asking --------------------------------------------------------------------------------

    def ask(self) -> Sequence[Request]:
        p, job = self.params, self.labelling
        if job is None:
            seeds = self.rng.integers(0, 2**31, size=p.episodes, dtype=np.int64)
            return [
                Visit(
                    params=self._flat(),
                    obs_mean=self.obs_mean,
                    obs_std=self.obs_std,
                    obs_clip=self.obs_clip,
                    seeds=seeds,
                    every=p.every,
                )
            ]
        H, nu = self.horizon, self.shape.act_dim
        if job.moves is not None:
            return [Observe(start=s, moves=job.moves[j]) for j, s in enumerate(job.starts)]
        if job.actions is None:  # the zero plans
            return [Follow(start=s, actions=np.zeros((H, nu)), observe=self.agrees) for s in job.starts]
        assert job.states is not None and job.points is not None
        if job.gains is None:
            return [
                Linearize(start=job.states[j, i], action=job.actions[j, i])
                for j in range(len(job.starts))
                for i in range(H)
            ]
        k, K = job.gains
        return [
            Follow(
                start=s,
                actions=job.actions[j] + alpha * k[j],
                gains=K[j],
                states=job.points[j, :H],
                observe=self.agrees,
            )
            for j, s in enumerate(job.starts)
            for alpha in self.alphas
        ]

    # -- telling -------------------------------------------------------------------------------

    def tell(self, answers: Sequence[Result]) -> Told:
        job = self.labelling
        if job is None:
            [visited] = expect(answers, Visited)
            return self._visited(visited)
        if job.moves is not None:
            return self._observed(job, expect(answers, Observed))
        if job.actions is None:
            followed = expect(answers, Followed)
            self._plans(job, followed)
            job.regularization = np.tile([0.0, 1.0], (len(followed), 1))
            return Told(self._metrics(0, sum(len(f.actions) for f in followed), job), ())
        if job.gains is None:
            return self._linearized(job, expect(answers, Linearized))
        return self._searched(job, expect(answers, Followed))

    def _visited(self, visited: Visited) -> Told:
        p, episodes = self.params, visited.episodes
        self.tracked = len(episodes.tracking) > 0
        chosen = np.sort(self.rng.choice(len(visited.states), size=min(p.states, len(visited.states)), replace=False))
        self.labelling = _Labelling(starts=visited.states[chosen], obs=visited.obs[chosen])
        mean_return = float(episodes.returns.mean())
        best = self.best_policy
        improved = best is None or best.mean_return is None or mean_return > best.mean_return
        if improved:
            self.best_policy = self._policy(mean_return)
        metrics = DaggerMetrics(
            episodes=len(episodes.returns),
            env_steps=int(episodes.lengths.sum()),
            best_return=self.best_policy.mean_return if self.best_policy else None,
            mean_return=mean_return,
            dataset=len(self.data_labels),
            label_cost=None,
            train_loss=None,
            label_error=None,
            tracking=tracking_means(episodes.tracking, self.tracked),
        )
        return Told(metrics, ("best",) if improved else ())

    def _plans(self, job: _Labelling, followed: Sequence[Followed]) -> None:
        """Each plan, from the follow that rolled it out."""
        for name in ("states", "points", "residuals", "actions"):
            setattr(job, name, np.stack([getattr(f, name) for f in followed]))
        job.student = np.stack([self._along(f) for f in followed])

    def _linearized(self, job: _Labelling, linear: list[Linearized]) -> Told:
        assert job.residuals is not None and job.actions is not None and job.student is not None
        assert job.regularization is not None
        M, H = len(job.starts), self.horizon
        A = np.stack([r.A for r in linear]).reshape(M, H, *linear[0].A.shape)
        B = np.stack([r.B for r in linear]).reshape(M, H, *linear[0].B.shape)
        n, nu = A.shape[-1], B.shape[-1]
        k, K = np.zeros((M, H, nu)), np.zeros((M, H, nu, n))  # past mu's bound: no step along it
        for j in range(M):
            mu = self._mu(job.regularization[j])
            actions, r = self._effort(job.actions[j], job.student[j])
            backward = regularized_backward_pass(A[j], B[j], job.residuals[j], actions, self.q, r, self.q, mu)
            job.regularization[j] = mu.state()
            if backward is not None:
                k[j], K[j] = backward.k, backward.K
        job.gains = (k, K)
        return Told(self._metrics(0, M * H * (n + nu + 1), job), ())

    def _searched(self, job: _Labelling, candidates: list[Followed]) -> Told:
        assert job.regularization is not None
        p = self.params
        M, S = len(job.starts), len(self.alphas)
        costs = np.array([self._cost(f) if not f.diverged else np.inf for f in candidates]).reshape(M, S)
        best = np.argmin(costs, axis=1)  # the first of equals: the plan itself
        for j in range(M):
            mu = self._mu(job.regularization[j])
            mu.fall() if best[j] else mu.rise()
            job.regularization[j] = mu.state()
        self._plans(job, [candidates[j * S + best[j]] for j in range(M)])
        assert job.gains is not None
        feedback = job.gains[1][:, 0]  # every plan starts at its labelled state: K_0 is the feedback there
        job.gains, job.done = None, job.done + 1
        env_steps = sum(len(f.actions) for f in candidates)
        if job.done < p.expert_iterations:
            return Told(self._metrics(0, env_steps, job), ())
        if p.augment:
            n = feedback.shape[-1]
            scale = np.full(n, p.augment_velocity)
            scale[: self.shape.state.nv] = p.augment_position
            job.feedback, job.moves = feedback, self.rng.standard_normal((M, p.augment, n)) * scale
            return Told(self._metrics(0, env_steps, job), ())
        assert job.actions is not None
        return self._labelled(job, job.obs, job.actions[:, 0], env_steps)

    def _observed(self, job: _Labelling, observed: list[Observed]) -> Told:
        """The copies' observations in, each labelled by the expert's feedback at its state."""
        assert job.actions is not None and job.feedback is not None and job.moves is not None
        copies = job.actions[:, None, 0] + np.einsum("jan,jmn->jma", job.feedback, job.moves)
        if self.shape.act_low is not None and self.shape.act_high is not None:
            # what the expert would apply there: its workers clip every action to the task's bounds
            copies = np.clip(copies, self.shape.act_low, self.shape.act_high)
        obs = np.vstack([job.obs, *(o.obs for o in observed)])
        labels = np.vstack([job.actions[:, 0], copies.reshape(-1, self.shape.act_dim)])
        return self._labelled(job, obs, labels, 0)

    def _labelled(self, job: _Labelling, obs: np.ndarray, labels: np.ndarray, env_steps: int) -> Told:
        """The labels join the dataset and the student is trained on it."""
        assert job.actions is not None
        error = self._error(job.obs, job.actions[:, 0])  # where it went, not the copies
        self.data_obs = np.vstack([self.data_obs, obs])
        self.data_labels = np.vstack([self.data_labels, labels])
        loss = self._train()
        metrics = self._metrics(0, env_steps, job, loss, error)
        self.labelling = None
        return Told(metrics, ("latest",))

    @property
    def agrees(self) -> bool:
        return self.params.student_cost > 0

    def _along(self, followed: Followed) -> np.ndarray:
        """The student's actions at a followed plan's states (zeros where they do not count)."""
        return self._act(followed.obs[:-1]) if self.agrees else np.zeros_like(followed.actions)

    def _cost(self, followed: Followed) -> float:
        return self._plan_cost(followed.residuals, followed.actions, self._along(followed))

    def _plan_cost(self, residuals: np.ndarray, actions: np.ndarray, student: np.ndarray) -> float:
        agreement = 0.5 * self.params.student_cost * float(np.sum((actions - student) ** 2))
        return trajectory_cost(residuals, actions, self.q, self.r, self.q) + agreement

    def _effort(self, actions: np.ndarray, student: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A plan's actions and their weights as the backward pass takes them: with `student_cost` c,
        each step's 0.5 r u^2 + 0.5 c (u - s)^2 is 0.5 (r + c) (u - c s / (r + c))^2 and a constant."""
        c = self.params.student_cost
        return actions - c * student / (self.r + c), self.r + c

    def _mu(self, state: np.ndarray) -> Regularization:
        mu = Regularization()  # iLQG's schedule, as mpc's ilqr planner
        mu.load(list(state))
        return mu

    def _normalized(self, obs: np.ndarray) -> torch.Tensor:
        x = (obs - self.obs_mean) / self.obs_std
        return torch.from_numpy(np.clip(x, -self.obs_clip, self.obs_clip) if self.obs_clip else x)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        """The student's actions, as its workers apply them."""
        with torch.no_grad():
            actions = self.student(self._normalized(obs)).numpy()
        if self.shape.act_low is None or self.shape.act_high is None:
            return actions
        return np.clip(actions, self.shape.act_low, self.shape.act_high)

    def _error(self, obs: np.ndarray, labels: np.ndarray) -> float:
        """The student's mean squared error on labelled states (DAgger's measure of how far what it
        learnt carries to the states it visits next: its train loss says how well it fits the old)."""
        with torch.no_grad():
            predicted = self.student(self._normalized(obs))
        return float(torch.nn.functional.mse_loss(predicted, torch.from_numpy(labels)))

    def _train(self) -> float:
        """Fit the student to the whole dataset; its mean squared error over the last epoch."""
        p = self.params
        if self.shape.initial is None:  # a student from `policy.init` keeps the normalizer its layers learnt with
            self.obs_mean = self.data_obs.mean(axis=0)
            std = self.data_obs.std(axis=0)
            self.obs_std = np.where(std < 1e-8, 1.0, std)
        x = self._normalized(self.data_obs)
        y = torch.from_numpy(self.data_labels)
        total = 0.0
        for _ in range(p.epochs):
            total = 0.0
            for batch in torch.randperm(len(x), generator=self.torch_rng).split(p.batch_size):
                loss = torch.nn.functional.mse_loss(self.student(x[batch]), y[batch])
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                total += loss.item() * len(batch)
        return total / len(x)

    def _metrics(
        self, episodes: int, env_steps: int, job: _Labelling, loss: float | None = None, error: float | None = None
    ) -> DaggerMetrics:
        assert job.residuals is not None and job.actions is not None and job.student is not None
        label_cost = float(
            np.mean([self._plan_cost(r, a, s) for r, a, s in zip(job.residuals, job.actions, job.student)])
        )
        return DaggerMetrics(
            episodes=episodes,
            env_steps=env_steps,
            best_return=self.best_policy.mean_return if self.best_policy else None,
            mean_return=None,
            dataset=len(self.data_labels),
            label_cost=label_cost,
            train_loss=loss,
            label_error=error,
            tracking=tracking_means(np.zeros((0, WIDTH)), self.tracked),
        )

    # -- the student ---------------------------------------------------------------------------

    def _flat(self) -> np.ndarray:
        spec, shape = self.shape.policy, self.shape
        tensors = [
            t.detach().numpy() for m in self.student if isinstance(m, torch.nn.Linear) for t in (m.weight, m.bias)
        ]
        names = [name for name, _ in layout(spec, shape.obs_dim, shape.act_dim)]
        return pack(spec, shape.obs_dim, shape.act_dim, dict(zip(names, tensors)))

    def _start_from(self, initial: Policy, linears: list[torch.nn.Linear]) -> None:
        """The student as `policy.init`'s policy: its layers, normalizer and observation clip."""
        arrays = unflatten(self.shape.policy, self.shape.obs_dim, self.shape.act_dim, initial.params)
        tensors = [torch.from_numpy(array) for array in arrays.values()]  # weights, bias, layer by layer
        with torch.no_grad():
            for linear, weight, bias in zip(linears, tensors[0::2], tensors[1::2]):
                linear.weight.copy_(weight)
                linear.bias.copy_(bias)
        self.obs_mean, self.obs_std, self.obs_clip = initial.obs_mean.copy(), initial.obs_std.copy(), initial.obs_clip

    def _policy(self, mean_return: float | None) -> Policy:
        state = copy.deepcopy({"student": self.student.state_dict()})
        extras: dict[str, np.ndarray | np.generic] = {"obs_clip": np.float64(self.obs_clip)} if self.obs_clip else {}
        return Policy(self._flat(), self.obs_mean.copy(), self.obs_std.copy(), mean_return, extras, state)

    def stop(self) -> str | None:
        return None

    def policies(self) -> dict[str, Policy]:
        return {"latest": self._policy(None)} | ({} if self.best_policy is None else {"best": self.best_policy})

    def state_dict(self) -> dict[str, Any]:
        return copy.deepcopy(
            {
                "rng": self.rng.bit_generator.state,
                "torch_rng": self.torch_rng.get_state(),
                "student": self.student.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "data": [self.data_obs, self.data_labels],
                "normalizer": [self.obs_mean, self.obs_std],
                "labelling": None if self.labelling is None else _plain(self.labelling),
                "tracked": self.tracked,
                "best_policy": None if self.best_policy is None else dataclasses.asdict(self.best_policy),
            }
        )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        self.rng.bit_generator.state = state["rng"]
        self.torch_rng.set_state(state["torch_rng"])
        self.student.load_state_dict(state["student"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.data_obs, self.data_labels = state["data"]
        self.obs_mean, self.obs_std = state["normalizer"]
        job = state["labelling"]
        if job is not None:
            gains = job.pop("gains")
            # a checkpoint from before student_cost, which was then 0: the student's actions do not count
            job.setdefault("student", None if job["actions"] is None else np.zeros_like(job["actions"]))
            job = _Labelling(**job, gains=None if gains is None else (gains[0], gains[1]))
        self.labelling = job
        self.tracked = bool(state["tracked"])
        self.best_policy = None if state["best_policy"] is None else Policy(**state["best_policy"])


def _plain(job: _Labelling) -> dict[str, Any]:
    plain = vars(job).copy()
    plain["gains"] = None if job.gains is None else list(job.gains)
    return plain


ALGORITHM = AlgorithmSpec(
    summary="DAgger: an MLP student distilled from an iLQR planner on the states it visits",
    params=DaggerParams,
    metrics=DaggerMetrics,
    build=Dagger,
    policies=("mlp",),
    starts_from_policy=True,
)
