"""How the trial loop has jobs run: the interface both executors offer (Zenoh workers in
`scheduler.Scheduler`, this very process in `InProcess`), and when a reply answers its job.

`InProcess` runs each job here, one at a time in priority order, through the workers' own handlers
and the same encoding both ways, so its numbers equal a Zenoh run's and a breakpoint inside an
algorithm or a rollout stops the run where it is.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol

from workers.contract import wire
from workers.simulation.handlers import JobRunner


@dataclass
class Completion:
    job_id: str
    reply: wire.Reply | None  # the decoded reply when the job ran
    error: str | None  # why the job failed (the worker's JobError reason, or the executor's)


class Executor(Protocol):
    def submit(self, job: wire.Job, priority: tuple) -> None:
        """Run `job`; jobs go out lowest `priority` first."""

    def cancel(self, job_ids: Iterable[str]) -> None:
        """Forget these jobs; replies still in flight are ignored."""

    def wait(self, timeout_s: float) -> list[Completion]:
        """Jobs that ended within `timeout_s` (less once something completes)."""

    @property
    def workers(self) -> int: ...

    @property
    def in_flight(self) -> int: ...

    @property
    def queued(self) -> int: ...


Check = Callable[[wire.Reply], "str | None"]


def read_reply(
    job_id: str, payload: bytes, ok: bool, kind: type[wire.Request] | None, check: Check
) -> Completion | str:
    """A job's Completion from a worker's answer, or why the answer must be retried: a reply that
    does not decode or does not answer the job. `kind` None: the job did not decode on this side
    either (a test's raw bytes)."""
    if ok:
        try:
            reply = wire.decode(payload, wire.Reply, kind)
        except wire.ProtocolError as exc:
            return str(exc)
        problem = f"it names job {reply.job_id}" if reply.job_id != job_id else check(reply)
        return problem if problem is not None else Completion(job_id, reply, None)
    error = wire.decode(payload, wire.JobError)  # raises ProtocolError for a transport's own error
    return Completion(job_id, None, error.reason)


class InProcess:
    """Runs jobs in this process, in priority order, one per `wait`."""

    def __init__(self) -> None:
        self._runner = JobRunner("in-process")
        self._jobs: dict[str, wire.Job] = {}
        self._pending: list[tuple[tuple, int, str]] = []
        self._order = itertools.count()
        self.jobs_sent = 0

    def submit(self, job: wire.Job, priority: tuple) -> None:
        if job.job_id in self._jobs:
            raise ValueError(f"job {job.job_id} is already scheduled")
        self._jobs[job.job_id] = job
        heapq.heappush(self._pending, (priority, next(self._order), job.job_id))

    def cancel(self, job_ids: Iterable[str]) -> None:
        for job_id in job_ids:
            self._jobs.pop(job_id, None)

    def wait(self, timeout_s: float) -> list[Completion]:
        while self._pending:
            _, _, job_id = heapq.heappop(self._pending)
            job = self._jobs.pop(job_id, None)
            if job is None:
                continue  # cancelled
            self.jobs_sent += 1
            ok, payload = self._runner.handle(wire.encode(job))
            done = read_reply(job_id, payload, ok, job.kind, job.accepts)
            return [Completion(job_id, None, f"rejected reply: {done}") if isinstance(done, str) else done]
        time.sleep(timeout_s)
        return []

    @property
    def workers(self) -> int:
        return 1

    @property
    def in_flight(self) -> int:
        return 0

    @property
    def queued(self) -> int:
        return len(self._jobs)
