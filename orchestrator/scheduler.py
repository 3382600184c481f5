"""Dispatch of encoded jobs to the workers in a Zenoh session.

Membership comes from the workers' liveliness tokens; each worker is addressed on its own key
(Zenoh does not load-balance queryables). Every worker holds up to `per_worker` jobs so it never
waits on the network between two jobs; pending jobs go out in the priority order the caller gives
(lowest first), to the least loaded worker.

A job whose worker disappears (token deleted: exit, SIGKILL, or a lease that ran out on a frozen
process), whose query ends without a reply or times out (a worker that hangs but keeps its lease),
or whose reply does not decode or does not answer the job goes back to the queue, and then
prefers workers it has not failed on.
The first valid reply per job wins, so a late duplicate from a worker thought dead is harmless:
jobs are seed-deterministic. A job that keeps failing this way `max_attempts` times fails.

Zenoh calls back on its own threads; the callbacks only put events on a queue, and all state
changes happen in `wait()` on the caller's thread.
"""

from __future__ import annotations

import heapq
import itertools
import queue
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass, field

import zenoh

from orchestrator.executor import Check, Completion, read_reply
from workers.contract import keys, wire

DROP_PAUSE_S = 1.0


@dataclass
class _Job:
    job_id: str
    payload: bytes
    kind: type[wire.Request] | None
    priority: tuple
    check: Check
    attempt: int = 0
    worker: str | None = None
    failed_on: set[str] = field(default_factory=set)  # workers it was lost, dropped or timed out on


@dataclass
class _Worker:
    id: str
    joined: int
    jobs: set[str] = field(default_factory=set)
    paused_until: float = 0.0  # sent nothing until then: it just dropped a job


