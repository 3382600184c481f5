"""The trial loop: algorithms ask, workers roll out, results are told back in request order.

An iteration's requests may be of several kinds; consecutive requests of one kind that agree on
their shared fields travel in one job. All trials of a sweep run at once: each holds at most one
iteration of jobs in the executor, which serves the trials that are furthest behind first (by
iteration, then trial number).
Trials thus advance together, and to the end of the run other trials' jobs fill the gaps that one
iteration's stragglers would leave on idle workers. A trial's numbers depend only on its config
and seed: results are applied in request order whatever order replies arrive in.

A trial ends at its budget ("finished"), or earlier when its algorithm's `stop()` gives a reason
("stopped"). Every `checkpoint.every` iterations, at its end, and when the run stops early, a
trial's state as of its last completed iteration goes to a checkpoint. A resumed trial continues
from there exactly: the iterations after it are computed again, with the same numbers.
"""

from __future__ import annotations

import copy
import hashlib
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from pydantic import BaseModel, TypeAdapter

import algorithms
from algorithms.common.interface import Policy, TrialShape
from orchestrator import checkpoints
from orchestrator.batching import requests_per_job
from orchestrator.errors import UserError
from orchestrator.executor import Completion, Executor
from orchestrator.rundir import RunDir, latest_checkpoint
from orchestrator.sweep import TrialSpec
from orchestrator.sweep_schema import Budget, CheckpointSpec
from workers.contract import wire
from workers.contract.motion import ImitateSpec
from workers.contract.policies import PolicySpec, num_params, unflatten
from workers.simulation.tasks import task_info

SUMMARY_EVERY_S = 2.0
SIDE_JOBS_WAIT_S = 30.0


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
        self.status = "pending"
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
        self._inputs: str | None = None  # digest of what a tracking task's files held
        if isinstance(spec.task, ImitateSpec):
            inputs = spec.task.model_dump_json() + TypeAdapter(PolicySpec).dump_json(spec.policy).decode()
            self._inputs = hashlib.sha256(inputs.encode()).hexdigest()

    @property
    def active(self) -> bool:
        return self.status in ("pending", "running", "waiting")

    def job_ids(self) -> list[str]:
        return list(self._jobs)

    def next_jobs(self, workers: int) -> list[wire.Job]:
        """The next iteration's jobs, each holding consecutive requests that can travel together.

        How many requests a job holds is orchestrator/batching.py's choice, judged by how long
        requests of the kind took in the last iteration; it never changes a number.
        """
        if self.started_at is None:
            self.started_at, self.status = time.monotonic() - self.elapsed_s, "running"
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
        self._settle_status()
        return row, told.changed

    def _settle_status(self) -> None:
        """Finished at the budget; stopped earlier when the algorithm says why."""
        if self.budget_reached():
            self.status = "finished"
        elif (reason := self.algorithm.stop()) is not None:
            self.status, self.reason = "stopped", reason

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
        self.status, self.reason = "pending", None
        if self.iteration:
            self._settle_status()

    def adopt(self, algorithm_state: dict[str, Any], params: BaseModel, generation: int) -> None:
        """Continue from another trial's algorithm state, with these params (population-based
        training's exploit and explore); the trial's own counts and rows stay its own."""
        self._rebuild(params)
        self.algorithm.load_state_dict(algorithm_state)
        self.generation = generation

    def _rebuild(self, params: BaseModel) -> None:
        if params != self.params:
            self.params = params
            self.algorithm = algorithms.get(self.spec.config.algorithm).build(params, trial_shape(self.spec))

    def checkpoint_meta(self) -> dict[str, Any]:
        """What a checkpoint must match to continue this trial: its id and its config bar the budget
        (a resumed run may extend the budget), and on a tracking task a digest of what the config's
        files held (the clip, the character, a feedback policy's a_hat)."""
        meta = {"trial": self.spec.id, "config": self.spec.config.model_dump(mode="json", exclude={"budget"})}
        return meta if self._inputs is None else meta | {"inputs": self._inputs}

    def fail(self, reason: str) -> None:
        self.status, self.reason = "failed", reason
        if self.started_at is not None:
            self.elapsed_s = time.monotonic() - self.started_at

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


