"""A worker process: one Zenoh session, one queryable, one job at a time.

The worker declares its job queryable before its liveliness token, so the coordinator never sees
a member it cannot reach. Each query carries one encoded job; the reply is a RolloutResult, or a
JobError (sent with `reply_err`) that says why the job could not run. Nothing received is executed
or unpickled: `protocol.decode` validates every message first.
"""

from __future__ import annotations

import os
import secrets
import signal
import socket
import sys
import threading
import time
import traceback

import numpy as np
import zenoh

from workers import protocol, session
from workers.policies import NumpyPolicy, num_params, unflatten
from workers.rollout import evaluate
from workers.tasks import Task


def new_worker_id() -> str:
    host = "".join(c if c.isalnum() or c == "-" else "-" for c in socket.gethostname())[:40]
    return f"{host}-{os.getpid()}-{secrets.token_hex(2)}"


class JobRunner:
    """Runs decoded jobs; keeps one environment per task between jobs."""

    def __init__(self, worker_id: str):
        self.worker_id = worker_id
        self._tasks: dict[str, Task] = {}

    def handle(self, payload: bytes) -> tuple[bool, bytes]:
        """(ok, encoded reply) for one request payload; never raises."""
        job_id = "?"
        try:
            job = protocol.decode(payload, protocol.RolloutJob)
            job_id = job.job_id
            return True, protocol.encode(self.run(job))
        except protocol.ProtocolError as exc:
            reason = f"rejected message: {exc}"
        except Exception as exc:  # a failure inside the job goes back to the coordinator, not down
            reason = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"
        return False, protocol.encode(protocol.JobError(job_id=job_id, reason=reason[-4000:]))

    def run(self, job: protocol.RolloutJob) -> protocol.RolloutResult:
        started = time.perf_counter()
        if job.task not in self._tasks:
            self._tasks[job.task] = Task(job.task)
        task = self._tasks[job.task]
        info = task.info
        expected = num_params(job.policy, info.obs_dim, info.act_dim)
        if job.params.shape[1] != expected or job.obs_mean.shape != (info.obs_dim,):
            raise ValueError(
                f"{job.task} with a {job.policy.type} policy needs {expected} parameters and "
                f"{info.obs_dim} normalizer entries, got {job.params.shape[1]} and {job.obs_mean.shape[0]}"
            )
        rows = [
            evaluate(
                task,
                NumpyPolicy(
                    unflatten(job.policy, info.obs_dim, info.act_dim, theta),
                    job.obs_mean,
                    job.obs_std,
                    info.act_low,
                    info.act_high,
                ),
                seeds,
            )
            for theta, seeds in zip(job.params, job.seeds)
        ]
        return protocol.RolloutResult(
            job_id=job.job_id,
            worker=self.worker_id,
            seconds=time.perf_counter() - started,
            returns=np.stack([r.returns for r in rows]),
            lengths=np.stack([r.lengths for r in rows]),
            obs_count=np.array([r.obs_count for r in rows], dtype=np.int64),
            obs_mean=np.stack([r.obs_mean for r in rows]),
            obs_m2=np.stack([r.obs_m2 for r in rows]),
        )


def open_session(connect: list[str], wait_s: float) -> zenoh.Session:
    """Connect as a client, retrying while the coordinator is not up yet."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return zenoh.open(session.config("client", connect=connect))
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _exit_with_parent(parent_pid: int) -> None:
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, daemon=True).start()


def _raise_on_term(signum, frame):
    raise SystemExit(0)


def serve(connect: list[str], *, wait_s: float, parent_pid: int | None = None) -> None:
    signal.signal(signal.SIGTERM, _raise_on_term)
    if parent_pid is not None:
        _exit_with_parent(parent_pid)
    worker_id = new_worker_id()
    runner = JobRunner(worker_id)
    zsession = open_session(connect, wait_s)
    token = None
    try:
        queryable = zsession.declare_queryable(session.job_key(worker_id), zenoh.handlers.FifoChannel(16))
        token = zsession.liveliness().declare_token(session.worker_token(worker_id))  # dropped = undeclared
        print(f"worker {worker_id} serving {', '.join(connect)}", file=sys.stderr, flush=True)
        while True:
            with queryable.recv() as query:
                ok, reply = runner.handle(query.payload.to_bytes() if query.payload is not None else b"")
                if ok:
                    query.reply(query.key_expr, reply)
                else:
                    query.reply_err(reply)
    except KeyboardInterrupt:
        pass
    finally:
        if token is not None:
            token.undeclare()
        zsession.close()
