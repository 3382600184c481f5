"""`choreograph`: parse the command line and dispatch to the command's module (orchestrator/driver.py
runs sweeps, orchestrator/hosts.py serves them from other hosts, orchestrator/viewing.py shows
recordings). A command's module is imported only when it runs, so `choreograph worker` loads no
learner; bad input is a UserError, printed as one line with exit code 2."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path

from workers.simulation.threads import pin_single_thread

pin_single_thread()  # before anything imports numpy

from orchestrator.errors import UserError  # noqa: E402
from orchestrator.terminal import error  # noqa: E402
from workers.contract.keys import DEFAULT_NAMESPACE  # noqa: E402

# command -> (module, function) that runs it
COMMANDS = {
    "run": ("orchestrator.driver", "run"),
    "resume": ("orchestrator.driver", "resume"),
    "status": ("orchestrator.driver", "status"),
    "worker": ("orchestrator.hosts", "worker"),
    "router": ("orchestrator.hosts", "router"),
    "certs": ("orchestrator.hosts", "certs_init"),
    "dashboard": ("orchestrator.viewing", "dashboard"),
    "replay": ("orchestrator.viewing", "replay"),
    "clip": ("orchestrator.clips.command", "clip"),
}


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    module, function = COMMANDS[args.command]
    try:
        return getattr(importlib.import_module(module), function)(args)
    except UserError as exc:
        error(str(exc))
        return exc.exit_code


def parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="choreograph", description="Experiment orchestration for motion control.")
    commands = parser.add_subparsers(dest="command", required=True)
    _run_commands(commands)
    _host_commands(commands)
    _view_commands(commands)
    return parser


def _run_commands(commands: argparse._SubParsersAction) -> None:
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


def _host_commands(commands: argparse._SubParsersAction) -> None:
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


def _view_commands(commands: argparse._SubParsersAction) -> None:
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
    show = clip.add_parser(
        "show", help="play a clip kinematically on a character (a BVH file: beside its skeleton), to check a map"
    )
    show.add_argument("clip", help="a clip name (walk, run, ...), a DeepMimic clip file or a BVH file")
    _character_flags(show)
    _retarget_flags(show)
    _showing_flags(show)
    imported = clip.add_parser("import", help="retarget a BVH file onto a character by inverse kinematics")
    imported.add_argument("clip", metavar="FILE.bvh", help="the BVH file")
    imported.add_argument("-o", "--output", required=True, metavar="CLIP", help="the clip file to write")
    imported.add_argument("--loop", action="store_true", help="mark the clip as looping (DeepMimic's wrap)")
    _character_flags(imported)
    _retarget_flags(imported)


def _character_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument("--character", metavar="XML", help="an MJCF model (default: choreograph's humanoid)")
    command.add_argument("--joints", metavar="MAP", help="with --character: chest=abdomen,neck=head,...")


def _retarget_flags(command: argparse.ArgumentParser) -> None:
    """How a BVH file is retargeted (orchestrator/clips/retarget.py)."""
    command.add_argument("--map", metavar="MAP.yaml", help="bodies: {BODY: BVH_JOINT} (default: a built-in map)")
    command.add_argument(
        "--scale", default="auto", metavar="auto|FACTOR", help="the root path's scale (auto: from leg length)"
    )
    command.add_argument("--frames", metavar="A:B", help="the BVH's frames A to B - 1 (from 0)")
    command.add_argument("--fps", type=float, metavar="F", help="resample to F frames a second (default: the file's)")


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


def _showing_flags(parser: argparse.ArgumentParser) -> None:
    shown = parser.add_mutually_exclusive_group()
    shown.add_argument("--serve-web", type=_port, nargs="?", const=9090, metavar="PORT", help="serve the web viewer")
    shown.add_argument("--save", type=Path, metavar="FILE.rrd", help="write the recording to a file, show nothing")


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


if __name__ == "__main__":
    sys.exit(main())
