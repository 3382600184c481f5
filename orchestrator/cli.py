"""`choreograph`: run sweeps, serve as a worker, show a run's trials."""

from __future__ import annotations

import argparse
import os
import signal
import socket
import sys
import time
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from workers.threads import pin_single_thread

pin_single_thread()  # before anything imports numpy

from pydantic import ValidationError  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.markup import escape  # noqa: E402

from orchestrator.errors import UserError  # noqa: E402
from workers.contract.keys import DEFAULT_NAMESPACE  # noqa: E402

if TYPE_CHECKING:
    import rerun as rr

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
    _serving_flags(run)
    run.add_argument("--run-dir", type=Path, default=None, help="default: runs/<name>-<UTC timestamp>")

    worker = commands.add_parser("worker", help="serve a running coordinator")
    worker.add_argument(
        "--connect",
        required=True,
        action="append",
        metavar="ENDPOINT",
        help="the coordinator's endpoint, or a router's (repeat for several)",
    )
    worker.add_argument(
        "--procs", type=_positive, default=os.cpu_count() or 1, help="worker processes (default: CPU count)"
    )
    _zenoh_flags(worker)

    router = commands.add_parser("router", help="run a Zenoh router that coordinators and workers connect to")
    router.add_argument("--listen", required=True, action="append", metavar="ENDPOINT", help="e.g. tls/0.0.0.0:7447")
    router.add_argument(
        "--connect", action="append", default=[], metavar="ENDPOINT", help="another router to mesh with (repeatable)"
    )
    router.add_argument("--zenoh-config", type=Path, metavar="FILE", help="a Zenoh config (JSON5), e.g. router.json5")

    certs = commands.add_parser("certs", help="certificates and Zenoh configs for runs across hosts")
    certs_init = certs.add_subparsers(dest="certs_command", required=True).add_parser(
        "init", help="a CA, certificates and mutual-TLS, access-controlled Zenoh configs in a new folder"
    )
    certs_init.add_argument("dir", type=Path)
    certs_init.add_argument(
        "--hosts",
        required=True,
        metavar="NAME[,NAME...]",
        help="host names and addresses that listen (coordinator, routers)",
    )
    certs_init.add_argument(
        "--namespace",
        action="append",
        default=None,
        metavar="NAME",
        help=f"a namespace with its own coordinator and worker identities (repeatable; default: {DEFAULT_NAMESPACE})",
    )

    resume = commands.add_parser("resume", help="continue a run directory from its checkpoints")
    resume.add_argument("run_dir", type=Path)
    resume.add_argument(
        "-o",
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extend the budget, e.g. -o budget.episodes=2000 (only budget.*, checkpoint.*, dashboard.*, verify.* "
        "may change)",
    )
    resume.add_argument("--add-seeds", metavar="SEEDS", help="add trials for these seeds, e.g. 5,6")
    resume.add_argument(
        "--continue",
        dest="go_on",
        metavar="IDS",
        help="run trials the schedule stopped early on to the budget, e.g. c3-s0,c3-s1 (stopped: all of them)",
    )
    _serving_flags(resume)

    status = commands.add_parser("status", help="the trial table of a run directory")
    status.add_argument("run_dir", type=Path)

    dashboard = commands.add_parser("dashboard", help="open a run's saved dashboard in Rerun's viewer")
    dashboard.add_argument("run_dir", type=Path)
    dashboard.add_argument(
        "--serve-web", type=_port, nargs="?", const=9090, metavar="PORT", help="serve the web viewer"
    )

    replay = commands.add_parser("replay", help="roll out a trial's saved policy and show its motion")
    replay.add_argument("run_dir", type=Path)
    replay.add_argument("--trial", required=True, metavar="ID", help="e.g. c0-s1")
    replay.add_argument(
        "--iteration", type=_non_negative, help="its best policy as of this iteration (default: the last)"
    )
    replay.add_argument("--seed", type=_non_negative, default=0, help="the episode's reset seed (default 0)")
    _showing_flags(replay)

    clip = commands.add_parser("clip", help="motion clips").add_subparsers(dest="clip_command", required=True)
    show = clip.add_parser("show", help="play a clip kinematically on a character, to check it and a joint map")
    show.add_argument("clip", help="a clip name (walk, run, ...) or a DeepMimic clip file")
    show.add_argument("--character", metavar="XML", help="an MJCF model (default: choreograph's humanoid)")
    show.add_argument("--joints", metavar="MAP", help="with --character: chest=abdomen,neck=head,...")
    _showing_flags(show)

    args = parser.parse_args(argv)
    try:
        command = {
            "certs": _certs_init,
            "router": _router,
            "clip": _clip_show,
            "run": _run,
            "resume": _resume,
            "worker": _worker,
            "status": _status,
            "dashboard": _dashboard,
            "replay": _replay,
        }[args.command]
        return command(args)
    except UserError as exc:
        console.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False, markup=True, soft_wrap=True)
        return exc.exit_code


