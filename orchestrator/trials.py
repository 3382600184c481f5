"""The trial loop: algorithms ask, workers roll out, results are told back in request order.

All trials of a sweep run at once: each holds at most one iteration of jobs in the scheduler, and
the scheduler serves the trials that are furthest behind first (by iteration, then trial number).
Trials thus advance together, and to the end of the run other trials' jobs fill the gaps that one
iteration's stragglers would leave on idle workers. A trial's numbers depend only on its config
and seed: results are applied in request order whatever order replies arrive in.

Every `checkpoint.every` iterations, at its end, and when the run stops early, a trial's state as of
its last completed iteration goes to a checkpoint. A resumed trial continues from there exactly:
the iterations after it are computed again, with the same numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from algorithms.base import Policy
from orchestrator import checkpoints
from orchestrator.errors import UserError
from orchestrator.jobs import JOB_KINDS, JobKind
from orchestrator.registry import ALGORITHMS, TrialShape
from orchestrator.rundir import RunDir, latest_checkpoint
from orchestrator.scheduler import Completion, Scheduler
from orchestrator.sweep import Budget, CheckpointSpec, TrialSpec
from workers import protocol
from workers.policies import num_params, unflatten
from workers.tasks import task_info

SUMMARY_EVERY_S = 2.0
# Long enough that per-job costs (messages, decoding, policy set-up) stay small next to the
# rollouts, short enough that jobs still spread evenly over the workers.
JOB_TARGET_S = 0.05
SIDE_JOBS_WAIT_S = 30.0


def trial_shape(spec: TrialSpec) -> TrialShape:
    config = spec.config
    info = task_info(config.task)
    return TrialShape(
        obs_dim=info.obs_dim,
        act_dim=info.act_dim,
        n_params=num_params(config.policy, info.obs_dim, info.act_dim),
        hidden=list(getattr(config.policy, "hidden", [])),
        seed=spec.seed,
        env_steps=config.budget.env_steps,
        iterations=config.budget.iterations,
    )


class Trial:
    def __init__(self, spec: TrialSpec, index: int):
        self.spec = spec
        self.index = index
        self.info = task_info(spec.config.task)
        self.algorithm = ALGORITHMS[spec.config.algorithm].build(spec.params, trial_shape(spec))
        self.status = "pending"
        self.reason: str | None = None
        self.iteration = self.episodes = self.env_steps = 0
        self.best_return: float | None = None
        self.last_mean_return: float | None = None
        self.started_at: float | None = None
        self.elapsed_s = 0.0
        self.steps_per_s = 0.0  # over the last iteration
        self._kind: JobKind | None = None  # how this iteration's requests travel
        self._results: list = []  # one per request, None until its job is back
        self._jobs: dict[str, range] = {}  # job id -> the requests it holds
        self._job_seconds = 0.0  # worker time of this iteration's jobs
        self._seconds_per_candidate: float | None = None
        self.checkpoint: int | None = None  # iteration of the newest checkpoint on disk

    @property
    def active(self) -> bool:
        return self.status in ("pending", "running")

    def job_ids(self) -> list[str]:
        return list(self._jobs)

    def next_jobs(self, workers: int) -> list[tuple[str, bytes, int]]:
        """Encoded jobs of the next iteration: (job id, payload, requests in it).

        Requests are batched so a job lasts about JOB_TARGET_S (judged by the last iteration),
        while every worker still gets two jobs of the iteration. How requests are batched never
        changes a number: each runs on its own seeds and comes back as its own row.
        """
        if self.started_at is None:
            self.started_at, self.status = time.monotonic() - self.elapsed_s, "running"
        requests = self.algorithm.ask()
        self._kind = JOB_KINDS[type(requests[0])]
        self._results = [None] * len(requests)
        shared = all(self._kind.shared(requests[0], r) for r in requests)
        per_job = self._candidates_per_job(len(requests), workers) if shared else 1
        self._jobs = {}
        jobs = []
        for start in range(0, len(requests), per_job):
            chunk = requests[start : start + per_job]
            job_id = f"{self.spec.id}/i{self.iteration}/{start}-{start + len(chunk)}"
            self._jobs[job_id] = range(start, start + len(chunk))
            jobs.append((job_id, protocol.encode(self._kind.build(job_id, self.spec.config, chunk)), len(chunk)))
        return jobs

    def _candidates_per_job(self, candidates: int, workers: int) -> int:
        if self._seconds_per_candidate is None:
            return 1
        by_time = round(JOB_TARGET_S / max(self._seconds_per_candidate, 1e-6))
        by_balance = candidates // (2 * max(workers, 1))
        return max(1, min(by_time, by_balance))

    @property
    def job_kind(self) -> JobKind:
        return self._kind

    def take(self, job_id: str, result: protocol.Message) -> bool:
        """Store a job's rows; True once the iteration has all of them."""
        for index, row in zip(self._jobs[job_id], self._kind.results(result)):
            self._results[index] = row
        self._job_seconds += result.seconds
        return all(r is not None for r in self._results)

    def finish_iteration(self) -> dict[str, Any]:
        """Tell the algorithm; returns this iteration's metrics row."""
        metrics = self.algorithm.tell(self._results)
        self._seconds_per_candidate = self._job_seconds / len(self._results)
        self._results, self._jobs, self._job_seconds = [], {}, 0.0
        self.iteration += 1
        self.episodes += metrics.pop("episodes")
        steps = metrics.pop("env_steps")
        self.env_steps += steps
        self.best_return = metrics["best_return"]
        self.last_mean_return = metrics["mean_return"]
        elapsed = time.monotonic() - self.started_at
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
        if self.budget_reached():
            self.status = "finished"
        return row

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
            "seconds_per_candidate": self._seconds_per_candidate,
            "algorithm": self.algorithm.state_dict(),
        }

    def restore(self, state: dict[str, Any]) -> None:
        self.algorithm.load_state_dict(state["algorithm"])
        self.iteration, self.episodes, self.env_steps = state["iteration"], state["episodes"], state["env_steps"]
        self.best_return, self.last_mean_return = state["best_return"], state["last_mean_return"]
        self.elapsed_s, self._seconds_per_candidate = state["elapsed_s"], state["seconds_per_candidate"]
        self.status = "finished" if self.iteration and self.budget_reached() else "pending"

    def checkpoint_meta(self) -> dict[str, Any]:
        """What a checkpoint must match to continue this trial: its id and its config bar the budget
        (a resumed run may extend the budget)."""
        return {"trial": self.spec.id, "config": self.spec.config.model_dump(mode="json", exclude={"budget"})}

    def fail(self, reason: str) -> None:
        self.status, self.reason = "failed", reason
        if self.started_at is not None:
            self.elapsed_s = time.monotonic() - self.started_at

    def policy_arrays(self, policy: Policy) -> dict[str, np.ndarray]:
        """A policy as plain numpy arrays (layers, normalizer, action bounds, algorithm extras)."""
        arrays = unflatten(self.spec.config.policy, self.info.obs_dim, self.info.act_dim, policy.params)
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
        if self.reason is not None:
            row["reason"] = self.reason
        return row


