"""The commands that show motion and recordings: `dashboard` (a run's saved recordings in Rerun's
viewer) and `replay` (a saved policy rolled out here), and the recording that they and `clip show`
(orchestrator/clips/command.py) send to a file, the native viewer or a served web viewer."""

from __future__ import annotations

import argparse
import os
import time
from typing import TYPE_CHECKING

from orchestrator.errors import UserError
from orchestrator.terminal import console

if TYPE_CHECKING:
    import rerun as rr


def dashboard(args: argparse.Namespace) -> int:
    from orchestrator.dashboard import VIEWER_MEMORY, rerun_binary

    files = sorted(str(p) for p in (args.run_dir / "dashboard").glob("*.rrd"))
    if not files:
        raise UserError(f"{args.run_dir / 'dashboard'}: no recordings (*.rrd) to open")
    web = ["--serve-web", "--web-viewer-port", str(args.serve_web)] if args.serve_web else []
    rerun = rerun_binary()
    if rerun is None:
        raise UserError("the rerun viewer is not installed (pip install rerun-sdk)")
    os.execv(rerun, [rerun, "--memory-limit", VIEWER_MEMORY, *web, *files])


def replay(args: argparse.Namespace) -> int:
    from orchestrator import replay

    config, job = replay.motion_job(args.run_dir, args.trial, args.iteration, args.seed)
    rec = motion_recording(args, f"replay-{args.trial}-{args.iteration}-{args.seed}")
    motion = replay.record(args.trial, config, job, rec)
    rec.flush(timeout_sec=10.0)
    console.print(
        f"replay of {args.trial} ({'iteration ' + str(args.iteration) if args.iteration is not None else 'best'}"
        f" policy, seed {args.seed}): {len(motion.xpos) - 1} steps, return {motion.episode_return:.1f}",
        highlight=False,
    )
    serve_until_stopped(args, rec, "the replay")
    return 0


def motion_recording(args: argparse.Namespace, recording_id: str) -> rr.RecordingStream:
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


def serve_until_stopped(args: argparse.Namespace, rec: rr.RecordingStream, what: str) -> None:
    if args.serve_web is not None:
        console.print(f"serving {what}; Ctrl-C to stop", highlight=False)
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
    rec.disconnect()
