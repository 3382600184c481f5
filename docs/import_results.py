"""docs/import.md: how closely `choreograph clip import` retargets BVH clips onto the humanoid.

    python docs/import_results.py [BVH...] [--out docs/import.md]

Each BVH file (default: the four GAMES-105 clips in tests/data/games105/) is retargeted as
`clip import` does, with its built-in map, and measured: the mapped bodies' position errors, the
feet's penetration and sliding in the skeleton's stances (and the clip's own feet's sliding on the
same floor, measured as the retargeted feet's), and the IK's time (the median of three imports, one
process, on this machine).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from orchestrator.clips import bvh, maps, retarget  # noqa: E402
from workers.simulation.motion import character  # noqa: E402

GAMES105 = ROOT / "tests" / "data" / "games105"
CLIPS = [GAMES105 / f"{name}.bvh" for name in ("walk_forward", "run_forward", "idle", "walk_and_turn_left")]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("files", nargs="*", type=Path, default=CLIPS)
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("import.md"))
    args = parser.parse_args()
    humanoid = character.build(character.humanoid_xml(), {n: n for n, _ in character.JOINTS}, (), "humanoid")
    names = " ".join(str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p) for p in args.files)
    lines = [
        "# BVH import",
        "",
        f"Made by `python docs/import_results.py {names}` (do not edit by hand): each clip retargeted",
        "onto choreograph's humanoid by its built-in map, as `choreograph clip import` does",
        "(orchestrator/clips/retarget.py says how). Errors are the mapped bodies' origins against their",
        "targets, in metres: the skeleton's hips and feet scaled by leg length (the root where the humanoid's",
        "pelvis sits on its hips), the bodies on the pelvis and torso (hips, shoulders, neck) where the",
        "humanoid's sit on them, turning as the skeleton's do, and the limbs at the humanoid's bone lengths in",
        "the skeleton's directions. Sliding is the most a foot's lowest point moves over the ground in one",
        "frame of the skeleton's stances (its foot's lowest point within 3 cm of the lowest it gets and slower",
        "than 0.5 m/s, as mocap tools label contacts) while within 1 cm of the ground; the clip's own is the",
        "same of the skeleton's feet (their joints and End Sites, scaled and placed on the same floor). IK",
        "time: median of three imports in one process on this project's 2-core machine.",
        "",
        "| clip | frames | fps | mean error | max error | worst body | below the floor | sliding "
        "| the clip's own sliding | IK time | per 1,000 frames |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for path in args.files:
        motion = bvh.parse(path.read_text(), path.name)
        body_map = maps.recognize(motion.names, path.name)
        model, feet = humanoid.model, humanoid.feet
        runs = [retarget.retarget(motion, model, body_map, feet, None, slice(None), None) for _ in range(3)]
        q = runs[0].quality
        seconds = statistics.median(r.quality.seconds for r in runs)
        worst = q.bodies[int(q.max_error.argmax())]
        lines.append(
            f"| {path.stem} | {q.frames} | {motion.fps:.4g} | {q.mean_error.mean():.3f} | {q.max_error.max():.3f} | "
            f"{worst} | {q.penetration:.3f} | {q.sliding:.3f} | {q.source_sliding:.3f} | {seconds:.2f} s | "
            f"{1000 * seconds / q.frames:.2f} s |"
        )
    lines.append("")
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
