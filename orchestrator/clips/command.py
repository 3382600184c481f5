"""`choreograph clip import FILE.bvh -o CLIP` and `clip show` (of a clip, or of a BVH file beside the
character it retargets onto)."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from pydantic import ValidationError
from rich.table import Table

from orchestrator.clips import bvh as bvh_file
from orchestrator.clips import maps
from orchestrator.clips.clip_files import KINDS, deepmimic_text, qpos_text
from orchestrator.clips.retarget import Retargeted, retarget
from orchestrator.errors import UserError
from orchestrator.rundir import write_atomic
from orchestrator.terminal import console
from workers.contract.motion import MAX_CLIP_CHARS
from workers.simulation.motion import character as characters
from workers.simulation.motion.clip import JOINTS, ClipError, parse

MAX_BVH_BYTES = 100_000_000
SKELETON_BESIDE = np.array([0.0, 1.0, 0.0])  # where `clip show` draws the BVH's skeleton, from the character


def clip(args: argparse.Namespace) -> int:
    if args.clip_command == "import":
        return import_clip(args)
    if args.clip.lower().endswith(".bvh"):
        return _show_bvh(args)
    return _show_clip(args)


def joint_map(args: argparse.Namespace, required: bool = True) -> dict[str, str]:
    """--joints CLIP_JOINT=MODEL_JOINT,... of a --character (humanoid: its own; none given, where
    not `required`: a character without DeepMimic's skeleton)."""
    if args.character is None:
        if args.joints is not None:
            raise UserError("--joints maps the joints of a --character")
        return {name: name for name, _ in JOINTS}
    if args.joints is None and not required:
        return {}
    pairs = [item.partition("=") for item in (args.joints or "").split(",") if item]
    if not pairs or any(not sep or not a or not b for a, sep, b in pairs):
        raise UserError("--character needs --joints CLIP_JOINT=MODEL_JOINT,... (e.g. chest=abdomen,neck=head)")
    return {a: b for a, _, b in pairs}


def _character(args: argparse.Namespace) -> characters.Character:
    """The character a BVH file is retargeted onto; without --joints, every joint its own."""
    joints = joint_map(args, required=False)
    if args.character is None:
        return characters.build(characters.humanoid_xml(), joints, (), "humanoid")
    path = Path(args.character)
    try:
        xml = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the character: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        if joints:
            return characters.build(xml, joints, (), str(path))
        model = mujoco.MjModel.from_xml_string(xml)
    except (characters.CharacterError, ValueError) as exc:
        raise UserError(f"--character: {exc}") from None
    kinds = [int(model.jnt_type[j]) for j in range(model.njnt)]
    if any(kind not in KINDS for kind in kinds):
        raise UserError(f"--character: {path}: a clip holds free, ball and hinge joints only; the model has others")
    own = {model.joint(j).name: 4 if kinds[j] == mujoco.mjtJoint.mjJNT_BALL else 1 for j in range(1, model.njnt)}
    try:
        return characters.build(xml, {name: name for name in own}, (), str(path), own)
    except characters.CharacterError as exc:
        raise UserError(f"--character: {exc}") from None


def _scale(text: str) -> float | None:
    if text == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not np.isfinite(value) or value <= 0:
        raise UserError(f"--scale: expected auto or a positive number, got {text!r}")
    return value


def _frames(text: str | None) -> slice:
    if text is None:
        return slice(None)
    first, sep, last = text.partition(":")
    try:
        a, b = (int(v) if v else None for v in (first, last))
    except ValueError:
        a = b = -1
    if not sep or (a is not None and a < 0) or (b is not None and b < 0):
        raise UserError(f"--frames: expected A:B (frame numbers from 0, either may be left out), got {text!r}")
    return slice(a, b)


def _show_clip(args: argparse.Namespace) -> int:
    from orchestrator import motion, replay
    from orchestrator.viewing import motion_recording, serve_until_stopped

    task: dict[str, Any] = {"imitate": args.clip}
    joints = joint_map(args, required=False)  # none: a clip of the character's generalized positions
    if args.character is not None:
        task["character"] = {"xml": args.character, "joints": joints}
    try:
        config = motion.ImitateConfig.model_validate(motion.anchor_paths(task, Path.cwd()))
    except ValidationError as exc:
        raise UserError(f"clip show: {exc.errors()[0]['msg']}") from None
    spec = motion.resolve(config)
    assert not isinstance(spec, str)
    rec = motion_recording(args, f"clip-{args.clip}")
    frames = replay.record_clip(spec, rec)
    rec.flush(timeout_sec=10.0)
    console.print(f"clip {args.clip} on {spec.character}: {frames} frames", highlight=False)
    serve_until_stopped(args, rec, "the clip")
    return 0


def _retargeted(args: argparse.Namespace) -> tuple[characters.Character, bvh_file.Bvh, Retargeted]:
    path = Path(args.clip)
    try:
        if path.stat().st_size > MAX_BVH_BYTES:
            raise UserError(f"{path}: {path.stat().st_size:,} bytes; at most {MAX_BVH_BYTES:,} are read")
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the BVH file: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        motion = bvh_file.parse(text, str(path))
    except bvh_file.BvhError as exc:
        raise UserError(str(exc)) from None
    if args.fps is not None and not (np.isfinite(args.fps) and 0 < args.fps <= 1000):
        raise UserError(f"--fps: expected a rate above 0 and at most 1000, got {args.fps}")
    body_map = maps.read(Path(args.map)) if args.map else maps.recognize(motion.names, str(path))
    character = _character(args)
    done = retarget(
        motion, character.model, body_map, character.feet, _scale(args.scale), _frames(args.frames), args.fps
    )
    return character, motion, done


def _clip_text(args: argparse.Namespace, character: characters.Character, done: Retargeted, loop: bool) -> str:
    """DeepMimic's format for a character with DeepMimic's joints, else generalized positions."""
    if args.character is not None and args.joints is None:
        return qpos_text(character.model, done.qpos, done.fps, loop)
    return deepmimic_text(character, done.qpos, done.fps, loop)


def import_clip(args: argparse.Namespace) -> int:
    character, _, done = _retargeted(args)
    text = _clip_text(args, character, done, args.loop)
    if len(text) > MAX_CLIP_CHARS:
        raise UserError(
            f"{args.clip}: the clip would have {len(text):,} characters; at most {MAX_CLIP_CHARS:,} travel in a job "
            "(import fewer frames with --frames, or a lower --fps)"
        )
    try:
        parse(text, args.output)  # what every tracking task will read
    except ClipError as exc:
        raise UserError(f"{args.output}: the retargeted clip does not read back: {exc}") from None
    out = Path(args.output)
    if not out.parent.is_dir():
        raise UserError(f"-o: {out.parent} is not a folder")
    write_atomic(out, text.encode())
    q = done.quality
    console.print(f"{args.clip} -> {out}: {q.frames} frames at {done.fps:g} fps, IK {q.seconds:.2f} s", highlight=False)
    table = Table()
    for column in ("body", "mean error (m)", "max error (m)"):
        table.add_column(column, justify="left" if column == "body" else "right")
    for body, mean, most in zip(q.bodies, q.mean_error, q.max_error):
        table.add_row(body, f"{mean:.4f}", f"{most:.4f}")
    table.add_row("all", f"{q.mean_error.mean():.4f}", f"{q.max_error.max():.4f}")
    console.print(table)
    console.print(
        f"feet: deepest below the floor {q.penetration:.4f} m; most sliding in contact {q.sliding:.4f} m a frame "
        f"(the clip's own feet: {q.source_sliding:.4f} m a frame)",
        highlight=False,
    )
    return 0


def _show_bvh(args: argparse.Namespace) -> int:
    import rerun as rr

    from orchestrator import motion, replay, scene
    from orchestrator.viewing import motion_recording, serve_until_stopped

    character, skeleton_of, done = _retargeted(args)
    rec = motion_recording(args, f"clip-{Path(args.clip).stem}")
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "retargeted.txt"
        path.write_text(_clip_text(args, character, done, loop=False))
        task: dict[str, Any] = {"imitate": str(path)}
        if args.character is not None:
            task["character"] = {"xml": str(Path(args.character).resolve()), "joints": joint_map(args, False)}
        spec = motion.resolve(motion.ImitateConfig.model_validate(task))
        assert not isinstance(spec, str)
        frames = replay.record_clip(spec, rec, cycles=1)
    skeleton = done.skeleton + SKELETON_BESIDE
    parents = [j.parent for j in skeleton_of.joints]
    for f, points in enumerate(skeleton):
        rec.set_time(scene.TIMELINE, duration=f / done.fps)
        rec.log("motion/skeleton/joints", rr.Points3D(points, radii=0.02))
        bones = [[points[p], points[k]] for k, p in enumerate(parents) if p >= 0]
        rec.log("motion/skeleton/bones", rr.LineStrips3D(bones, radii=0.008))
    rec.flush(timeout_sec=10.0)
    console.print(
        f"{args.clip} on {spec.character}: {frames} frames, the skeleton {SKELETON_BESIDE[1]:g} m to its left",
        highlight=False,
    )
    serve_until_stopped(args, rec, "the clip")
    return 0
