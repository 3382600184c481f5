"""`choreograph`: run sweeps, serve as a worker, show a run's trials."""

from __future__ import annotations

import argparse
import os
import signal
import socket
import sys
import time
from pathlib import Path

from workers.threads import pin_single_thread

pin_single_thread()  # before anything imports numpy

from rich.console import Console  # noqa: E402

from orchestrator.errors import UserError  # noqa: E402

console = Console(width=None if sys.stdout.isatty() else 140)  # log files get whole table rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="choreograph", description="Experiment orchestration for motion control.")
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("run", help="run a sweep file")
    run.add_argument("sweep", help="sweep file (YAML)")
    run.add_argument(
        "-o",
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set a dotted key, e.g. -o params.popsize=32 -o task=Hopper-v5",
    )
    run.add_argument(
        "--workers",
        type=_non_negative,
        default=os.cpu_count() or 1,
        help="local worker processes to start (default: CPU count; 0: only external workers)",
    )
    run.add_argument(
        "--listen",
        default=None,
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (default: loopback, free port)",
    )
    run.add_argument("--run-dir", type=Path, default=None, help="default: runs/<name>-<UTC timestamp>")

    worker = commands.add_parser("worker", help="serve a running coordinator")
    worker.add_argument("--connect", required=True, metavar="ENDPOINT", help="the coordinator's endpoint")
    worker.add_argument(
        "--procs", type=_positive, default=os.cpu_count() or 1, help="worker processes (default: CPU count)"
    )

    status = commands.add_parser("status", help="the trial table of a run directory")
    status.add_argument("run_dir", type=Path)

    args = parser.parse_args(argv)
    try:
        return {"run": _run, "worker": _worker, "status": _status}[args.command](args)
    except UserError as exc:
        console.print(f"[red]error:[/red] {exc}", highlight=False, markup=True, soft_wrap=True)
        return exc.exit_code


def _non_negative(text: str) -> int:
    value = int(text) if text.isdigit() else -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def _positive(text: str) -> int:
    value = _non_negative(text)
    if value == 0:
        raise argparse.ArgumentTypeError("expected a positive integer, got 0")
    return value


def _endpoint(text: str, flag: str) -> str:
    from workers.session import check_endpoint

    try:
        return check_endpoint(text)
    except ValueError as exc:
        raise UserError(f"{flag}: {exc}") from None


def _free_loopback_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _run(args: argparse.Namespace) -> int:
    import zenoh

    from orchestrator import local_workers, sweep
    from orchestrator.progress import Progress, summary_table
    from orchestrator.rundir import RunDir, default_path
    from orchestrator.scheduler import Scheduler
    from orchestrator.trials import Trial, run_trials
    from workers import session

    plan = sweep.load(args.sweep, args.override)
    listen = _endpoint(args.listen, "--listen") if args.listen else _free_loopback_endpoint()
    # Local workers reach a wildcard listener through loopback.
    local = listen.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")
    trials = [Trial(spec, i) for i, spec in enumerate(plan.trials)]
    try:
        zsession = zenoh.open(session.config("peer", listen=[listen]))
    except zenoh.ZError as exc:
        raise UserError(f"--listen {listen}: cannot listen there: {exc}") from None
    try:
        rundir = RunDir.create(args.run_dir or default_path(plan.trials[0].config.name), plan.resolved)
    except UserError:
        zsession.close()
        raise
    console.print(
        f"choreograph: {len(trials)} trials of {args.sweep}; coordinator on [bold]{listen}[/bold]; "
        f"results in {rundir.path}",
        highlight=False,
    )
    scheduler = Scheduler(zsession)
    # Worker output goes to a file: several processes writing to one terminal garble the live table.
    worker_log = open(rundir.path / "workers.log", "ab")
    procs = local_workers.spawn(args.workers, local, wait_s=60, log=worker_log)
    outcome = None
    try:
        with Progress(trials, scheduler, listen, console) as progress:

            def tick() -> None:
                progress.tick()
                if procs and scheduler.workers == 0 and all(proc.poll() is not None for proc in procs):
                    raise _WorkersExited

            run_trials(trials, scheduler, rundir, on_tick=tick)
    except KeyboardInterrupt:
        outcome = "interrupted"
    except _WorkersExited:
        outcome = f"all local workers exited and none other is connected; see {rundir.path / 'workers.log'}"
    finally:
        local_workers.stop(procs)
        worker_log.close()
        zsession.close()
    if outcome is not None:
        for trial in trials:
            if trial.active:
                trial.status = "interrupted"
        rundir.write_summary([t.summary() for t in trials])
    rundir.close()
    rows = [t.summary() for t in trials]
    console.print(summary_table(rows))
    console.print(f"results: {rundir.path} (summary.json, trials/<id>/metrics.jsonl, best_policy.npz)", highlight=False)
    if outcome == "interrupted":
        return 130
    if outcome is not None:
        console.print(f"[red]error:[/red] {outcome}", highlight=False)
        return 1
    return 1 if any(row["status"] == "failed" for row in rows) else 0


class _WorkersExited(Exception):
    pass


def _worker(args: argparse.Namespace) -> int:
    from orchestrator import local_workers

    endpoint = _endpoint(args.connect, "--connect")
    procs = local_workers.spawn(args.procs, endpoint)
    console.print(f"choreograph worker: {args.procs} processes serving {endpoint} (Ctrl-C to stop)", highlight=False)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        while any(proc.poll() is None for proc in procs):
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        local_workers.stop(procs)
    return 0


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _status(args: argparse.Namespace) -> int:
    from orchestrator.progress import summary_table
    from orchestrator.rundir import read_summary

    rows = read_summary(args.run_dir)
    console.print(summary_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
