"""A trial: one configuration and seed, its algorithm, its counts and its status.

An iteration's requests may be of several kinds; consecutive requests of one kind that agree on
their shared fields travel in one job. A trial's numbers depend only on its config and seed: its
results are told back in request order whatever order replies arrive in.

A trial ends at its budget ("finished"), or earlier when its algorithm's `stop()` gives a reason
("stopped"). Its state as of its last completed iteration (`state()`) is what a checkpoint holds;
a trial restored from it continues exactly. Its status changes only through its own methods, which
the run loop (orchestrator/loop.py) calls.
"""

from __future__ import annotations

import copy
import hashlib
import time
from typing import Any

import numpy as np
from pydantic import BaseModel, TypeAdapter

import algorithms
from algorithms.common.interface import Policy, TrialShape
from orchestrator import initial
from orchestrator.batching import requests_per_job
from orchestrator.sweep import TrialSpec
from orchestrator.sweep_schema import Budget
from orchestrator.trial_status import TrialStatus
from workers.contract import wire
from workers.contract.motion import ImitateSpec
from workers.contract.policies import PolicySpec, num_params, unflatten
from workers.simulation.tasks import task_info


def trial_shape(spec: TrialSpec) -> TrialShape:
    config = spec.config
    info = task_info(spec.task)
    return TrialShape(
        obs_dim=info.obs_dim,
        act_dim=info.act_dim,
        policy=spec.policy,
        n_params=num_params(spec.policy, info.obs_dim, info.act_dim),
        seed=spec.seed,
        episodes=config.budget.episodes,
        env_steps=config.budget.env_steps,
        iterations=config.budget.iterations,
        frame_dt=info.frame_dt,
        state=info.state,
        tracked=info.tracked,
        act_low=info.act_low,
        act_high=info.act_high,
        initial=spec.initial,
    )


