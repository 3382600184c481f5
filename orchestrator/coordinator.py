"""Where a run's jobs are served: a Zenoh session (listening on an endpoint, or a client of routers)
with local worker processes and any worker that joins with the same environment, or this very
process (`--in-process`); and the checks of the endpoints, namespace and Zenoh config flags."""

from __future__ import annotations

import argparse
import os
import socket
from pathlib import Path
from typing import IO

from orchestrator.errors import UserError
from orchestrator.terminal import warn
from workers.contract import keys
from workers.contract.keys import DEFAULT_NAMESPACE


def endpoints_flag(texts: list[str], flag: str, zenoh_config: Path | None) -> list[str]:
    """Checked endpoints; tls and quic need certificates, and plain links beyond this host get a warning."""
    for text in texts:
        try:
            keys.check_endpoint(text)
        except ValueError as exc:
            raise UserError(f"{flag}: {exc}") from None
        if keys.is_secure(text) and zenoh_config is None:
            raise UserError(
                f"{flag} {text}: TLS needs certificates: --zenoh-config FILE (choreograph certs init DIR makes them)"
            )
        if flag == "--listen" and not keys.is_secure(text) and not keys.is_loopback(text):
            warn(
                f"{flag} {text}: anyone who reaches this port can join as a worker and send results; "
                "use tls with certificates from `choreograph certs init`"
            )
    return texts


def namespace_flag(text: str) -> str:
    try:
        return keys.check_namespace(text)
    except ValueError as exc:
        raise UserError(f"--namespace: {exc}") from None


def zenoh_config_flag(path: Path | None) -> Path | None:
    """The file, once Zenoh has read it (exit 2 with Zenoh's reason otherwise)."""
    try:
        keys.load_config(path)
    except keys.ConfigError as exc:
        raise UserError(f"--zenoh-config {exc}") from None
    return path


def free_loopback_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def coordinator(args: argparse.Namespace) -> ZenohCoordinator | InProcessCoordinator:
    if args.in_process:
        if any(x is not None for x in (args.listen, args.connect, args.workers, args.zenoh_config)):
            raise UserError(
                "--in-process runs every job in this process: "
                "it takes no --listen, --connect, --workers or --zenoh-config"
            )
        return InProcessCoordinator()
    zenoh_config = zenoh_config_flag(args.zenoh_config)
    if args.connect is not None:
        listen, connect = [], endpoints_flag(args.connect, "--connect", zenoh_config)
    else:
        listen = endpoints_flag([args.listen], "--listen", zenoh_config) if args.listen else [free_loopback_endpoint()]
        connect = []
    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
    namespace = namespace_flag(args.namespace)
    return ZenohCoordinator(listen, connect, workers, namespace, zenoh_config, args.allow_mixed_versions)


class InProcessCoordinator:
    where = "this process (--in-process)"

    def open(self) -> None:
        pass

    def start(self, rundir, tasks, verify: float):
        from orchestrator.executor import InProcess

        return InProcess()

    def gone(self) -> str | None:
        return None

    def close(self) -> None:
        pass


class ZenohCoordinator:
    """A Zenoh session listening on an endpoint (or a client of routers), local worker processes
    and any worker that joins with the same environment."""

    def __init__(
        self,
        listen: list[str],
        connect: list[str],
        workers: int,
        namespace: str,
        zenoh_config: Path | None,
        allow_mixed: bool,
    ):
        self.listen, self.connect, self.workers = listen, connect, workers
        self.namespace, self.zenoh_config, self.allow_mixed = namespace, zenoh_config, allow_mixed
        self.where = ", ".join(listen or connect) + ("" if namespace == DEFAULT_NAMESPACE else f" ({namespace})")
        self.procs: list = []
        self.log: IO[bytes] | None = None

    def open(self) -> None:
        flag = "--listen" if self.listen else "--connect"
        try:
            conf = keys.config(
                "peer" if self.listen else "client", listen=self.listen, connect=self.connect, base=self.zenoh_config
            )
            self.session = keys.open_session(conf, f"{flag} {', '.join(self.listen or self.connect)}")
        except keys.ConfigError as exc:
            raise UserError(str(exc)) from None

    def start(self, rundir, tasks, verify: float):
        from orchestrator import local_workers
        from orchestrator.scheduler import Admission, Scheduler
        from workers.contract.environment import MAX_TASKS, Probe
        from workers.simulation.environment import describe

        distinct = tuple(dict.fromkeys(tasks))
        if len(distinct) > MAX_TASKS:
            raise UserError(f"a run of {len(distinct)} distinct tasks: workers are checked for at most {MAX_TASKS}")
        probe = Probe(tasks=distinct)
        # Worker output goes to a file: several processes writing to one terminal garble the live table.
        self.log_path = rundir.path / "workers.log"
        self.log = log = open(self.log_path, "ab")

        def record(worker: str, event: str, details: list[str]) -> None:
            rundir.record_worker(worker, event, details)
            log.write(f"choreograph: worker {worker}: {event}: {'; '.join(details)}\n".encode())
            log.flush()

        admission = Admission(probe, describe(probe.tasks), self.allow_mixed, verify, record)
        self.scheduler = Scheduler(self.session, namespace=self.namespace, admission=admission)
        # Local workers reach a wildcard listener through loopback; next to routers they use them too.
        local = [e.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]") for e in self.listen] or self.connect
        self.procs = local_workers.spawn(
            self.workers, local, namespace=self.namespace, zenoh_config=self.zenoh_config, wait_s=60, log=self.log
        )
        return self.scheduler

    def gone(self) -> str | None:
        if self.procs and self.scheduler.workers == 0 and all(proc.poll() is not None for proc in self.procs):
            return f"all local workers exited and none other is connected; see {self.log_path}"
        return None

    def close(self) -> None:
        from orchestrator import local_workers

        local_workers.stop(self.procs)
        if self.log is not None:
            self.log.close()
        self.session.close()