def _serving_flags(command: argparse.ArgumentParser) -> None:
    """What `run` and `resume` share: workers, the endpoint, live viewing."""
    command.add_argument(
        "--workers",
        type=_non_negative,
        default=None,
        help="local worker processes to start (default: CPU count; 0: only external workers)",
    )
    command.add_argument(
        "--in-process",
        action="store_true",
        help="run every job in this process: no Zenoh, no workers (the same numbers; breakpoints work)",
    )
    where = command.add_mutually_exclusive_group()
    where.add_argument(
        "--listen",
        default=None,
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on, e.g. tls/0.0.0.0:7447 (default: loopback, free port)",
    )
    where.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="connect to Zenoh routers instead of listening (repeatable); local workers connect there too",
    )
    command.add_argument(
        "--allow-mixed-versions",
        action="store_true",
        help="give jobs to workers whose versions or physics differ (recorded: numbers may then depend on the worker)",
    )
    _zenoh_flags(command)
    live = command.add_mutually_exclusive_group()
    live.add_argument("--viewer", action="store_true", help="watch the dashboard live in Rerun's native viewer")
    live.add_argument(
        "--serve-web",
        type=_port,
        nargs="?",
        const=9090,
        metavar="PORT",
        help="serve Rerun's web viewer on PORT (default 9090; its data on PORT+1) for a browser elsewhere",
    )
    live.add_argument(
        "--connect-viewer", metavar="URL", help="stream to a running viewer, e.g. rerun+http://HOST:9876/proxy"
    )


def _zenoh_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--zenoh-config",
        type=Path,
        metavar="FILE",
        help="a Zenoh config (JSON5: certificates, access control), e.g. from choreograph certs init",
    )
    command.add_argument(
        "--namespace",
        default=DEFAULT_NAMESPACE,
        metavar="NAME",
        help=f"the key prefix that keeps runs sharing routers apart (default: {DEFAULT_NAMESPACE})",
    )


def _port(text: str) -> int:
    value = _non_negative(text)
    if not 1 <= value <= 65534:
        raise argparse.ArgumentTypeError(f"expected a port number from 1 to 65534, got {text!r}")
    return value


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


def _endpoints(texts: list[str], flag: str, zenoh_config: Path | None) -> list[str]:
    """Checked endpoints; tls and quic need certificates, and plain links beyond this host get a warning."""
    from workers.contract import keys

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
            _warn(
                f"{flag} {text}: anyone who reaches this port can join as a worker and send results; "
                "use tls with certificates from `choreograph certs init`"
            )
    return texts


def _namespace(text: str) -> str:
    from workers.contract.keys import check_namespace

    try:
        return check_namespace(text)
    except ValueError as exc:
        raise UserError(f"--namespace: {exc}") from None


def _zenoh_config(path: Path | None) -> Path | None:
    """The file, once Zenoh has read it (exit 2 with Zenoh's reason otherwise)."""
    from workers.contract import keys

    try:
        keys.load_config(path)
    except keys.ConfigError as exc:
        raise UserError(f"--zenoh-config {exc}") from None
    return path


def _free_loopback_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _run(args: argparse.Namespace) -> int:
    stop = _Stop.install()
    from orchestrator import sweep
    from orchestrator.adaptive import Adaptive
    from orchestrator.loop import RunLoop
    from orchestrator.rundir import RunDir, default_path
    from orchestrator.trials import Trial

    plan = sweep.load(args.sweep, args.override)
    serving = _serving(args)
    _live(args).check()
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
    return _drive(what, adaptive, loop, plan, rundir, serving, args, stop)