class Trial:
    def __init__(self, spec: TrialSpec, index: int):
        self.spec = spec
        self.index = index
        self.info = task_info(spec.task)
        self.params = spec.params  # the algorithm's: population-based training may change them
        self.algorithm = algorithms.get(spec.config.algorithm).build(spec.params, trial_shape(spec))
        self.generation = 0  # population-based training's last decision this trial went through
        self.lineage: list[dict[str, Any]] = []  # whom it copied, when, with which params
        self.status = TrialStatus.PENDING
        self.reason: str | None = None
        self.iteration = self.episodes = self.env_steps = 0
        self.best_return: float | None = None
        self.last_mean_return: float | None = None
        self.started_at: float | None = None
        self.elapsed_s = 0.0
        self.steps_per_s = 0.0  # over the last iteration
        self._results: list[wire.Result | None] = []  # one per request, None until its job is back
        self._jobs: dict[str, range] = {}  # job id -> the requests it holds
        self._kinds: dict[str, str] = {}  # job id -> its kind
        self._job_seconds: dict[str, list[tuple[float, int]]] = {}  # kind -> (seconds, requests) per job
        # Per kind: worker seconds per request, judged by the last iteration, for batching.
        self._seconds_per_request: dict[str, float] = {}
        self.checkpoint: int | None = None  # iteration of the newest checkpoint on disk
        self._inputs: str | None = None  # digest of what the config's files held
        held = []
        if isinstance(spec.task, ImitateSpec):
            held.append(spec.task.model_dump_json() + TypeAdapter(PolicySpec).dump_json(spec.policy).decode())
        if spec.initial is not None:
            held.append(initial.digest(spec.initial))
        if held:
            self._inputs = hashlib.sha256("".join(held).encode()).hexdigest()

    @property
    def active(self) -> bool:
        return self.status.active

    def job_ids(self) -> list[str]:
        return list(self._jobs)

    def next_jobs(self, workers: int) -> list[wire.Job]:
        """The next iteration's jobs, each holding consecutive requests that can travel together.

        How many requests a job holds is orchestrator/batching.py's choice, judged by how long
        requests of the kind took in the last iteration; it never changes a number.
        """
        if self.started_at is None:
            self.started_at, self.status = time.monotonic() - self.elapsed_s, TrialStatus.RUNNING
        requests = list(self.algorithm.ask())
        self._results = [None] * len(requests)
        self._jobs, self._kinds = {}, {}
        jobs = []
        start = 0
        while start < len(requests):
            run = start + 1  # requests[start:run] can share a job
            while run < len(requests) and requests[start].batches_with(requests[run]):
                run += 1
            seconds = self._seconds_per_request.get(requests[start].KIND)
            per_job = requests_per_job(seconds, run - start, workers)
            for first in range(start, run, per_job):
                last = min(first + per_job, run)
                job_id = f"{self.spec.id}/i{self.iteration}/{first}-{last}"
                self._jobs[job_id], self._kinds[job_id] = range(first, last), requests[start].KIND
                batch = tuple(requests[first:last])
                jobs.append(wire.Job(job_id=job_id, task=self.spec.task, policy=self.spec.policy, requests=batch))
            start = run
        return jobs

    def take(self, job_id: str, reply: wire.Reply) -> bool:
        """Store a job's results; True once the iteration has all of them."""
        for index, result in zip(self._jobs[job_id], reply.results):
            self._results[index] = result
        self._job_seconds.setdefault(self._kinds[job_id], []).append((reply.seconds, len(reply.results)))
        return all(r is not None for r in self._results)

    def finish_iteration(self) -> tuple[dict[str, Any], tuple[str, ...]]:
        """Tell the algorithm; returns this iteration's metrics row and the policies it changed."""
        told = self.algorithm.tell([r for r in self._results if r is not None])
        metrics = told.metrics.row()
        for kind, jobs in self._job_seconds.items():
            self._seconds_per_request[kind] = sum(s for s, _ in jobs) / sum(n for _, n in jobs)
        self._results, self._jobs, self._kinds, self._job_seconds = [], {}, {}, {}
        self.iteration += 1
        self.episodes += metrics.pop("episodes")
        steps = metrics.pop("env_steps")
        self.env_steps += steps
        self.best_return = metrics["best_return"]
        self.last_mean_return = metrics["mean_return"]
        elapsed = time.monotonic() - (self.started_at or time.monotonic())
        self.steps_per_s = steps / max(elapsed - self.elapsed_s, 1e-9)
        self.elapsed_s = elapsed
        row = {
            "iteration": self.iteration,
            "episodes": self.episodes,
            "env_steps": self.env_steps,
            **metrics,
            "elapsed_s": round(self.elapsed_s, 3),
            "wall_time": round(time.time(), 3),
        }
        self.settle()
        return row, told.changed

    def ending(self) -> tuple[TrialStatus, str | None] | None:
        """What its own state says: finished at the budget, stopped earlier when the algorithm says
        why (with the reason); None while it goes on, and before its first iteration."""
        if not self.iteration:
            return None
        if self.budget_reached():
            return TrialStatus.FINISHED, None
        reason = self.algorithm.stop()
        return None if reason is None else (TrialStatus.STOPPED, reason)

    def settle(self) -> None:
        """End the trial if its own state says so (after an iteration, or restored)."""
        if (ending := self.ending()) is not None:
            self.status, self.reason = ending

    def wait(self) -> None:
        self.status = TrialStatus.WAITING

    def go_on(self) -> None:
        self.status = TrialStatus.RUNNING

    def stop(self, reason: str) -> None:
        """Ended before its budget by a schedule (its own algorithm's reasons come by `settle`)."""
        self.status, self.reason = TrialStatus.STOPPED, reason

    def fail(self, reason: str) -> None:
        self.status, self.reason = TrialStatus.FAILED, reason
        if self.started_at is not None:
            self.elapsed_s = time.monotonic() - self.started_at

    def interrupt(self) -> None:
        """The run stops before the trial ended."""
        if self.active:
            self.status = TrialStatus.INTERRUPTED

    def budget_used(self) -> float:
        """How far along the budget the trial is: 1.0 once any of its limits is reached."""
        return budget_used(self.spec.config.budget, self.iteration, self.episodes, self.env_steps)

    def budget_reached(self) -> bool:
        return self.budget_used() >= 1.0

    def state(self) -> dict[str, Any]:
        """Everything needed to continue from the end of the last completed iteration."""
        return {
            "iteration": self.iteration,
            "episodes": self.episodes,
            "env_steps": self.env_steps,
            "best_return": self.best_return,
            "last_mean_return": self.last_mean_return,
            "elapsed_s": self.elapsed_s,
            "seconds_per_request": dict(self._seconds_per_request),
            "params": self.params.model_dump(mode="json"),
            "generation": self.generation,
            "lineage": copy.deepcopy(self.lineage),
            "algorithm": self.algorithm.state_dict(),
        }

    def restore(self, state: dict[str, Any]) -> None:
        """Continue from a checkpoint's state (a fresh trial's: it stays pending until the run loop
        settles it as it joins)."""
        # Checkpoints of earlier releases hold none of these: their params were the spec's.
        if "params" in state:
            self._rebuild(type(self.params).model_validate(state["params"]))
        self.generation, self.lineage = state.get("generation", 0), copy.deepcopy(state.get("lineage", []))
        self.algorithm.load_state_dict(state["algorithm"])
        self.iteration, self.episodes, self.env_steps = state["iteration"], state["episodes"], state["env_steps"]
        self.best_return, self.last_mean_return = state["best_return"], state["last_mean_return"]
        self.elapsed_s = state["elapsed_s"]
        # Only a hint for batching, which changes no number: checkpoints before v2 held one float.
        self._seconds_per_request = dict(state.get("seconds_per_request", {}))
        self.checkpoint = self.iteration

    def adopt(self, algorithm_state: dict[str, Any], params: BaseModel, generation: int, entry: dict[str, Any]) -> None:
        """Continue from another trial's algorithm state, with these params (population-based
        training's exploit and explore), `entry` saying so in its lineage; the trial's own counts
        and rows stay its own."""
        self._rebuild(params)
        self.algorithm.load_state_dict(algorithm_state)
        self.generation = generation
        self.lineage.append(entry)

    def _rebuild(self, params: BaseModel) -> None:
        if params != self.params:
            self.params = params
            self.algorithm = algorithms.get(self.spec.config.algorithm).build(params, trial_shape(self.spec))

    def checkpoint_meta(self) -> dict[str, Any]:
        """What a checkpoint must match to continue this trial: its id and its config bar the budget
        (a resumed run may extend the budget), and a digest of what the config's files held (a
        tracking task's clip and character, a feedback policy's a_hat, the policy `policy.init` names)."""
        meta = {"trial": self.spec.id, "config": self.spec.config.model_dump(mode="json", exclude={"budget"})}
        return meta if self._inputs is None else meta | {"inputs": self._inputs}

    def policy_arrays(self, policy: Policy) -> dict[str, np.ndarray | np.generic]:
        """A policy as plain numpy arrays (layers, normalizer, action bounds, algorithm extras)."""
        arrays = unflatten(self.spec.policy, self.info.obs_dim, self.info.act_dim, policy.params)
        return {
            **arrays,
            "obs_mean": policy.obs_mean,
            "obs_std": policy.obs_std,
            "act_low": self.info.act_low,
            "act_high": self.info.act_high,
            **policy.extras,
            **({} if policy.mean_return is None else {"mean_return": np.float64(policy.mean_return)}),
        }

    def summary(self) -> dict[str, Any]:
        row = {
            "id": self.spec.id,
            "seed": self.spec.seed,
            "config": self.spec.varied,
            "status": self.status,
            "iterations": self.iteration,
            "episodes": self.episodes,
            "env_steps": self.env_steps,
            "best_return": self.best_return,
            "final_mean_return": self.last_mean_return,
            "elapsed_s": round(self.elapsed_s, 3),
            "checkpoint": self.checkpoint,
        }
        if self.lineage:  # population-based training changed its params: what they are now
            row["params"] = self.lineage[-1]["params"]
        if self.reason is not None:
            row["reason"] = self.reason
        return row


def budget_used(budget: Budget, iteration: int, episodes: int, env_steps: int) -> float:
    pairs = ((budget.episodes, episodes), (budget.env_steps, env_steps), (budget.iterations, iteration))
    return max(used / limit for limit, used in pairs if limit is not None)