@dataclass(frozen=True)
class SideJob:
    """A job run for an observer (the dashboard's motion recordings), outside any trial's numbers."""

    job_id: str
    payload: bytes
    reply: type[protocol.Message]


class Observer(Protocol):
    def iteration(self, trial: Trial, row: dict[str, Any]) -> list[SideJob]:
        """A trial's metrics row, as it goes to metrics.jsonl; returns side jobs to run."""

    def side_done(self, completion: Completion) -> None:
        """A side job came back (or failed: completion.error)."""


def budget_used(budget: Budget, iteration: int, episodes: int, env_steps: int) -> float:
    pairs = ((budget.episodes, episodes), (budget.env_steps, env_steps), (budget.iterations, iteration))
    return max(used / limit for limit, used in pairs if limit is not None)


def run_trials(
    trials: list[Trial],
    scheduler: Scheduler,
    rundir: RunDir,
    checkpoint: CheckpointSpec,
    on_tick: Callable[[], None] = lambda: None,
    stop: Callable[[], str | None] = lambda: None,
    observer: Observer | None = None,
) -> str | None:
    """Drive every active trial to its budget (or failure). `stop` is asked between events; when
    it gives a reason, every trial's last completed iteration is checkpointed, the unfinished ones
    are marked interrupted, and that reason is returned (None when all trials ended).

    `observer` sees every metrics row and may ask for side jobs, which run at the priority of the
    trial's next iteration and are waited for (up to SIDE_JOBS_WAIT_S) once the trials end."""
    by_id = {trial.spec.id: trial for trial in trials}
    side: set[str] = set()  # side jobs in flight
    # Each trial's state as of its last completed iteration, until a checkpoint holds it.
    unsaved: dict[str, dict[str, Any]] = {}
    for trial in trials:
        rundir.start_trial(trial.spec.id, trial.spec.config.model_dump(mode="json") | {"seed": trial.spec.seed})
        if trial.active:
            _submit(trial, scheduler)
    rundir.write_summary([t.summary() for t in trials])
    last_summary = time.monotonic()
    reason = None
    while any(trial.active for trial in trials):
        reason = stop()
        if reason is not None:
            break
        for done in scheduler.wait(0.25):
            if done.job_id in side:
                side.discard(done.job_id)
                observer.side_done(done)
                continue
            trial = by_id[done.job_id.split("/", 1)[0]]
            if not trial.active:
                continue
            if done.error is not None:
                scheduler.cancel(trial.job_ids())
                trial.fail(f"job {done.job_id}: {done.error}")
                _save(trial, unsaved.pop(trial.spec.id, None), rundir, checkpoint)
                continue
            if not trial.take(done.job_id, done.result):
                continue
            before = trial.algorithm.policies()
            row = trial.finish_iteration()
            rundir.append_metrics(trial.spec.id, row)
            for job in observer.iteration(trial, row) if observer else ():
                scheduler.submit(job.job_id, job.payload, job.reply, (trial.iteration, trial.index, -1))
                side.add(job.job_id)
            for name, policy in trial.algorithm.policies().items():
                if policy is not before.get(name):
                    rundir.save_policy(trial.spec.id, name, trial.policy_arrays(policy), policy.torch_state)
            unsaved[trial.spec.id] = trial.state()
            if trial.iteration % checkpoint.every == 0 or not trial.active:
                _save(trial, unsaved.pop(trial.spec.id), rundir, checkpoint)
                last_summary = 0.0  # the summary says which iteration resumes
            if trial.active:
                _submit(trial, scheduler)
        on_tick()
        if time.monotonic() - last_summary > SUMMARY_EVERY_S:
            rundir.write_summary([t.summary() for t in trials])
            last_summary = time.monotonic()
    deadline = time.monotonic() + SIDE_JOBS_WAIT_S
    while side and reason is None and time.monotonic() < deadline:
        for done in scheduler.wait(0.25):
            if done.job_id in side:
                side.discard(done.job_id)
                observer.side_done(done)
        reason = stop()
    scheduler.cancel(list(side))
    if reason is not None:
        for trial in trials:
            scheduler.cancel(trial.job_ids())
            _save(trial, unsaved.pop(trial.spec.id, None), rundir, checkpoint)
            if trial.active:
                trial.status = "interrupted"
    rundir.write_summary([t.summary() for t in trials])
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
        if meta.get(key) != value:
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


def _save(trial: Trial, state: dict[str, Any] | None, rundir: RunDir, checkpoint: CheckpointSpec) -> None:
    """Checkpoint `state` (the trial's, as of its last completed iteration), if there is one."""
    if state is None:
        return
    rundir.sync_metrics(trial.spec.id)  # the rows a checkpoint covers are on disk before it is
    data = checkpoints.encode(trial.checkpoint_meta() | {"iteration": state["iteration"]}, state)
    rundir.write_checkpoint(trial.spec.id, state["iteration"], data, checkpoint.keep)
    trial.checkpoint = state["iteration"]


def _submit(trial: Trial, scheduler: Scheduler) -> None:
    for position, (job_id, payload, rows) in enumerate(trial.next_jobs(scheduler.workers)):

        def check(result: protocol.Message, rows: int = rows, kind: JobKind = trial.job_kind) -> str | None:
            got = kind.rows(result)
            return None if got == rows else f"{got} rows for {rows} requests"

        scheduler.submit(job_id, payload, trial.job_kind.reply, (trial.iteration, trial.index, position), check)
