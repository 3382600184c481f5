"""BVH motion capture: parsed with every error naming the file and line, and its forward kinematics.

A BVH file is a HIERARCHY of joints (each an OFFSET from its parent, and CHANNELS: positions and
rotations in any order, on any joint), then MOTION: `Frames:`, `Frame Time:` and a line of channel
values per frame. A joint's rotation is the product of its rotation channels' in the order listed
(intrinsic Euler angles, degrees); a joint with position channels is placed by them instead of its
OFFSET. Units and the up axis are the file's own: the importer scales and turns the result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

POSITIONS = ("Xposition", "Yposition", "Zposition")
ROTATIONS = ("Xrotation", "Yrotation", "Zrotation")
CHANNELS = POSITIONS + ROTATIONS
MAX_FRAMES = 1_000_000


class BvhError(ValueError):
    """A BVH file that cannot be read; the message names the file and the line."""


@dataclass(frozen=True)
class Joint:
    name: str
    parent: int  # index into Bvh.joints, -1 for the root
    offset: np.ndarray  # (3,) from the parent's origin, in the parent's frame
    channels: tuple[str, ...]
    end_site: np.ndarray | None  # (3,) an End Site's offset, where the joint has one


@dataclass(frozen=True)
class Bvh:
    source: str
    joints: tuple[Joint, ...]  # parents before their children
    frame_time: float  # seconds
    motion: np.ndarray  # (frames, channels of all joints in order)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time


class _Lines:
    """The file's non-empty lines as (line number, tokens)."""

    def __init__(self, text: str, source: str):
        self.source = source
        self.rows = [(n, line.split()) for n, line in enumerate(text.splitlines(), start=1) if line.strip()]
        self.at = 0

    def fail(self, message: str, line: int | None = None) -> BvhError:
        if line is None:
            line = self.rows[min(self.at, len(self.rows) - 1)][0] if self.rows else 1
        return BvhError(f"{self.source}:{line}: {message}")

    def next(self, what: str) -> tuple[int, list[str]]:
        if self.at >= len(self.rows):
            last = self.rows[-1][0] if self.rows else 1
            raise BvhError(f"{self.source}:{last}: the file ends where {what} was expected")
        row = self.rows[self.at]
        self.at += 1
        return row

    def numbers(self, tokens: list[str], line: int, count: int, what: str) -> np.ndarray:
        if len(tokens) != count:
            raise self.fail(f"{what}: expected {count} numbers, got {len(tokens)}", line)
        try:
            values = np.array([float(t) for t in tokens])
        except ValueError:
            bad = next(t for t in tokens if not _is_float(t))
            raise self.fail(f"{what}: {bad!r} is not a number", line) from None
        if not np.isfinite(values).all():
            raise self.fail(f"{what}: every value must be finite", line)
        return values


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def parse(text: str, source: str) -> Bvh:
    """A BVH file's skeleton and motion; raises BvhError naming `source` and the line at fault."""
    lines = _Lines(text, source)
    line, tokens = lines.next("HIERARCHY")
    if tokens != ["HIERARCHY"]:
        raise lines.fail(f"expected HIERARCHY, got {' '.join(tokens)[:40]!r}", line)
    line, tokens = lines.next("ROOT")
    if len(tokens) != 2 or tokens[0] != "ROOT":
        raise lines.fail("expected ROOT and the root joint's name", line)
    joints: list[Joint] = []
    _joint(lines, tokens[1], -1, joints, line)
    line, tokens = lines.next("MOTION")
    if tokens != ["MOTION"]:
        word = "a second ROOT (one skeleton per file)" if tokens[:1] == ["ROOT"] else " ".join(tokens)[:40]
        raise lines.fail(f"expected MOTION after the hierarchy, got {word!r}", line)
    line, tokens = lines.next("Frames:")
    if len(tokens) != 2 or tokens[0] != "Frames:" or not tokens[1].isdigit():
        raise lines.fail("expected 'Frames: N'", line)
    frames = int(tokens[1])
    if not 1 <= frames <= MAX_FRAMES:
        raise lines.fail(f"Frames: expected 1 to {MAX_FRAMES:,}, got {frames}", line)
    line, tokens = lines.next("Frame Time:")
    if tokens[:2] != ["Frame", "Time:"]:
        raise lines.fail("expected 'Frame Time: SECONDS'", line)
    [frame_time] = lines.numbers(tokens[2:], line, 1, "Frame Time")
    if frame_time <= 0:
        raise lines.fail(f"Frame Time: must be positive, got {frame_time}", line)
    width = sum(len(j.channels) for j in joints)
    rows = lines.rows[lines.at :]
    if len(rows) != frames:
        where = rows[frames][0] if len(rows) > frames else (rows[-1][0] if rows else line)
        raise lines.fail(f"Frames: says {frames}, the file has {len(rows)} frame lines", where)
    motion = np.empty((frames, width))
    for i, (n, values) in enumerate(rows):
        motion[i] = lines.numbers(values, n, width, f"frame {i}")
    return Bvh(source, tuple(joints), float(frame_time), motion)


