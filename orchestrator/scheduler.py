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
A reply counts only if it comes from the worker the job was sent to: worker ids end in their
session's Zenoh id, and every reply carries its sender's.

With an `Admission`, a worker that joins gets no job until it has said its Environment (versions
and physics fingerprints) and it equals the coordinator's; one that differs is told apart once,
and let in only when the admission allows mixed versions (which it records). A worker declares its
queryables before its token, but a router that reconnects may pass the token on first: a probe
that reaches no queryable is asked again, `PROBE_ATTEMPTS` times `PROBE_RETRY_S` apart, before the
worker is refused as one that does not say its environment.

Spot checks (`verify`, a share of jobs chosen by a hash of their ids, so the same jobs whatever the
timing): a chosen job's first reply is held while the job runs again on another worker (on this
coordinator when no other worker is connected). Equal results (bit for bit) complete it. Unequal
ones are settled by the coordinator running the job itself: a worker whose results differ from
the coordinator's is quarantined (no more jobs, its jobs go elsewhere, recorded), and the job
completes with the coordinator's results.

Zenoh calls back on its own threads; the callbacks only put events on a queue, and all state
changes happen in `wait()` on the caller's thread.
"""

from __future__ import annotations

import hashlib
import heapq
import itertools
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import zenoh

from orchestrator.executor import Check, Completion, read_reply
from workers.contract import environment, keys, wire
from workers.contract.environment import Environment, Probe
from workers.simulation.handlers import JobRunner

DROP_PAUSE_S = 1.0
# Long enough for any job batching makes (seconds), short enough that a worker which hangs but
# keeps its lease gives its jobs back within minutes. Zenoh also keeps each get's state (~0.85 KB)
# until its timeout runs out, answered or not (benchmarks/soak.py): the coordinator holds about
# jobs/s x this x 0.85 KB, 4 MB at 2 workers' 40 jobs/s, 41 MB at the 400/s batching allows.
JOB_TIMEOUT_S = 120.0
PROBE_TIMEOUT_S = 300.0  # a worker builds each task once to fingerprint it
PROBE_ATTEMPTS = 5
PROBE_RETRY_S = 1.0


@dataclass
class Admission:
    """Who gets jobs: workers whose Environment for `probe`'s tasks equals `expected` (with
    `allow_mixed`, any worker), and that no spot check has caught out. `record(worker, event,
    details)` is told of each worker let in with differences ("mixed versions") and each one
    quarantined ("quarantined")."""

    probe: Probe
    expected: Environment
    allow_mixed: bool = False
    verify: float = 0.0  # the share of jobs spot-checked
    record: Callable[[str, str, list[str]], None] = lambda worker, event, details: None


def spot_checked(job_id: str, fraction: float) -> bool:
    return fraction > 0 and int.from_bytes(hashlib.sha256(job_id.encode()).digest()[:8], "big") < fraction * 2**64


def _results(reply: wire.Reply) -> bytes:
    """What two runs of a job must agree on: everything but who ran it and how long it took."""
    return wire.encode(reply.model_copy(update={"worker": "", "seconds": 0.0}))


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
    checked: bool = False  # spot-checked: its first result is held until another worker's agrees
    first: tuple[str, Completion] | None = None  # the worker that gave the held result, and it


@dataclass
class _Worker:
    id: str
    joined: int
    jobs: set[str] = field(default_factory=set)
    paused_until: float = 0.0  # sent nothing until then: it just dropped a job


class Scheduler:
    def __init__(
        self,
        zsession: zenoh.Session,
        *,
        namespace: str = keys.DEFAULT_NAMESPACE,
        admission: Admission | None = None,
        per_worker: int = 2,
        job_timeout_s: float = JOB_TIMEOUT_S,
        max_attempts: int = 5,
    ):
        self._session = zsession
        self._namespace = namespace
        self._admission = admission
        self._probe = environment.encode(admission.probe) if admission is not None else b""
        self._probing: dict[str, int] = {}  # worker -> probes sent
        self.refused: dict[str, list[str]] = {}  # worker -> what differs; it gets no job
        self.quarantined: dict[str, str] = {}  # worker -> the spot check it failed
        self._here = JobRunner("coordinator")  # settles spot checks (its tasks are built when first needed)
        self._per_worker = per_worker
        self._job_timeout_s = job_timeout_s
        self._max_attempts = max_attempts
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._jobs: dict[str, _Job] = {}
        self._pending: list[tuple[tuple, int, str]] = []
        self._order = itertools.count()
        self._workers: dict[str, _Worker] = {}
        # Workers holding fewer than per_worker jobs: with hundreds of workers, dispatch looks
        # only at these (few, once all are busy), not at every worker.
        self._free: dict[str, None] = {}
        self._completed: list[Completion] = []
        self.jobs_sent = 0
        self._subscriber = zsession.liveliness().declare_subscriber(
            keys.worker_tokens(namespace), zenoh.handlers.Callback(self._on_token, indirect=False), history=True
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
        checked = self._admission is not None and kind is not None and spot_checked(job_id, self._admission.verify)
        self._jobs[job_id] = _Job(job_id, payload, kind, priority, check, checked=checked)
        self._enqueue(job_id)

    def cancel(self, job_ids: Iterable[str]) -> None:
        """Forget these jobs; replies still in flight are ignored."""
        for job_id in job_ids:
            job = self._jobs.pop(job_id, None)
            if job is not None:
                self._release(job)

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

    def _reply_handler(self, event: str, worker_id: str, *ids: object) -> zenoh.handlers.Callback:
        """Events `(event, worker_id, *ids, ok, payload, origin)` per reply (origin: "worker", "zenoh"
        for Zenoh's own answer, such as a timeout, or "other" for another sender), then
        `(event + " final", worker_id, *ids)` if none came from the worker: a reply from it settles
        the query (completed, retried or dropped), and one event less per job is one wake-up less
        of the caller's thread."""
        zid = keys.zid_of(worker_id)
        answered = False  # set on Zenoh's thread; Zenoh calls on_final after the last reply

        def on_reply(reply: zenoh.Reply) -> None:
            nonlocal answered
            ok = reply.ok is not None
            sample = reply.ok if ok else reply.err
            assert sample is not None
            sender = reply.replier_id
            from_worker = sender is not None and str(sender.zid) == zid
            answered = answered or from_worker
            origin = "worker" if from_worker else "zenoh" if sender is None else "other"
            self._events.put((event, worker_id, *ids, ok, sample.payload.to_bytes(), origin))

        def on_final() -> None:
            if not answered:
                self._events.put((event + " final", worker_id, *ids))

        return zenoh.handlers.Callback(on_reply, on_final, indirect=False)

    # -- state changes (caller's thread) ------------------------------------------------------

    def _handle(self, event: tuple) -> None:
        kind = event[0]
        if kind == "token":
            _, worker_id, alive = event
            known = any(worker_id in group for group in (self._workers, self._probing, self.refused, self.quarantined))
            if alive and not known:
                self._arrived(worker_id)
            elif not alive:
                self._probing.pop(worker_id, None)
                self.refused.pop(worker_id, None)
                left = self._remove(worker_id)
                if left is not None:
                    lost = left.jobs
                    print(
                        f"choreograph: worker {worker_id} left; {len(lost)} of its jobs go to others", file=sys.stderr
                    )
                    for job_id in lost:
                        self._retry(job_id, f"worker {worker_id} left")
        elif kind == "environment":
            _, worker_id, ok, payload, origin = event
            if worker_id in self._probing and origin == "worker":
                self._probed(worker_id, ok, payload)
        elif kind == "environment final":
            _, worker_id = event
            if self._probing.get(worker_id, PROBE_ATTEMPTS) < PROBE_ATTEMPTS:
                ask_again = threading.Timer(PROBE_RETRY_S, self._events.put, [("probe again", worker_id)])
                ask_again.daemon = True
                ask_again.start()
            elif worker_id in self._probing:
                self._refuse(worker_id, ["it did not say its environment (a choreograph without environment checks?)"])
        elif kind == "probe again":
            _, worker_id = event
            if worker_id in self._probing:
                self._send_probe(worker_id)
        elif kind == "reply":
            _, worker_id, job_id, attempt, ok, payload, origin = event
            job = self._jobs.get(job_id)
            if job is None or worker_id in self.quarantined:
                return  # completed, failed or cancelled already (a duplicate), or from a worker caught out
            if origin == "zenoh":  # the query ran out of time (or had no route): the final sends it again
                if attempt == job.attempt:
                    why = payload.decode(errors="replace")[:200]
                    print(f"choreograph: no reply to {job_id} from {worker_id} ({why}); sent again", file=sys.stderr)
                return
            if origin != "worker":
                print(f"choreograph: ignored a reply to {job_id} from another sender than its worker", file=sys.stderr)
                return
            try:
                done = read_reply(job_id, payload, ok, job.kind, job.check)
            except wire.ProtocolError:  # an error that is no JobError (a transport's own): the job did not run
                if attempt == job.attempt:
                    self._dropped(job, payload.decode(errors="replace")[:200])
                return
            if isinstance(done, Completion):
                self._completed_by(job, worker_id, done)
            elif attempt == job.attempt:
                print(f"choreograph: rejected the reply to {job_id}: {done}", file=sys.stderr)
                self._retry(job_id, f"rejected reply: {done}")
        elif kind == "reply final":
            _, _, job_id, attempt = event
            job = self._jobs.get(job_id)
            if job is not None and job.attempt == attempt and job.worker is not None:
                self._dropped(job, f"no reply from worker {job.worker}")

    def _arrived(self, worker_id: str) -> None:
        if self._admission is None:
            self._admit(worker_id)
            return
        self._probing[worker_id] = 0
        self._send_probe(worker_id)

    def _send_probe(self, worker_id: str) -> None:
        self._probing[worker_id] += 1
        self._session.get(
            keys.environment_key(self._namespace, worker_id),
            self._reply_handler("environment", worker_id),
            payload=self._probe,
            consolidation=zenoh.ConsolidationMode.NONE,
            congestion_control=zenoh.CongestionControl.BLOCK,
            timeout=PROBE_TIMEOUT_S,
        )

    def _probed(self, worker_id: str, ok: bool, payload: bytes) -> None:
        assert self._admission is not None
        if not ok:
            self._refuse(worker_id, [f"it could not build a task: {payload.decode(errors='replace')[:300]}"])
            return
        try:
            theirs = environment.decode(payload, Environment)
        except wire.ProtocolError as exc:
            self._refuse(worker_id, [f"its environment did not decode: {exc}"])
            return
        differences = self._admission.expected.differences(theirs)
        if not differences:
            del self._probing[worker_id]
            self._admit(worker_id)
        elif self._admission.allow_mixed:
            del self._probing[worker_id]
            print(f"choreograph: worker {worker_id} differs: {'; '.join(differences)}; let in", file=sys.stderr)
            self._admission.record(worker_id, "mixed versions", differences)
            self._admit(worker_id)
        else:
            self._refuse(worker_id, differences)

    def _refuse(self, worker_id: str, differences: list[str]) -> None:
        self._probing.pop(worker_id, None)
        self.refused[worker_id] = differences
        print(
            f"choreograph: worker {worker_id} gets no job: {'; '.join(differences)}"
            " (--allow-mixed-versions lets such workers in)",
            file=sys.stderr,
        )

    def _admit(self, worker_id: str) -> None:
        self._workers[worker_id] = _Worker(worker_id, next(self._order))
        self._free[worker_id] = None
        print(f"choreograph: worker {worker_id} joined ({len(self._workers)} connected)", file=sys.stderr)

    def _dropped(self, job: _Job, reason: str) -> None:
        """A query ended without an answer. Most often its worker just died and the liveliness
        DELETE is still on its way: pause the worker, so retries do not burn on it meanwhile."""
        if job.worker in self._workers:
            self._workers[job.worker].paused_until = time.monotonic() + DROP_PAUSE_S
        self._retry(job.job_id, reason)

    def _completed_by(self, job: _Job, worker_id: str, done: Completion) -> None:
        if not job.checked or done.reply is None:  # a worker's JobError fails its job loudly: not checked
            self._finish(job, done)
        elif job.first is None:
            job.first = (worker_id, done)
            self._retry(job.job_id, "spot check", failed=False)
        elif job.first[0] != worker_id:
            self._settle(job, [job.first, (worker_id, done)])

    def _settle(self, job: _Job, answers: list[tuple[str, Completion]]) -> None:
        """Workers' results for a spot-checked job: two that agree, or what running it here says."""
        replies = [done.reply for _, done in answers if done.reply is not None]  # all: only replies are checked
        if len(replies) == 2 and _results(replies[0]) == _results(replies[1]):
            self._finish(job, answers[0][1])
            return
        ok, payload = self._here.handle(job.payload)
        here = read_reply(job.job_id, payload, ok, job.kind, job.check)
        if not isinstance(here, Completion) or here.reply is None:
            self._finish(job, Completion(job.job_id, None, f"spot check: workers disagree and here it failed: {here}"))
            return
        for worker_id, done in answers:
            assert done.reply is not None
            if _results(done.reply) != _results(here.reply):
                self._quarantine(worker_id, f"its results for {job.job_id} differ from this coordinator's")
        self._finish(job, here)

    def _quarantine(self, worker_id: str, reason: str) -> None:
        assert self._admission is not None
        self.quarantined[worker_id] = reason
        print(f"choreograph: worker {worker_id} quarantined: {reason}; its jobs go to others", file=sys.stderr)
        self._admission.record(worker_id, "quarantined", [reason])
        worker = self._remove(worker_id)
        for job_id in worker.jobs if worker is not None else ():
            self._retry(job_id, f"worker {worker_id} quarantined")

    def _finish(self, job: _Job, completion: Completion) -> None:
        self.cancel([job.job_id])
        self._completed.append(completion)

    def _retry(self, job_id: str, reason: str, *, failed: bool = True) -> None:
        job = self._jobs[job_id]
        self._release(job)
        if job.worker is not None and failed:
            job.failed_on.add(job.worker)
        job.worker = None
        if failed and job.attempt + 1 >= self._max_attempts:
            self._finish(job, Completion(job_id, None, f"gave up after {job.attempt + 1} attempts; last: {reason}"))
            return
        job.attempt += 1
        self._enqueue(job_id)

    def _remove(self, worker_id: str) -> _Worker | None:
        self._free.pop(worker_id, None)
        return self._workers.pop(worker_id, None)

    def _release(self, job: _Job) -> None:
        """Take `job` off its worker's hands (it stays the job's last worker)."""
        worker = self._workers.get(job.worker or "")
        if worker is not None and job.job_id in worker.jobs:
            worker.jobs.discard(job.job_id)
            self._free[worker.id] = None

    def _enqueue(self, job_id: str) -> None:
        heapq.heappush(self._pending, (self._jobs[job_id].priority, next(self._order), job_id))

    def _dispatch(self) -> None:
        waiting = []  # spot checks whose only free workers gave their first result
        while self._pending:
            now = time.monotonic()
            free = [w for w in map(self._workers.__getitem__, self._free) if w.paused_until <= now]
            if not free:
                break
            entry = heapq.heappop(self._pending)
            job = self._jobs.get(entry[2])
            if job is None or job.worker is not None:
                continue  # cancelled, or a stale queue entry
            if job.first is not None:
                if not any(w != job.first[0] for w in self._workers):
                    self._settle(job, [job.first])  # nobody else to ask
                    continue
                free = [w for w in free if w.id != job.first[0]]
                if not free:
                    waiting.append(entry)
                    continue
            # A retried job prefers a worker it has not failed on: one that hangs keeps its lease
            # alive, and would otherwise be as likely as any to get the job back.
            worker = min(free, key=lambda w: (w.id in job.failed_on, len(w.jobs), w.joined))
            job.worker = worker.id
            worker.jobs.add(job.job_id)
            if len(worker.jobs) >= self._per_worker:
                del self._free[worker.id]
            self.jobs_sent += 1
            self._session.get(
                keys.job_key(self._namespace, worker.id),
                self._reply_handler("reply", worker.id, job.job_id, job.attempt),
                payload=job.payload,
                consolidation=zenoh.ConsolidationMode.NONE,
                congestion_control=zenoh.CongestionControl.BLOCK,
                timeout=self._job_timeout_s,
            )
        for entry in waiting:
            heapq.heappush(self._pending, entry)
