"""Motion clips: parsed, checked, turned Z-up and sampled at any time.

A DeepMimic clip is JSON, `{"Loop": "wrap" | "none", "Frames": [[...], ...]}`. Each frame holds its
duration (dt), the root position, the root rotation (a quaternion, w first), then the joints in
DeepMimic's order: a quaternion for each ball joint, an angle for each hinge. DeepMimic is Y-up;
MuJoCo is Z-up, and (x, y, z) -> (x, -z, y) maps one onto the other (a rotation about x), so a
quaternion (w, x, y, z) becomes (w, x, -z, y) and a hinge angle about DeepMimic's z becomes one
about -y.

A clip of MuJoCo generalized positions, for a character without DeepMimic's skeleton, is JSON
`{"Format": "qpos", "Loop": ..., "FPS": F, "Joints": [[NAME, "free" | "ball" | "hinge"], ...],
"Frames": [[qpos], ...]}`: the model's joints in qpos order (the first the root's free joint),
each frame their positions, Z-up as MuJoCo's.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

# DeepMimic's joints in frame order, with their widths (4: a ball joint's quaternion, 1: a hinge).
JOINTS: tuple[tuple[str, int], ...] = (
    ("chest", 4),
    ("neck", 4),
    ("right_hip", 4),
    ("right_knee", 1),
    ("right_ankle", 4),
    ("right_shoulder", 4),
    ("right_elbow", 1),
    ("left_hip", 4),
    ("left_knee", 1),
    ("left_ankle", 4),
    ("left_shoulder", 4),
    ("left_elbow", 1),
)
FRAME_WIDTH = 1 + 3 + 4 + sum(width for _, width in JOINTS)

# The humanoid clips pybullet's data files carry (pybullet_data/data/motions/humanoid3d_<name>.txt).
NAMED = (
    "walk", "run", "jump", "spin", "spinkick", "backflip", "cartwheel", "crawl", "roll", "kick", "punch",
    "dance_a", "dance_b", "getup_faceup", "getup_facedown",
)  # fmt: skip

# DeepMimic's own clips are not all unit quaternions (kick's root reaches a norm of 0.58); like
# DeepMimic, a quaternion is normalized, and one this far from unit is refused as corrupt.
QUATERNION_NORMS = (0.5, 1.5)


class ClipError(ValueError):
    """A clip that cannot be used; the message names the source and the frame."""


BALLS = tuple(name for name, width in JOINTS if width == 4)
HINGES = tuple(name for name, width in JOINTS if width == 1)


@dataclass(frozen=True)
class Pose:
    """A clip's pose at one time, Z-up."""

    root_pos: np.ndarray  # (3,)
    quats: np.ndarray  # (1 + len(BALLS), 4): the root's rotation, then each ball joint's
    angles: np.ndarray  # (len(HINGES),)
    frame: int  # the frame it follows


@dataclass(frozen=True)
class Clip:
    source: str
    loop: bool
    joints: tuple[tuple[str, int], ...]  # (name, 4 for a ball joint or 1 for a hinge) in the frames' order
    generalized: bool  # a clip of a model's generalized positions (its joints its own), not DeepMimic's
    times: np.ndarray  # (frames,) the time of each frame, from 0
    root_pos: np.ndarray  # (frames, 3)
    quats: np.ndarray  # (frames, 1 + len(BALLS), 4), each in the hemisphere of the frame before
    angles: np.ndarray  # (frames, len(HINGES))
    theta: np.ndarray  # (frames - 1, 1 + len(BALLS)): the angle between consecutive quaternions (slerp's)

    @property
    def balls(self) -> tuple[str, ...]:
        """The joints whose rotations quats[:, 1:] hold, in order."""
        return tuple(name for name, width in self.joints if width == 4)

    @property
    def hinges(self) -> tuple[str, ...]:
        """The joints whose angles `angles` holds, in order."""
        return tuple(name for name, width in self.joints if width == 1)

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    @property
    def cycle_offset(self) -> np.ndarray:
        """How far the root moves over the ground in one cycle of a looping clip."""
        delta = self.root_pos[-1] - self.root_pos[0]
        return np.array([delta[0], delta[1], 0.0])

    def locate(self, t: float) -> tuple[int, float, int]:
        """(frame i, fraction between frames i and i + 1, completed cycles) at time t: a looping clip
        repeats, another holds its last frame."""
        cycles = 0
        if self.loop:
            cycles = math.floor(t / self.duration)
            t -= cycles * self.duration
        t = min(max(t, 0.0), self.duration)
        i = min(int(np.searchsorted(self.times, t, side="right")) - 1, len(self.times) - 2)
        return i, (t - self.times[i]) / (self.times[i + 1] - self.times[i]), cycles

    def pose(self, t: float) -> Pose:
        """The pose at time t, interpolated between frames (slerp for rotations); each cycle of a
        looping clip moves the root on by the cycle offset, as in DeepMimic."""
        i, a, cycles = self.locate(t)
        root_pos = (1 - a) * self.root_pos[i] + a * self.root_pos[i + 1] + cycles * self.cycle_offset
        theta = self.theta[i]
        near = theta <= 1e-9  # equal rotations: linear weights are exact
        sin = np.where(near, 1.0, np.sin(theta))
        wa = np.where(near, 1 - a, np.sin((1 - a) * theta) / sin)
        wb = np.where(near, a, np.sin(a * theta) / sin)
        quats = wa[:, None] * self.quats[i] + wb[:, None] * self.quats[i + 1]
        return Pose(root_pos, quats, (1 - a) * self.angles[i] + a * self.angles[i + 1], i)


def z_up(vectors: np.ndarray) -> np.ndarray:
    x, y, z = np.moveaxis(vectors, -1, 0)
    return np.stack([x, -z, y], axis=-1)


