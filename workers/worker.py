"""A worker process: one Zenoh session, one queryable, one job at a time.

The worker declares its job queryable before its liveliness token, so the coordinator never sees
a member it cannot reach. Each query carries one encoded job; the reply is its results
(workers/handlers.py runs them), or a JobError (sent with `reply_err`) that says why the job could
not run. Nothing received is executed or unpickled: `wire.decode` validates every message first.
"""

from __future__ import annotations

import os
import secrets
import signal
import socket
import sys
import threading
import time

import zenoh

from workers.contract import keys
from workers.handlers import JobRunner


def new_worker_id() -> str:
    host = "".join(c if c.isalnum() or c == "-" else "-" for c in socket.gethostname())[:40]
    return f"{host}-{os.getpid()}-{secrets.token_hex(2)}"


def open_session(connect: list[str], wait_s: float) -> zenoh.Session:
    """Connect as a client, retrying while the coordinator is not up yet."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return zenoh.open(keys.config("client", connect=connect))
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


def serve(connect: list[str], *, wait_s: float, parent_pid: int | None = None) -> None:
    signal.signal(signal.SIGTERM, _raise_on_term)
    if parent_pid is not None:
        _exit_with_parent(parent_pid)
    worker_id = new_worker_id()
    runner = JobRunner(worker_id)
    zsession = open_session(connect, wait_s)
    token = None
    try:
        queryable = zsession.declare_queryable(keys.job_key(worker_id), zenoh.handlers.FifoChannel(16))
        token = zsession.liveliness().declare_token(keys.worker_token(worker_id))  # dropped = undeclared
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
