"""A worker process: one Zenoh session, one queryable, one job at a time.

The worker declares its job and environment queryables before its liveliness token, so the
coordinator never sees a member it cannot reach. Its id ends in its Zenoh id, which the coordinator
checks every reply's sender against. Before the first job, the coordinator asks for its Environment
(versions and physics fingerprints, workers/simulation/environment.py) and sends jobs only if it matches.
Each query carries one encoded job; the reply is its results
(workers/simulation/handlers.py runs them), or a JobError (sent with `reply_err`) that says why the job could
not run. Nothing received is executed or unpickled: `wire.decode` validates every message first.
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path

import zenoh

from workers.contract import environment, keys
from workers.contract.environment import Probe
from workers.simulation.environment import describe
from workers.simulation.handlers import JobRunner


def new_worker_id(zsession: zenoh.Session) -> str:
    host = "".join(c if c.isalnum() or c == "-" else "-" for c in socket.gethostname())[:40]
    return f"{host}-{os.getpid()}-{zsession.zid()}"


def open_session(connect: list[str], wait_s: float, zenoh_config: Path | None) -> zenoh.Session:
    """Connect as a client, retrying while the coordinator is not up yet."""
    deadline = time.monotonic() + wait_s
    conf = keys.config("client", connect=connect, base=zenoh_config)
    while True:
        try:
            return zenoh.open(conf)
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


def _raise_on_term(signum: int, frame: object) -> None:
    raise SystemExit(0)


def _describe(query: zenoh.Query) -> None:
    """Answers an environment query (on a thread of its own: fingerprints take a moment)."""
    with query:
        try:
            probe = environment.decode(query.payload.to_bytes() if query.payload is not None else b"", Probe)
            query.reply(query.key_expr, environment.encode(describe(probe.tasks)))
        except Exception as exc:  # a task this host cannot build says so, the worker lives on
            query.reply_err(f"{type(exc).__name__}: {exc}"[:4000])


def serve(
    connect: list[str],
    *,
    namespace: str = keys.DEFAULT_NAMESPACE,
    zenoh_config: Path | None = None,
    wait_s: float,
    parent_pid: int | None = None,
) -> None:
    signal.signal(signal.SIGTERM, _raise_on_term)
    if parent_pid is not None:
        _exit_with_parent(parent_pid)
    zsession = open_session(connect, wait_s, zenoh_config)
    worker_id = new_worker_id(zsession)
    runner = JobRunner(worker_id)
    token = None
    try:
        _described = zsession.declare_queryable(keys.environment_key(namespace, worker_id), _describe)
        queryable = zsession.declare_queryable(keys.job_key(namespace, worker_id), zenoh.handlers.FifoChannel(16))
        token = zsession.liveliness().declare_token(keys.worker_token(namespace, worker_id))  # dropped = undeclared
        print(f"worker {worker_id} serving {', '.join(connect)} in {namespace}", file=sys.stderr, flush=True)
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
