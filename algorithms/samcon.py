"""SAMCON (Liu et al. 2010): sampling-based reconstruction of a clip's open-loop control.

The clip's first `policy.steps` control steps are reconstructed window by window. Each iteration
is one window of `window` steps: `samples` samples spread evenly over the `keep` states kept from
the last window, each one's PD-target offsets drawn around the offsets its own path applied in the
last window (zero at first), with standard deviation `sigma`. A worker simulates each sample from
its kept state, which travels in the job, and returns the offsets it applied, its tracking cost
(1 - reward per step, and a full step's cost for each step a fall takes from the window) and the
state it ended in. The `keep` paths of lowest total cost carry on, those that fell only when no
other is left. The trial stops when the sequence is complete; its output, the best path's offsets
from the clip's start, is the trial's best policy (an `open_loop` policy: best_policy.npz's
`offsets`, with the `tracking` row of each step). Its tracking metrics are the means over the best
path's steps of the latest window (`success`: the share of them that did not fail).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from algorithms.common.interface import AlgorithmSpec, Metrics, Policy, Told, TrialShape, expect, reported
from algorithms.common.tracking import open_loop, tracking_means
from workers.contract.kinds import WIDTH
from workers.contract.planning import Simulate, Simulated
from workers.contract.policies.open_loop import OpenLoopPolicy
from workers.contract.wire import Result


class SamconParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    window: int = Field(3, ge=1, le=1000, description="control steps per window (3: 0.1 s at 30 Hz, as SAMCON)")
    samples: int = Field(200, ge=1, le=100_000, description="samples simulated per window")
    keep: int = Field(10, ge=1, description="states (and their paths) kept after each window")
    sigma: float = Field(0.1, ge=0, description="standard deviation (rad) of the offsets around the last window's")

    @model_validator(mode="after")
    def _keep_within_samples(self) -> SamconParams:
        if self.keep > self.samples:
            raise ValueError(f"keep ({self.keep}) must not exceed samples ({self.samples})")
        return self


@dataclass(frozen=True)
class SamconMetrics(Metrics):
    best_cost: float = reported("total tracking cost of the best path so far")
    fell: float = reported("share of this window's samples that fell")
    steps_done: int = reported("control steps of the sequence reconstructed so far")


@dataclass
class _Path:
    start: np.ndarray  # where it stands: MuJoCo's integration state (empty: the clip's start)
    actions: np.ndarray  # (steps so far, act_dim)
    tracking: np.ndarray  # (steps so far, WIDTH)
    cost: float
    reward: float
    ended: bool


class Samcon:
    def __init__(self, params: SamconParams, shape: TrialShape):
        if not isinstance(shape.policy, OpenLoopPolicy):
            raise ValueError("samcon reconstructs an open_loop policy")
        self.params, self.shape = params, shape
        self.steps = shape.policy.steps
        self.rng = np.random.default_rng(shape.seed)
        self.paths = [_Path(np.zeros(0), np.zeros((0, shape.act_dim)), np.zeros((0, WIDTH)), 0.0, 0.0, False)]
        self.asked: list[tuple[int, Simulate]] = []
        self.best_policy: Policy | None = None
        self.clip_ended = False  # a clip that does not loop ended before the sequence

    def _window(self) -> int:
        return min(self.params.window, self.steps - len(self.paths[0].actions))

    def ask(self) -> list[Simulate]:
        p, window = self.params, self._window()
        seeds = self.rng.integers(0, 2**63, size=p.samples, dtype=np.int64)
        self.asked = []
        for j, seed in enumerate(seeds):
            parent = j % len(self.paths)
            path = self.paths[parent]
            last = path.actions[-window:] if len(path.actions) else np.zeros((window, self.shape.act_dim))
            if len(last) < window:  # the last window was shorter: its last offsets go on
                last = np.vstack([last, np.repeat(last[-1:], window - len(last), axis=0)])
            request = Simulate(start=path.start, offsets=last, sigma=p.sigma, noise_seed=int(seed))
            self.asked.append((parent, request))
        return [request for _, request in self.asked]

    def tell(self, answers: Sequence[Result]) -> Told:
        results = expect(answers, Simulated)
        if len(results) != len(self.asked):
            raise ValueError(f"expected {len(self.asked)} results, got {len(results)}")
        candidates = []
        for (parent, _), r in zip(self.asked, results):
            path = self.paths[parent]
            candidates.append(
                _Path(
                    r.end,
                    np.vstack([path.actions, r.actions]),
                    np.vstack([path.tracking, r.tracking]),
                    path.cost + r.cost,
                    path.reward + r.reward,
                    path.ended or r.ended,
                )
            )
        order = sorted(range(len(candidates)), key=lambda i: (candidates[i].ended, candidates[i].cost))
        self.paths = [candidates[i] for i in order[: self.params.keep]]
        window = len(self.asked[0][1].offsets)
        self.clip_ended = any(len(r.actions) < window and not r.ended for r in results)
        self.asked = []
        best = self.paths[0]
        self.best_policy = self._policy(best)
        metrics = SamconMetrics(
            episodes=0,
            env_steps=int(sum(len(r.actions) for r in results)),
            best_return=best.reward,
            mean_return=float(np.mean([r.reward for r in results])),
            best_cost=best.cost,
            fell=float(np.mean([r.ended for r in results])),
            steps_done=len(best.actions),
            tracking=tracking_means(best.tracking[-len(results[order[0]].actions) :], tracked=True),
        )
        return Told(metrics, ("best",))  # the best path grew by a window

    def _policy(self, path: _Path) -> Policy:
        return open_loop(self.shape, self.steps, path.actions, path.tracking, path.ended, path.reward)

    def stop(self) -> str | None:
        if len(self.paths[0].actions) >= self.steps:
            return "the sequence is complete"
        return "the clip ended before the sequence" if self.clip_ended else None

    def policies(self) -> dict[str, Policy]:
        return {} if self.best_policy is None else {"best": self.best_policy}

    def state_dict(self) -> dict[str, Any]:
        paths = [vars(p) for p in self.paths]
        return copy.deepcopy({"rng": self.rng.bit_generator.state, "paths": paths, "clip_ended": self.clip_ended})

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        self.rng.bit_generator.state = state["rng"]
        self.paths = [_Path(**p) for p in state["paths"]]
        self.clip_ended = state["clip_ended"]
        self.asked = []
        self.best_policy = self._policy(self.paths[0]) if len(self.paths[0].actions) else None


ALGORITHM = AlgorithmSpec(
    summary="SAMCON: sampling-based reconstruction of a clip's open-loop control, window by window",
    params=SamconParams,
    metrics=SamconMetrics,
    build=Samcon,
    policies=("open_loop",),
    tracking_only=True,
)
