"""What a worker does with each kind of request: one handler per kind, registered with `@handles`.

A handler gets the job's task (an environment kept between jobs), its policy spec and the job's
requests, and returns one result per request, in order. `JobRunner.handle` turns a job's bytes into
its reply's bytes and never raises: a bad job or a failure inside a handler becomes a JobError.
"""

from __future__ import annotations

import sys
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np

from workers.contract import wire
from workers.contract.kinds import (
    WIDTH,
    Antithetic,
    Collect,
    Collected,
    Evaluate,
    Evaluated,
    Perturb,
    Ping,
    Pong,
    Record,
    Recorded,
    Visit,
    Visited,
)
from workers.contract.planning import (
    Follow,
    Followed,
    Linearize,
    Linearized,
    Observe,
    Observed,
    Simulate,
    Simulated,
)
from workers.contract.policies import PolicySpec, num_params, policy_type, unflatten
from workers.contract.policies.base import Acting, Actor
from workers.contract.tasks import TaskSpec
from workers.simulation.collect import run_slot
from workers.simulation.follow import follow
from workers.simulation.linearize import linearize
from workers.simulation.observe import observe
from workers.simulation.rollout import evaluate, record_episode, visit
from workers.simulation.samcon import simulate_window
from workers.simulation.tasks import Task, state_size

R = TypeVar("R", bound=wire.Request)
Handler = Callable[[Task, PolicySpec, Sequence[Any]], list[wire.Result]]
HANDLERS: dict[type[wire.Request], Handler] = {}


def handles(kind: type[R]) -> Callable[[Callable[[Task, PolicySpec, Sequence[R]], list[Any]]], Handler]:
    def register(handler: Callable[[Task, PolicySpec, Sequence[R]], list[Any]]) -> Handler:
        HANDLERS[kind] = handler
        return handler

    return register


def actor(
    task: Task,
    spec: PolicySpec,
    params: np.ndarray,
    obs_mean: np.ndarray,
    obs_std: np.ndarray,
    obs_clip: float,
    bounded: bool = True,
) -> Actor:
    """The policy's actor on this task, after checking that its arrays fit the task: acting on its
    mean with actions clipped to the task's bounds, or (`bounded` false) the raw mean that PPO's
    collection samples around."""
    check_fits(task, spec, params, obs_mean)
    kind, info = policy_type(spec), task.info
    if kind.needs_reference and task.reference is None:
        raise ValueError(f"a {spec.type} policy needs a tracking task, not {task.task_id}")
    arrays = unflatten(spec, info.obs_dim, info.act_dim, params)
    bounds = (info.act_low, info.act_high) if bounded else None
    acting = Acting(obs_mean, obs_std, obs_clip or None, bounds, task.reference, task)
    try:
        return kind.actor(spec, arrays, acting)
    except ValueError as exc:
        raise ValueError(f"{task.task_id}: {exc}") from None


def check_fits(task: Task, spec: PolicySpec, params: np.ndarray, obs_mean: np.ndarray) -> None:
    info = task.info
    expected = num_params(spec, info.obs_dim, info.act_dim)
    if params.shape != (expected,) or obs_mean.shape != (info.obs_dim,):
        raise ValueError(
            f"{task.task_id} with a {spec.type} policy needs {expected} parameters and "
            f"{info.obs_dim} normalizer entries, got {params.shape[0]} and {obs_mean.shape[0]}"
        )


def check_states(task: Task, states: list[np.ndarray]) -> None:
    """Physics states that travelled in a job must be the task's size."""
    if any(state.shape != (state_size(task),) for state in states):
        raise ValueError(f"{task.task_id} needs {state_size(task)}-long physics states")


@handles(Evaluate)
def _evaluate(task: Task, spec: PolicySpec, requests: Sequence[Evaluate]) -> list[Evaluated]:
    return [evaluate(task, actor(task, spec, r.params, r.obs_mean, r.obs_std, r.obs_clip), r.seeds) for r in requests]


@handles(Visit)
def _visit(task: Task, spec: PolicySpec, requests: Sequence[Visit]) -> list[Visited]:
    first = requests[0]  # the policy is shared by the job's requests
    policy = actor(task, spec, first.params, first.obs_mean, first.obs_std, first.obs_clip)
    return [visit(task, policy, r.seeds, r.every) for r in requests]


@handles(Collect)
def _collect(task: Task, spec: PolicySpec, requests: Sequence[Collect]) -> list[Collected]:
    first = requests[0]  # the policy is shared by the job's requests
    info = task.info
    check_fits(task, spec, first.params, first.obs_mean)
    if first.log_std.shape != (info.act_dim,):
        raise ValueError(f"{task.task_id} needs {info.act_dim} log_std entries")
    check_states(task, [r.start.physics for r in requests if r.start.started])
    width = WIDTH if task.reference is not None else 0
    if any(r.start.started and r.start.tracking.shape != (width,) for r in requests):
        raise ValueError(f"{task.task_id} needs a started slot's tracking sums to be {width} numbers")
    policy = actor(task, spec, first.params, first.obs_mean, first.obs_std, first.obs_clip, bounded=False)
    return [run_slot(task, policy, r.log_std, r.start, r.slot, r.frames, r.reset_seed, r.noise_seed) for r in requests]