def _joint(lines: _Lines, name: str, parent: int, joints: list[Joint], line: int) -> None:
    if any(j.name == name for j in joints):
        raise lines.fail(f"joint {name!r} is defined twice", line)
    _expect(lines, "{", name)
    n, tokens = lines.next(f"{name}'s OFFSET")
    if tokens[:1] != ["OFFSET"]:
        raise lines.fail(f"{name}: expected OFFSET x y z", n)
    offset = lines.numbers(tokens[1:], n, 3, f"{name}'s OFFSET")
    n, tokens = lines.next(f"{name}'s CHANNELS")
    if tokens[:1] != ["CHANNELS"] or len(tokens) < 2 or not tokens[1].isdigit():
        raise lines.fail(f"{name}: expected CHANNELS N and N channel names", n)
    channels = tuple(tokens[2:])
    if len(channels) != int(tokens[1]):
        raise lines.fail(f"{name}: CHANNELS {tokens[1]} lists {len(channels)} names", n)
    for channel in channels:
        if channel not in CHANNELS:
            raise lines.fail(f"{name}: unknown channel {channel!r}; expected one of {', '.join(CHANNELS)}", n)
    if len(set(channels)) != len(channels):
        raise lines.fail(f"{name}: a channel is listed twice", n)
    index = len(joints)
    joints.append(Joint(name, parent, offset, channels, None))
    while True:
        n, tokens = lines.next(f"a JOINT, End Site or '}}' in {name}")
        if tokens == ["}"]:
            return
        if tokens[:1] == ["JOINT"] and len(tokens) == 2:
            _joint(lines, tokens[1], index, joints, n)
        elif tokens == ["End", "Site"]:
            _expect(lines, "{", f"{name}'s End Site")
            n, tokens = lines.next("the End Site's OFFSET")
            if tokens[:1] != ["OFFSET"]:
                raise lines.fail(f"{name}'s End Site: expected OFFSET x y z", n)
            end = lines.numbers(tokens[1:], n, 3, f"{name}'s End Site OFFSET")
            _expect(lines, "}", f"{name}'s End Site")
            joints[index] = Joint(name, parent, offset, channels, end)
        else:
            raise lines.fail(f"in {name}: expected JOINT NAME, End Site or '}}', got {' '.join(tokens)[:40]!r}", n)


def _expect(lines: _Lines, token: str, what: str) -> None:
    n, tokens = lines.next(f"{token!r} opening {what}")
    if tokens != [token]:
        raise lines.fail(f"{what}: expected {token!r}, got {' '.join(tokens)[:40]!r}", n)


def _axis_rotations(axis: int, degrees: np.ndarray) -> np.ndarray:
    """(frames, 3, 3) rotations about x, y or z."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((len(a), 3, 3))
    i, j = (axis + 1) % 3, (axis + 2) % 3  # cyclic: x -> (y, z), y -> (z, x), z -> (x, y)
    out[:, axis, axis] = 1.0
    out[:, i, i], out[:, j, j] = c, c
    out[:, i, j], out[:, j, i] = -s, s
    return out


def forward_kinematics(bvh: Bvh) -> tuple[np.ndarray, np.ndarray]:
    """Every frame's joint positions (frames, joints, 3) and rotations (frames, joints, 3, 3) in
    the file's units and axes."""
    frames, count = len(bvh.motion), len(bvh.joints)
    positions, rotations = np.empty((frames, count, 3)), np.empty((frames, count, 3, 3))
    column = 0
    for k, joint in enumerate(bvh.joints):
        local = np.broadcast_to(np.eye(3), (frames, 3, 3)).copy()
        translation = np.broadcast_to(joint.offset, (frames, 3)).copy()
        for channel in joint.channels:
            values = bvh.motion[:, column]
            column += 1
            if channel in POSITIONS:
                translation[:, POSITIONS.index(channel)] = values
            else:
                local = local @ _axis_rotations(ROTATIONS.index(channel), values)
        if joint.parent < 0:
            positions[:, k], rotations[:, k] = translation, local
        else:
            parent = rotations[:, joint.parent]
            positions[:, k] = positions[:, joint.parent] + np.einsum("fij,fj->fi", parent, translation)
            rotations[:, k] = parent @ local
    return positions, rotations