class Observer(Protocol):
    def added(self, trial: Trial, rows: list[dict[str, Any]]) -> None:
        """A trial that joined the run while it goes (a search's next batch), with its restored rows."""

    def copied(self, trial: Trial, entry: dict[str, Any]) -> None:
        """A trial continued from another's state (population-based training): its lineage entry."""

    def iteration(self, trial: Trial, row: dict[str, Any]) -> list[wire.Job]:
        """A trial's metrics row, as it goes to metrics.jsonl; returns side jobs to run for it,
        outside any trial's numbers (the dashboard's motion recordings)."""

    def side_done(self, completion: Completion) -> None:
        """A side job came back (or failed: completion.error)."""


class Conductor(Protocol):
    """What decides which trials run and which wait (orchestrator/adaptive.py)."""

    trials: list[Trial]
    restored: dict[str, list[dict[str, Any]]]

    def iterated(self, trial: Trial, row: dict[str, Any]) -> None: ...

    def advance(self) -> list[Trial]: ...

    def changed(self) -> list[Trial]: ...

    def summary(self) -> dict[str, Any] | None: ...


def budget_used(budget: Budget, iteration: int, episodes: int, env_steps: int) -> float:
    pairs = ((budget.episodes, episodes), (budget.env_steps, env_steps), (budget.iterations, iteration))
    return max(used / limit for limit, used in pairs if limit is not None)


def run_trials(
    trials: list[Trial],
    executor: Executor,
    rundir: RunDir,
    checkpoint: CheckpointSpec,
    on_tick: Callable[[], None] = lambda: None,
    stop: Callable[[], str | None] = lambda: None,
    observer: Observer | None = None,
    conductor: Conductor | None = None,
) -> str | None:
    """Drive every active trial to its budget (or failure). `stop` is asked between events; when
    it gives a reason, every trial's last completed iteration is checkpointed, the unfinished ones
    are marked interrupted, and that reason is returned (None when all trials ended).

    `observer` sees every metrics row and may ask for side jobs, which run at the priority of the
    trial's next iteration and are waited for (up to SIDE_JOBS_WAIT_S) once the trials end.
    `conductor` (whose `trials` are `trials`) may add trials, make some wait and stop others; a
    trial that waits is checkpointed first."""
    by_id: dict[str, Trial] = {}
    side: set[str] = set()  # side jobs in flight
    # Each trial's state as of its last completed iteration, until a checkpoint holds it.
    unsaved: dict[str, dict[str, Any]] = {}

    def join(new: list[Trial]) -> None:
        for trial in new:
            by_id[trial.spec.id] = trial
            rundir.start_trial(trial.spec.id, trial.spec.config.model_dump(mode="json") | {"seed": trial.spec.seed})

    def summary() -> None:
        rundir.write_summary([t.summary() for t in trials], conductor.summary() if conductor else None)

    def settle() -> bool:
        """Decisions, checkpoints of trials that wait or ended, and the next iteration of the
        others; True when a checkpoint was written."""
        saved = False
        if conductor is not None:
            new = conductor.advance()
            join(new)
            for trial in new:
                if observer is not None:
                    observer.added(trial, conductor.restored[trial.spec.id])
            for trial in conductor.changed():  # saved before any trial goes on: resume re-makes nothing
                saved |= _save(trial, trial.state(), rundir, checkpoint)
                unsaved.pop(trial.spec.id, None)
                if observer is not None:
                    observer.copied(trial, trial.lineage[-1])
        for trial in trials:
            if trial.status == "waiting" or not trial.active:
                saved |= _save(trial, unsaved.pop(trial.spec.id, None), rundir, checkpoint)
            elif trial.status in ("pending", "running") and not trial.job_ids():
                _submit(trial, executor)
        return saved

    join(trials)
    settle()
    summary()
    last_summary = time.monotonic()
    reason = None
    while any(trial.active for trial in trials):
        reason = stop()
        if reason is not None:
            break
        for done in executor.wait(0.25):
            if done.job_id in side and observer is not None:
                side.discard(done.job_id)
                observer.side_done(done)
                continue
            trial = by_id[done.job_id.split("/", 1)[0]]
            if not trial.active:
                continue
            if done.error is not None:
                executor.cancel(trial.job_ids())
                trial.fail(f"job {done.job_id}: {done.error}")
                continue
            if done.reply is None or not trial.take(done.job_id, done.reply):
                continue
            row, changed = trial.finish_iteration()
            rundir.append_metrics(trial.spec.id, row)
            if conductor is not None:
                conductor.iterated(trial, row)
            for job in observer.iteration(trial, row) if observer else ():
                executor.submit(job, (trial.iteration, trial.index, -1))
                side.add(job.job_id)
            policies = trial.algorithm.policies()
            for name in changed:
                rundir.save_policy(trial.spec.id, name, trial.policy_arrays(policies[name]), policies[name].torch_state)
            unsaved[trial.spec.id] = trial.state()
            if trial.iteration % checkpoint.every == 0:
                _save(trial, unsaved.pop(trial.spec.id), rundir, checkpoint)
                last_summary = 0.0  # the summary says which iteration resumes
        if settle():
            last_summary = 0.0
        on_tick()
        if time.monotonic() - last_summary > SUMMARY_EVERY_S:
            summary()
            last_summary = time.monotonic()
    deadline = time.monotonic() + SIDE_JOBS_WAIT_S
    while side and reason is None and time.monotonic() < deadline:
        for done in executor.wait(0.25):
            if done.job_id in side and observer is not None:
                side.discard(done.job_id)
                observer.side_done(done)
        reason = stop()
    executor.cancel(list(side))
    if reason is not None:
        for trial in trials:
            executor.cancel(trial.job_ids())
            _save(trial, unsaved.pop(trial.spec.id, None), rundir, checkpoint)
            if trial.active:
                trial.status = "interrupted"
    summary()
    return reason