@handles(Record)
def _record(task: Task, spec: PolicySpec, requests: Sequence[Record]) -> list[Recorded]:
    return [
        record_episode(task, actor(task, spec, r.params, r.obs_mean, r.obs_std, r.obs_clip), r.seed) for r in requests
    ]


@handles(Simulate)
def _simulate(task: Task, spec: PolicySpec, requests: Sequence[Simulate]) -> list[Simulated]:
    if any(r.offsets.shape[1] != task.info.act_dim for r in requests):
        raise ValueError(f"{task.task_id} needs offsets of {task.info.act_dim} columns")
    check_states(task, [r.start for r in requests if len(r.start)])
    return [simulate_window(task, r) for r in requests]


@handles(Perturb)
def _perturb(task: Task, spec: PolicySpec, requests: Sequence[Perturb]) -> list[Antithetic]:
    out = []
    for r in requests:
        step = r.noise * r.direction()
        plus, minus = (
            evaluate(task, actor(task, spec, r.params + sign * step, r.obs_mean, r.obs_std, 0.0), r.seeds)
            for sign in (1.0, -1.0)
        )
        out.append(Antithetic(plus=plus, minus=minus))
    return out


@handles(Linearize)
def _linearize(task: Task, spec: PolicySpec, requests: Sequence[Linearize]) -> list[Linearized]:
    if any(r.action.shape != (task.info.act_dim,) for r in requests):
        raise ValueError(f"{task.task_id} needs actions of {task.info.act_dim}")
    check_states(task, [r.start for r in requests if len(r.start)])
    return [linearize(task, r) for r in requests]


@handles(Follow)
def _follow(task: Task, spec: PolicySpec, requests: Sequence[Follow]) -> list[Followed]:
    first, info = requests[0], task.info  # start, gains and states are shared by the job's requests
    size = info.state
    tangent, point = 2 * size.nv + size.na, size.nq + size.nv + size.na
    if any(r.actions.shape[1] != info.act_dim for r in requests):
        raise ValueError(f"{task.task_id} needs actions of {info.act_dim}")
    if len(first.gains) and (first.gains.shape[2] != tangent or first.states.shape[1] != point):
        raise ValueError(f"{task.task_id} needs gains on {tangent} tangent entries and states of nq + nv + na")
    check_states(task, [first.start] if len(first.start) else [])
    return [follow(task, r) for r in requests]


@handles(Observe)
def _observe(task: Task, spec: PolicySpec, requests: Sequence[Observe]) -> list[Observed]:
    tangent = 2 * task.info.state.nv + task.info.state.na
    if any(r.moves.shape[1] != tangent for r in requests):
        raise ValueError(f"{task.task_id} needs moves of {tangent} tangent entries")
    check_states(task, [r.start for r in requests])
    return [observe(task, r) for r in requests]


@handles(Ping)
def _ping(task: Task, spec: PolicySpec, requests: Sequence[Ping]) -> list[Pong]:
    return [Pong() for _ in requests]


class JobRunner:
    """Runs jobs; keeps one environment per task between jobs."""

    def __init__(self, worker_id: str):
        self.worker_id = worker_id
        self._tasks: dict[TaskSpec, Task] = {}

    def run(self, job: wire.Job) -> wire.Reply:
        started = time.perf_counter()
        if job.task not in self._tasks:
            self._tasks[job.task] = task = Task(job.task)
            if isinstance(job.task, str) and not task.lean:
                print(
                    f"worker {self.worker_id}: {job.task} has no lean step; gymnasium's step runs it", file=sys.stderr
                )
        results = HANDLERS[job.kind](self._tasks[job.task], job.policy, job.requests)
        return wire.Reply(
            job_id=job.job_id, worker=self.worker_id, seconds=time.perf_counter() - started, results=tuple(results)
        )

    def handle(self, payload: bytes) -> tuple[bool, bytes]:
        """(ok, encoded reply) for one job's bytes; never raises."""
        job_id = "?"
        try:
            job = wire.decode(payload, wire.Job)
            job_id = job.job_id
            return True, wire.encode(self.run(job))
        except wire.ProtocolError as exc:
            reason = f"rejected message: {exc}"
        except Exception as exc:  # a failure inside the job goes back to the coordinator, not down
            reason = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"
        return False, wire.encode(wire.JobError(job_id=job_id, reason=reason[-4000:]))