def _resume(args: argparse.Namespace) -> int:
    stop = _Stop.install()
    from orchestrator import resume
    from orchestrator.adaptive import Adaptive, check_recorded
    from orchestrator.loop import RunLoop
    from orchestrator.rundir import RunDir, read_search

    add_seeds = resume.parse_seeds(args.add_seeds) if args.add_seeds else []
    serving = _serving(args)
    _live(args).check()
    rundir = RunDir.open(args.run_dir)
    try:
        ran, plan = resume.load(rundir, args.override, add_seeds, args.go_on)
        restorer = resume.Restorer(ran, rundir, _warn)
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
    return _drive(what, adaptive, loop, plan, rundir, serving, args, stop)


def _live(args: argparse.Namespace):
    from orchestrator.dashboard import Live

    return Live(viewer=args.viewer, serve_web=args.serve_web, connect=args.connect_viewer)


def _warn(text: str) -> None:
    console.print(f"[yellow]warning:[/yellow] {escape(text)}", highlight=False, soft_wrap=True)


def _serving(args: argparse.Namespace) -> _Zenoh | _InProcess:
    if args.in_process:
        if any(x is not None for x in (args.listen, args.connect, args.workers, args.zenoh_config)):
            raise UserError(
                "--in-process runs every job in this process: "
                "it takes no --listen, --connect, --workers or --zenoh-config"
            )
        return _InProcess()
    zenoh_config = _zenoh_config(args.zenoh_config)
    if args.connect is not None:
        listen, connect = [], _endpoints(args.connect, "--connect", zenoh_config)
    else:
        listen = _endpoints([args.listen], "--listen", zenoh_config) if args.listen else [_free_loopback_endpoint()]
        connect = []
    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
    return _Zenoh(listen, connect, workers, _namespace(args.namespace), zenoh_config, args.allow_mixed_versions)


class _InProcess:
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


class _Zenoh:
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
        from workers.contract import keys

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
        from workers.environment import describe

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


def _drive(what, adaptive, loop, plan, rundir, serving: _Zenoh | _InProcess, args, stop: _Stop) -> int:
    """Serve the trials until they end or a stop."""
    from orchestrator.dashboard import Dashboard
    from orchestrator.progress import Progress, search_lines, summary_table
    from orchestrator.trial_status import TrialStatus

    console.print(
        f"choreograph: {what}; coordinator on [bold]{serving.where}[/bold]; results in {rundir.path}", highlight=False
    )
    trials = loop.trials
    expected = adaptive.configurations * len(plan.seeds)
    dashboard = Dashboard(rundir.path / "dashboard", trials, plan.dashboard.motion_every, _live(args), expected)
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
    console.print(f"results: {rundir.path} (summary.json, trials/<id>/metrics.jsonl, best_policy.npz)", highlight=False)
    if reason is not None:
        console.print(f"[red]stopped:[/red] {reason}; continue with: choreograph resume {rundir.path}", highlight=False)
        return 128 + stop.signal if stop.signal is not None else 1
    return 1 if any(row["status"] == TrialStatus.FAILED for row in rows) else 0


class _Stop:
    """SIGINT/SIGTERM: the first asks the run to checkpoint and stop; a second one exits at once
    (what is checkpointed still resumes)."""

    def __init__(self):
        self.signal: int | None = None

    @classmethod
    def install(cls) -> _Stop:
        stop = cls()
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, stop._handle)
        return stop

    def _handle(self, signum, frame) -> None:
        if self.signal is not None:
            os._exit(128 + signum)
        self.signal = signum


def _worker(args: argparse.Namespace) -> int:
    from orchestrator import local_workers

    zenoh_config = _zenoh_config(args.zenoh_config)
    connect = _endpoints(args.connect, "--connect", zenoh_config)
    namespace = _namespace(args.namespace)
    procs = local_workers.spawn(args.procs, connect, namespace=namespace, zenoh_config=zenoh_config)
    console.print(
        f"choreograph worker: {args.procs} processes serving {', '.join(connect)} (Ctrl-C to stop)", highlight=False
    )
    return _until_interrupted(lambda: any(proc.poll() is None for proc in procs), lambda: local_workers.stop(procs))


def _router(args: argparse.Namespace) -> int:
    from workers.contract import keys

    zenoh_config = _zenoh_config(args.zenoh_config)
    listen = _endpoints(args.listen, "--listen", zenoh_config)
    connect = _endpoints(args.connect, "--connect", zenoh_config)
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