class Scheduler:
    def __init__(
        self, zsession: zenoh.Session, *, per_worker: int = 2, job_timeout_s: float = 600.0, max_attempts: int = 5
    ):
        self._session = zsession
        self._per_worker = per_worker
        self._job_timeout_s = job_timeout_s
        self._max_attempts = max_attempts
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._jobs: dict[str, _Job] = {}
        self._pending: list[tuple[tuple, int, str]] = []
        self._order = itertools.count()
        self._workers: dict[str, _Worker] = {}
        self._completed: list[Completion] = []
        self.jobs_sent = 0
        self._subscriber = zsession.liveliness().declare_subscriber(
            keys.WORKER_TOKENS, zenoh.handlers.Callback(self._on_token, indirect=False), history=True
        )

    # -- public interface ---------------------------------------------------------------------

    def submit(self, job: wire.Job, priority: tuple) -> None:
        self.submit_encoded(job.job_id, wire.encode(job), priority, job.kind, job.accepts)

    def submit_encoded(
        self,
        job_id: str,
        payload: bytes,
        priority: tuple,
        kind: type[wire.Request] | None = None,
        check: Check = lambda reply: None,
    ) -> None:
        """A job as bytes (`kind` None: bytes that may not even decode, as tests send); `check`
        returns why a decoded reply does not answer the job, if it does not."""
        if job_id in self._jobs:
            raise ValueError(f"job {job_id} is already scheduled")
        self._jobs[job_id] = _Job(job_id, payload, kind, priority, check)
        self._enqueue(job_id)

    def cancel(self, job_ids: Iterable[str]) -> None:
        """Forget these jobs; replies still in flight are ignored."""
        for job_id in job_ids:
            job = self._jobs.pop(job_id, None)
            if job is not None and job.worker in self._workers:
                self._workers[job.worker].jobs.discard(job_id)

    def wait(self, timeout_s: float) -> list[Completion]:
        """Process events for up to `timeout_s` (less once something completes)."""
        deadline = time.monotonic() + timeout_s
        self._dispatch()
        while not self._completed:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            try:
                event = self._events.get(timeout=remaining)
            except queue.Empty:
                break
            self._handle(event)
            while True:  # drain what else arrived, then dispatch once
                try:
                    self._handle(self._events.get_nowait())
                except queue.Empty:
                    break
            self._dispatch()
        done, self._completed = self._completed, []
        return done

    @property
    def workers(self) -> int:
        return len(self._workers)

    @property
    def in_flight(self) -> int:
        return sum(len(w.jobs) for w in self._workers.values())

    @property
    def queued(self) -> int:
        return len(self._pending)

    # -- zenoh callbacks (zenoh's threads: enqueue only) --------------------------------------

    def _on_token(self, sample: zenoh.Sample) -> None:
        self._events.put(("token", keys.worker_id_of(str(sample.key_expr)), sample.kind == zenoh.SampleKind.PUT))

    def _reply_handler(self, job_id: str, attempt: int) -> zenoh.handlers.Callback:
        def on_reply(reply: zenoh.Reply) -> None:
            ok = reply.ok is not None
            sample = reply.ok if ok else reply.err
            assert sample is not None
            self._events.put(("reply", job_id, attempt, ok, sample.payload.to_bytes()))

        def on_final() -> None:
            self._events.put(("final", job_id, attempt))

        return zenoh.handlers.Callback(on_reply, on_final, indirect=False)

    # -- state changes (caller's thread) ------------------------------------------------------

    def _handle(self, event: tuple) -> None:
        kind = event[0]
        if kind == "token":
            _, worker_id, alive = event
            if alive and worker_id not in self._workers:
                self._workers[worker_id] = _Worker(worker_id, next(self._order))
                print(f"choreograph: worker {worker_id} joined ({len(self._workers)} connected)", file=sys.stderr)
            elif not alive and worker_id in self._workers:
                lost = self._workers.pop(worker_id).jobs
                print(f"choreograph: worker {worker_id} left; {len(lost)} of its jobs go to others", file=sys.stderr)
                for job_id in lost:
                    self._retry(job_id, f"worker {worker_id} left")
        elif kind == "reply":
            _, job_id, attempt, ok, payload = event
            job = self._jobs.get(job_id)
            if job is None:
                return  # completed, failed or cancelled already: a duplicate
            try:
                done = read_reply(job_id, payload, ok, job.kind, job.check)
            except wire.ProtocolError:  # Zenoh's own error (e.g. a timeout): the job did not run
                if attempt == job.attempt:
                    self._dropped(job, payload.decode(errors="replace")[:200])
                return
            if isinstance(done, Completion):
                self._finish(job, done)
            elif attempt == job.attempt:
                print(f"choreograph: rejected the reply to {job_id}: {done}", file=sys.stderr)
                self._retry(job_id, f"rejected reply: {done}")
        elif kind == "final":
            _, job_id, attempt = event
            job = self._jobs.get(job_id)
            if job is not None and job.attempt == attempt and job.worker is not None:
                self._dropped(job, f"no reply from worker {job.worker}")

    def _dropped(self, job: _Job, reason: str) -> None:
        """A query ended without an answer. Most often its worker just died and the liveliness
        DELETE is still on its way: pause the worker, so retries do not burn on it meanwhile."""
        if job.worker in self._workers:
            self._workers[job.worker].paused_until = time.monotonic() + DROP_PAUSE_S
        self._retry(job.job_id, reason)

    def _finish(self, job: _Job, completion: Completion) -> None:
        self.cancel([job.job_id])
        self._completed.append(completion)

    def _retry(self, job_id: str, reason: str) -> None:
        job = self._jobs[job_id]
        if job.worker in self._workers:
            self._workers[job.worker].jobs.discard(job_id)
        if job.worker is not None:
            job.failed_on.add(job.worker)
        job.worker = None
        if job.attempt + 1 >= self._max_attempts:
            self._finish(job, Completion(job_id, None, f"gave up after {job.attempt + 1} attempts; last: {reason}"))
            return
        job.attempt += 1
        self._enqueue(job_id)

    def _enqueue(self, job_id: str) -> None:
        heapq.heappush(self._pending, (self._jobs[job_id].priority, next(self._order), job_id))

    def _dispatch(self) -> None:
        while self._pending:
            now = time.monotonic()
            free = [w for w in self._workers.values() if len(w.jobs) < self._per_worker and w.paused_until <= now]
            if not free:
                return
            _, _, job_id = heapq.heappop(self._pending)
            job = self._jobs.get(job_id)
            if job is None or job.worker is not None:
                continue  # cancelled, or a stale queue entry
            # A retried job prefers a worker it has not failed on: one that hangs keeps its lease
            # alive, and would otherwise be as likely as any to get the job back.
            worker = min(free, key=lambda w: (w.id in job.failed_on, len(w.jobs), w.joined))
            job.worker = worker.id
            worker.jobs.add(job_id)
            self.jobs_sent += 1
            self._session.get(
                keys.job_key(worker.id),
                self._reply_handler(job_id, job.attempt),
                payload=job.payload,
                consolidation=zenoh.ConsolidationMode.NONE,
                congestion_control=zenoh.CongestionControl.BLOCK,
                timeout=self._job_timeout_s,
            )
