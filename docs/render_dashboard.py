"""Render a run's dashboard to PNGs through a headless Rerun viewer (a script, not a test).

    python docs/render_dashboard.py RUN_DIR [--out docs]

Writes `dashboard-curves.png` (the curves recording at the end of the run) and
`dashboard-motion.png` (the motion recording two seconds into the last recorded motion). Needs a
Vulkan driver; on a machine without a GPU, Debian's `mesa-vulkan-drivers` (lavapipe) does.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import yaml
from rerun.experimental import ViewerClient

from orchestrator.dashboard import motion_segment_s, rerun_binary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs"))
    args = parser.parse_args()
    folder = args.run_dir / "dashboard"
    tasks = {yaml.safe_load(p.read_text())["task"] for p in (args.run_dir / "trials").glob("*/config.yaml")}
    kept = [int(p.stem) for p in (folder / "policies").glob("*/*.npz")]
    viewer = ViewerClient.spawn(headless=True, port=9877, hide_welcome_screen=True, executable_path=rerun_binary())
    try:
        viewer.open([str(p) for p in sorted(folder.glob("curves-*.rrd"))])
        time.sleep(2)
        viewer.save_screenshot(str(args.out / "dashboard-curves.png"))
        viewer.open([str(p) for p in sorted(folder.glob("motion-*.rrd"))])
        if kept:
            viewer.set_time("motion", duration=max(kept) * motion_segment_s(tasks) + 2.0, play_state="paused")
        time.sleep(2)
        viewer.save_screenshot(str(args.out / "dashboard-motion.png"))
    finally:
        viewer.quit()
    print(f"wrote {args.out / 'dashboard-curves.png'} and {args.out / 'dashboard-motion.png'}")


if __name__ == "__main__":
    main()