def _certs_init(args: argparse.Namespace) -> int:
    from orchestrator import certs

    hosts = [h.strip() for h in args.hosts.split(",") if h.strip()]
    namespaces = [_namespace(ns) for ns in args.namespace or [DEFAULT_NAMESPACE]]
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


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _status(args: argparse.Namespace) -> int:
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
        _warn(
            f"{len(mixed)} workers with other versions or physics got jobs (--allow-mixed-versions): the numbers "
            f"may depend on which worker ran what; see {args.run_dir / WORKER_EVENTS}"
        )
    for event in events:
        if event["event"] == "quarantined":
            _warn(f"worker {event['worker']} was quarantined: {'; '.join(map(str, event['details']))}")
    return 0


def _dashboard(args: argparse.Namespace) -> int:
    from orchestrator.dashboard import VIEWER_MEMORY, rerun_binary

    files = sorted(str(p) for p in (args.run_dir / "dashboard").glob("*.rrd"))
    if not files:
        raise UserError(f"{args.run_dir / 'dashboard'}: no recordings (*.rrd) to open")
    web = ["--serve-web", "--web-viewer-port", str(args.serve_web)] if args.serve_web else []
    rerun = rerun_binary()
    if rerun is None:
        raise UserError("the rerun viewer is not installed (pip install rerun-sdk)")
    os.execv(rerun, [rerun, "--memory-limit", VIEWER_MEMORY, *web, *files])


def _replay(args: argparse.Namespace) -> int:
    from orchestrator import replay

    config, job = replay.motion_job(args.run_dir, args.trial, args.iteration, args.seed)
    rec = _motion_recording(args, f"replay-{args.trial}-{args.iteration}-{args.seed}")
    motion = replay.record(args.trial, config, job, rec)
    rec.flush(timeout_sec=10.0)
    console.print(
        f"replay of {args.trial} ({'iteration ' + str(args.iteration) if args.iteration is not None else 'best'}"
        f" policy, seed {args.seed}): {len(motion.xpos) - 1} steps, return {motion.episode_return:.1f}",
        highlight=False,
    )
    _serve_until_stopped(args, rec, "the replay")
    return 0


def _clip_show(args: argparse.Namespace) -> int:
    from orchestrator import imitation, replay

    task: dict[str, Any] = {"imitate": args.clip}
    if args.character is not None:
        pairs = [item.partition("=") for item in (args.joints or "").split(",") if item]
        if not pairs or any(not sep or not a or not b for a, sep, b in pairs):
            raise UserError("--character needs --joints CLIP_JOINT=MODEL_JOINT,... (e.g. chest=abdomen,neck=head)")
        task["character"] = {"xml": args.character, "joints": {a: b for a, _, b in pairs}}
    elif args.joints is not None:
        raise UserError("--joints maps the joints of a --character")
    try:
        config = imitation.ImitateConfig.model_validate(imitation.anchor_paths(task, Path.cwd()))
    except ValidationError as exc:
        raise UserError(f"clip show: {exc.errors()[0]['msg']}") from None
    spec = imitation.resolve(config)
    assert not isinstance(spec, str)
    rec = _motion_recording(args, f"clip-{args.clip}")
    frames = replay.record_clip(spec, rec)
    rec.flush(timeout_sec=10.0)
    console.print(f"clip {args.clip} on {spec.character}: {frames} frames", highlight=False)
    _serve_until_stopped(args, rec, "the clip")
    return 0


def _showing_flags(parser: argparse.ArgumentParser) -> None:
    shown = parser.add_mutually_exclusive_group()
    shown.add_argument("--serve-web", type=_port, nargs="?", const=9090, metavar="PORT", help="serve the web viewer")
    shown.add_argument("--save", type=Path, metavar="FILE.rrd", help="write the recording to a file, show nothing")


def _motion_recording(args: argparse.Namespace, recording_id: str) -> rr.RecordingStream:
    """A motion recording going where `_showing_flags` say: a file, the web viewer or a native one."""
    import rerun as rr

    from orchestrator.dashboard import APP_IDS, Live

    rec = rr.RecordingStream(APP_IDS["motion"], recording_id=recording_id)
    if args.save is not None:
        sinks = [rr.FileSink(args.save)]
    else:
        [sinks] = Live(viewer=args.serve_web is None, serve_web=args.serve_web).sinks(1)
    rec.set_sinks(*sinks)
    return rec


def _serve_until_stopped(args: argparse.Namespace, rec: rr.RecordingStream, what: str) -> None:
    if args.serve_web is not None:
        console.print(f"serving {what}; Ctrl-C to stop", highlight=False)
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
    rec.disconnect()


if __name__ == "__main__":
    sys.exit(main())