def restore_trial(trial: Trial, rundir: RunDir, warn: Callable[[str], None]) -> list[dict[str, Any]]:
    """Put a trial back where its newest intact checkpoint left it (or at the start when it has
    none), in memory only; returns its metrics rows up to there. Writes nothing, so a resume
    refused afterwards leaves the run directory as it was."""
    found = latest_checkpoint(rundir.checkpoint_dir(trial.spec.id), warn)
    if found is None:
        return []
    meta, state = found
    path = rundir.checkpoint_dir(trial.spec.id) / f"{meta['iteration']:08d}.ckpt"
    for key, value in trial.checkpoint_meta().items():
        if meta.get(key) == value:
            continue
        if key == "inputs":
            raise UserError(
                f"{path}: the clip, character or a_hat files of trial {trial.spec.id} changed since this "
                "checkpoint was written; restore them to resume"
            )
        raise UserError(f"{path}: written for another {key} than trial {trial.spec.id} now has: {meta.get(key)!r}")
    try:
        trial.restore(state)
    except (KeyError, IndexError, TypeError, AttributeError, ValueError, RuntimeError) as exc:  # intact, not its state
        raise UserError(f"{path}: does not fit trial {trial.spec.id}: {type(exc).__name__}: {exc}") from None
    trial.checkpoint = trial.iteration
    return rundir.checkpointed_metrics(trial.spec.id, trial.iteration)


def settle_trial(trial: Trial, rundir: RunDir) -> None:
    """Make a restored trial's files match its state: metrics cut back to its iteration, policy
    files as of then."""
    rundir.cut_metrics(trial.spec.id, trial.iteration)
    for name, policy in trial.algorithm.policies().items():
        rundir.save_policy(trial.spec.id, name, trial.policy_arrays(policy), policy.torch_state)


def _save(trial: Trial, state: dict[str, Any] | None, rundir: RunDir, checkpoint: CheckpointSpec) -> bool:
    """Checkpoint `state` (the trial's, as of its last completed iteration), if there is one."""
    if state is None:
        return False
    rundir.sync_metrics(trial.spec.id)  # the rows a checkpoint covers are on disk before it is
    data = checkpoints.encode(trial.checkpoint_meta() | {"iteration": state["iteration"]}, state)
    rundir.write_checkpoint(trial.spec.id, state["iteration"], data, checkpoint.keep)
    if state["lineage"]:
        rundir.write_lineage(trial.spec.id, state["lineage"])
    trial.checkpoint = state["iteration"]
    return True


def _submit(trial: Trial, executor: Executor) -> None:
    for position, job in enumerate(trial.next_jobs(executor.workers)):
        executor.submit(job, (trial.iteration, trial.index, position))
