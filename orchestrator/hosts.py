"""The commands that serve a run from other hosts: `worker` (processes that take jobs), `router` (a
Zenoh router that coordinators and workers connect to) and `certs init` (what runs across hosts
need to be private)."""

from __future__ import annotations

import argparse
import signal
import time

from orchestrator.coordinator import endpoints_flag, namespace_flag, zenoh_config_flag
from orchestrator.errors import UserError
from orchestrator.terminal import console
from workers.contract import keys
from workers.contract.keys import DEFAULT_NAMESPACE


def worker(args: argparse.Namespace) -> int:
    from orchestrator import local_workers

    zenoh_config = zenoh_config_flag(args.zenoh_config)
    connect = endpoints_flag(args.connect, "--connect", zenoh_config)
    namespace = namespace_flag(args.namespace)
    procs = local_workers.spawn(args.procs, connect, namespace=namespace, zenoh_config=zenoh_config)
    console.print(
        f"choreograph worker: {args.procs} processes serving {', '.join(connect)} (Ctrl-C to stop)", highlight=False
    )
    return _until_interrupted(lambda: any(proc.poll() is None for proc in procs), lambda: local_workers.stop(procs))


def router(args: argparse.Namespace) -> int:
    zenoh_config = zenoh_config_flag(args.zenoh_config)
    listen = endpoints_flag(args.listen, "--listen", zenoh_config)
    connect = endpoints_flag(args.connect, "--connect", zenoh_config)
    try:
        conf = keys.config("router", listen=listen, connect=connect, base=zenoh_config)
        session = keys.open_session(conf, f"--listen {', '.join(listen)}")
    except keys.ConfigError as exc:
        raise UserError(str(exc)) from None
    console.print(
        f"choreograph router {session.zid()}: listening on {', '.join(listen)}"
        + (f", meshed with {', '.join(connect)}" if connect else "")
        + " (Ctrl-C to stop)",
        highlight=False,
    )
    return _until_interrupted(lambda: True, session.close)


def _until_interrupted(running, stop) -> int:
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        while running():
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        stop()
    return 0


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def certs_init(args: argparse.Namespace) -> int:
    from orchestrator import certs

    hosts = [h.strip() for h in args.hosts.split(",") if h.strip()]
    namespaces = [namespace_flag(ns) for ns in args.namespace or [DEFAULT_NAMESPACE]]
    written = certs.init(args.dir, hosts, namespaces)
    console.print(f"choreograph certs: wrote {len(written)} files to {args.dir}", highlight=False)
    endpoint = f"tls/{hosts[0]}:7447"
    console.print(
        f"router:      choreograph router --listen tls/0.0.0.0:7447 --zenoh-config {args.dir / 'router.json5'}"
    )
    for ns in namespaces:
        home = certs.folder_of(args.dir, ns, namespaces)
        flag = "" if ns == DEFAULT_NAMESPACE else f" --namespace {ns}"
        console.print(
            f"coordinator: choreograph run SWEEP --listen {endpoint} --zenoh-config {home}/coordinator.json5{flag}\n"
            f"workers:     choreograph worker --connect {endpoint} --zenoh-config {home}/worker.json5{flag}",
            highlight=False,
        )
    console.print("Copy worker.json5 (it holds the workers' key) to the worker hosts, router.json5 to the routers'.")
    return 0
