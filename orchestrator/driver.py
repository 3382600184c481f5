"""Running a sweep: `run` and `resume` start the trials, `drive` serves them until they end or a
signal stops them, and `status` reads a run directory's state back."""

from __future__ import annotations

import argparse
import os
import signal

from orchestrator.coordinator import InProcessCoordinator, ZenohCoordinator, coordinator
from orchestrator.errors import UserError
from orchestrator.terminal import console, warn


def run(args: argparse.Namespace) -> int:
    stop = Stop.install()
    from orchestrator import sweep
    from orchestrator.adaptive import Adaptive
    from orchestrator.loop import RunLoop
    from orchestrator.rundir import RunDir, default_path
    from orchestrator.trials import Trial

    plan = sweep.load(args.sweep, args.override)
    serving = coordinator(args)
    live(args).check()
    adaptive = Adaptive(plan, lambda spec, index: (Trial(spec, index), []))
    loop = RunLoop(adaptive)
    trials = loop.trials
    serving.open()
    try:
        rundir = RunDir.create(args.run_dir or default_path(plan.name), plan.resolved)
    except UserError:
        serving.close()
        raise
    what = f"{len(trials)} trials of {args.sweep}"
    if plan.search is not None:
        what = f"a search of {plan.search.trials} configurations x {len(plan.seeds)} seeds of {args.sweep}"
    return drive(what, adaptive, loop, plan, rundir, serving, args, stop)


def resume(args: argparse.Namespace) -> int:
    stop = Stop.install()
    from orchestrator.adaptive import Adaptive, check_recorded
    from orchestrator.loop import RunLoop
    from orchestrator.resume import Restorer, load, parse_seeds
    from orchestrator.rundir import RunDir, read_search

    add_seeds = parse_seeds(args.add_seeds) if args.add_seeds else []
    serving = coordinator(args)
    live(args).check()
    rundir = RunDir.open(args.run_dir)
    try:
        ran, plan = load(rundir, args.override, add_seeds, args.go_on)
        restorer = Restorer(ran, rundir, warn)
        adaptive = Adaptive(plan, restorer)
        loop = RunLoop(adaptive)  # the trials as their checkpoints and the decisions made again leave them
        trials = loop.trials
        check_recorded(adaptive, read_search(rundir.path))
        restorer.settle()
        rundir.write_sweep(plan.resolved)
        serving.open()
    except BaseException:
        rundir.close()
        raise
    todo = sum(trial.active for trial in trials)
    what = f"resuming {todo} of {len(trials)} trials of {args.run_dir}"
    return drive(what, adaptive, loop, plan, rundir, serving, args, stop)


def live(args: argparse.Namespace):
    from orchestrator.dashboard import Live

    return Live(viewer=args.viewer, serve_web=args.serve_web, connect=args.connect_viewer)


def drive(
    what, adaptive, loop, plan, rundir, serving: ZenohCoordinator | InProcessCoordinator, args, stop: Stop
) -> int:
    """Serve the trials until they end or a stop."""
    from orchestrator.dashboard import Dashboard
    from orchestrator.progress import Progress, search_lines, summary_table
    from orchestrator.trial_status import TrialStatus

    console.print(
        f"choreograph: {what}; coordinator on [bold]{serving.where}[/bold]; results in {rundir.path}",
        highlight=False,
        soft_wrap=True,
    )
    trials = loop.trials
    expected = adaptive.configurations * len(plan.seeds)
    dashboard = Dashboard(rundir.path / "dashboard", trials, plan.dashboard.motion_every, live(args), expected)
    for trial in trials:
        dashboard.replay(trial, loop.restored[trial.spec.id])
    executor = serving.start(rundir, plan.tasks, plan.verify.fraction)

    def stopping() -> str | None:
        if stop.signal is not None:
            return f"interrupted by {signal.Signals(stop.signal).name}"
        return serving.gone()

    try:
        with Progress(trials, executor, serving.where, console) as progress:
            reason = loop.run(
                executor, rundir, plan.checkpoint, on_tick=progress.tick, stop=stopping, observer=dashboard
            )
    finally:
        dashboard.close()
        serving.close()
        rundir.close()
    rows = [t.summary() for t in trials]
    console.print(summary_table(rows))
    for line in search_lines(adaptive.summary()):
        console.print(line, highlight=False)
    # soft_wrap: a path or command stays on one line, to be copied whole from a log
    console.print(
        f"results: {rundir.path} (summary.json, trials/<id>/metrics.jsonl, best_policy.npz)",
        highlight=False,
        soft_wrap=True,
    )
    if reason is not None:
        console.print(
            f"[red]stopped:[/red] {reason}; continue with: choreograph resume {rundir.path}",
            highlight=False,
            soft_wrap=True,
        )
        return 128 + stop.signal if stop.signal is not None else 1
    return 1 if any(row["status"] == TrialStatus.FAILED for row in rows) else 0


class Stop:
    """SIGINT/SIGTERM: the first asks the run to checkpoint and stop; a second one exits at once
    (what is checkpointed still resumes)."""

    def __init__(self):
        self.signal: int | None = None

    @classmethod
    def install(cls) -> Stop:
        stop = cls()
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, stop._handle)
        return stop

    def _handle(self, signum, frame) -> None:
        if self.signal is not None:
            os._exit(128 + signum)
        self.signal = signum


def status(args: argparse.Namespace) -> int:
    from orchestrator.progress import search_lines, summary_table
    from orchestrator.rundir import (
        WORKER_EVENTS,
        latest_checkpoint,
        lock_holder,
        read_search,
        read_summary,
        worker_events,
    )
    from orchestrator.trial_status import TrialStatus

    rows = read_summary(args.run_dir)
    holder = lock_holder(args.run_dir)
    for row in rows:
        if holder is None and TrialStatus(row["status"]).active:
            row["status"] = TrialStatus.INTERRUPTED  # its coordinator died without saying so
        if row["status"] in (TrialStatus.INTERRUPTED, TrialStatus.FAILED):
            found = latest_checkpoint(args.run_dir / "trials" / row["id"] / "checkpoints", lambda text: None)
            start = f"iteration {found[0]['iteration']}" if found else "the start"
            row["status"] += f" (resumable from {start})"
    console.print(summary_table(rows))
    for line in search_lines(read_search(args.run_dir)):
        console.print(line, highlight=False)
    console.print(f"coordinator: {holder}" if holder else "no coordinator runs on this directory", highlight=False)
    events = worker_events(args.run_dir)
    mixed = [e for e in events if e["event"] == "mixed versions"]
    if mixed:
        warn(
            f"{len(mixed)} workers with other versions or physics got jobs (--allow-mixed-versions): the numbers "
            f"may depend on which worker ran what; see {args.run_dir / WORKER_EVENTS}"
        )
    for event in events:
        if event["event"] == "quarantined":
            warn(f"worker {event['worker']} was quarantined: {'; '.join(map(str, event['details']))}")
    return 0