def z_up_quat(quats: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(quats, -1, 0)
    return np.stack([w, x, -z, y], axis=-1)


def parse(text: str, source: str) -> Clip:
    """A clip from its JSON (DeepMimic's, or generalized positions); raises ClipError naming
    `source` and the frame at fault."""
    try:
        document = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ClipError(f"{source}: not a clip (JSON): {exc}") from None
    if not isinstance(document, dict) or not isinstance(document.get("Frames"), list):
        raise ClipError(f"{source}: not a clip: expected a JSON object with a 'Frames' list")
    loop = document.get("Loop", "none")
    if loop not in ("wrap", "none"):
        raise ClipError(f"{source}: Loop must be 'wrap' or 'none', got {loop!r}")
    frames = document["Frames"]
    if len(frames) < 2:
        raise ClipError(f"{source}: a clip needs at least 2 frames, got {len(frames)}")
    if document.get("Format", "deepmimic") == "qpos":
        return _qpos_clip(document, frames, loop == "wrap", source)
    if document.get("Format", "deepmimic") != "deepmimic":
        raise ClipError(f"{source}: Format must be 'deepmimic' (the default) or 'qpos', got {document['Format']!r}")
    data = _numbers(frames, FRAME_WIDTH, source)
    for i, frame in enumerate(data[:-1]):  # the last frame's dt ends the clip: DeepMimic writes 0
        if frame[0] <= 0:
            raise ClipError(f"{source}: frame {i}: dt must be positive, got {frame[0]}")
    columns = {"root": (4, 4)}
    at = 8
    for name, width in JOINTS:
        columns[name] = (at, width)
        at += width
    quats = {name: z_up_quat(_unit(data[:, a : a + 4], name, source)) for name, (a, w) in columns.items() if w == 4}
    times = np.concatenate([[0.0], np.cumsum(data[:-1, 0])])
    angles = np.stack([data[:, columns[name][0]] for name in HINGES], axis=1)
    stacked = np.stack([quats[name] for name in ("root", *BALLS)], axis=1)
    return _clip(source, loop == "wrap", JOINTS, False, times, z_up(data[:, 1:4]), stacked, angles)


def _numbers(frames: list, width: int, source: str) -> np.ndarray:
    for i, frame in enumerate(frames):
        if not isinstance(frame, list) or len(frame) != width:
            got = len(frame) if isinstance(frame, list) else type(frame).__name__
            raise ClipError(f"{source}: frame {i}: expected {width} numbers, got {got}")
        if not all(type(v) in (int, float) and math.isfinite(v) for v in frame):
            raise ClipError(f"{source}: frame {i}: every entry must be a finite number")
    return np.array(frames, dtype=np.float64)


def _unit(q: np.ndarray, name: str, source: str) -> np.ndarray:
    norms = np.linalg.norm(q, axis=1)
    low, high = QUATERNION_NORMS
    bad = np.flatnonzero((norms < low) | (norms > high))
    if bad.size:
        i = int(bad[0])
        raise ClipError(
            f"{source}: frame {i}: the {name} quaternion has norm {norms[i]:.3g}, expected 1 "
            f"(within {low} to {high}, which is normalized)"
        )
    return q / norms[:, None]


WIDTH_OF = {"free": 7, "ball": 4, "hinge": 1}


def _qpos_clip(document: dict, frames: list, loop: bool, source: str) -> Clip:
    fps, joints = document.get("FPS"), document.get("Joints")
    if not isinstance(fps, (int, float)) or isinstance(fps, bool) or not 0 < fps <= 10_000:
        raise ClipError(f"{source}: FPS must be a number above 0 and at most 10,000, got {fps!r}")
    if not isinstance(joints, list) or not all(
        isinstance(j, list) and len(j) == 2 and isinstance(j[0], str) and j[1] in WIDTH_OF for j in joints
    ):
        raise ClipError(f"{source}: Joints must list [NAME, 'free' | 'ball' | 'hinge'] for each joint in qpos order")
    if not joints or joints[0][1] != "free" or any(kind == "free" for _, kind in joints[1:]):
        raise ClipError(f"{source}: Joints: the first, and only the first, must be the root's free joint")
    names = [name for name, _ in joints]
    if len(set(names)) != len(names):
        raise ClipError(f"{source}: Joints: a joint is named twice")
    data = _numbers(frames, sum(WIDTH_OF[kind] for _, kind in joints), source)
    at, quats, angles = 7, [_unit(data[:, 3:7], names[0], source)], []
    for name, kind in joints[1:]:
        if kind == "ball":
            quats.append(_unit(data[:, at : at + 4], name, source))
        else:
            angles.append(data[:, at])
        at += WIDTH_OF[kind]
    times = np.arange(len(data)) / float(fps)
    angle_rows = np.stack(angles, axis=1) if angles else np.zeros((len(data), 0))
    widths = tuple((name, WIDTH_OF[kind]) for name, kind in joints[1:])
    return _clip(source, loop, widths, True, times, data[:, 0:3], np.stack(quats, axis=1), angle_rows)


def _clip(
    source: str,
    loop: bool,
    joints: tuple[tuple[str, int], ...],
    generalized: bool,
    times: np.ndarray,
    root_pos: np.ndarray,
    quats: np.ndarray,
    angles: np.ndarray,
) -> Clip:
    for i in range(1, len(quats)):  # q and -q are one rotation: keep neighbours on one side
        flip = np.einsum("jk,jk->j", quats[i - 1], quats[i]) < 0
        quats[i, flip] *= -1
    theta = np.arccos(np.minimum(np.einsum("fjk,fjk->fj", quats[:-1], quats[1:]), 1.0))
    return Clip(source, loop, joints, generalized, times, root_pos, quats, angles, theta)
