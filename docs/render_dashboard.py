"""Render a run's dashboard to PNGs through a headless Rerun viewer (a script, not a test).

    python docs/render_dashboard.py RUN_DIR [--out docs] [--name dashboard] [--at 2.0]

Writes `<name>-curves.png` (the curves recording at the end of the run) and `<name>-motion.png`
(the motion recording at clip time `--at` seconds, where each trial shows its latest recording).
Needs a Vulkan driver; on a machine without a GPU, Debian's `mesa-vulkan-drivers` (lavapipe) does.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from rerun.experimental import ViewerClient

from orchestrator import scene
from orchestrator.dashboard import rerun_binary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--name", default="dashboard")
    parser.add_argument("--at", type=float, default=2.0, help="the clip time (s) to show the motion at")
    args = parser.parse_args()
    folder = args.run_dir / "dashboard"
    curves, motion = args.out / f"{args.name}-curves.png", args.out / f"{args.name}-motion.png"
    viewer = ViewerClient.spawn(headless=True, port=9877, hide_welcome_screen=True, executable_path=rerun_binary())
    try:
        viewer.open([str(p) for p in sorted(folder.glob("curves-*.rrd"))])
        time.sleep(2)
        viewer.save_screenshot(str(curves))
        viewer.open([str(p) for p in sorted(folder.glob("motion-*.rrd"))])
        viewer.set_time(scene.TIMELINE, duration=args.at, play_state="paused")
        time.sleep(2)
        viewer.save_screenshot(str(motion))
    finally:
        viewer.quit()
    print(f"wrote {curves} and {motion}")


if __name__ == "__main__":
    main()
