"""The trial loop: algorithms ask, workers roll out, results are told back in request order.

All trials of a sweep run at once: each holds at most one iteration of jobs in the scheduler, and
the scheduler serves the trials that are furthest behind first (by iteration, then trial number).
Trials thus advance together, and to the end of the run other trials' jobs fill the gaps that one
iteration's stragglers would leave on idle workers. A trial's numbers depend only on its config
and seed: results are applied in request order whatever order replies arrive in.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from algorithms.base import Policy
from orchestrator.jobs import JOB_KINDS, JobKind
from orchestrator.registry import ALGORITHMS, TrialShape
from orchestrator.rundir import RunDir
from orchestrator.scheduler import Scheduler
from orchestrator.sweep import TrialSpec
from workers import protocol
from workers.policies import num_params, unflatten
from workers.tasks import task_info

SUMMARY_EVERY_S = 2.0
# Long enough that per-job costs (messages, decoding, policy set-up) stay small next to the
# rollouts, short enough that jobs still spread evenly over the workers.
JOB_TARGET_S = 0.05


class Trial:
    def __init__(self, spec: TrialSpec, index: int):
        self.spec = spec
        self.index = index
        config = spec.config
        self.info = task_info(config.task)
        shape = TrialShape(
            obs_dim=self.info.obs_dim,
            act_dim=self.info.act_dim,
            n_params=num_params(config.policy, self.info.obs_dim, self.info.act_dim),
            hidden=list(getattr(config.policy, "hidden", [])),
            seed=spec.seed,
            env_steps=config.budget.env_steps,
            iterations=config.budget.iterations,
        )
        self.algorithm = ALGORITHMS[config.algorithm].build(spec.params, shape)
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
            self.started_at, self.status = time.monotonic(), "running"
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
        budget = self.spec.config.budget
        pairs = (
            (budget.episodes, self.episodes),
            (budget.env_steps, self.env_steps),
            (budget.iterations, self.iteration),
        )
        return max(used / limit for limit, used in pairs if limit is not None)

    def budget_reached(self) -> bool:
        return self.budget_used() >= 1.0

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
        }
        if self.reason is not None:
            row["reason"] = self.reason
        return row


def run_trials(trials: list[Trial], scheduler: Scheduler, rundir: RunDir, on_tick=lambda: None) -> None:
    """Drive every trial to its budget (or failure)."""
    by_id = {trial.spec.id: trial for trial in trials}
    for trial in trials:
        rundir.start_trial(trial.spec.id, trial.spec.config.model_dump(mode="json") | {"seed": trial.spec.seed})
        _submit(trial, scheduler)
    rundir.write_summary([t.summary() for t in trials])
    last_summary = time.monotonic()
    while any(trial.active for trial in trials):
        for done in scheduler.wait(0.25):
            trial = by_id[done.job_id.split("/", 1)[0]]
            if not trial.active:
                continue
            if done.error is not None:
                scheduler.cancel(trial.job_ids())
                trial.fail(f"job {done.job_id}: {done.error}")
                continue
            if not trial.take(done.job_id, done.result):
                continue
            before = trial.algorithm.policies()
            rundir.append_metrics(trial.spec.id, trial.finish_iteration())
            for name, policy in trial.algorithm.policies().items():
                if policy is not before.get(name):
                    rundir.save_policy(trial.spec.id, name, trial.policy_arrays(policy), policy.torch_state)
            if trial.active:
                _submit(trial, scheduler)
        on_tick()
        if time.monotonic() - last_summary > SUMMARY_EVERY_S:
            rundir.write_summary([t.summary() for t in trials])
            last_summary = time.monotonic()
    rundir.write_summary([t.summary() for t in trials])


def _submit(trial: Trial, scheduler: Scheduler) -> None:
    for position, (job_id, payload, rows) in enumerate(trial.next_jobs(scheduler.workers)):

        def check(result: protocol.Message, rows: int = rows, kind: JobKind = trial.job_kind) -> str | None:
            got = kind.rows(result)
            return None if got == rows else f"{got} rows for {rows} requests"

        scheduler.submit(job_id, payload, trial.job_kind.reply, (trial.iteration, trial.index, position), check)
