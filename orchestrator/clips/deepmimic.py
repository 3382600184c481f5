"""A character's generalized positions per frame written as a DeepMimic clip, for a character with
a DeepMimic joint map (workers/simulation/motion/clip.py reads it back: the inverse of its Z-up
turn, (x, y, z) -> (x, z, -y), and hinge angles as they are)."""

from __future__ import annotations

import json

import numpy as np

from workers.simulation.motion.character import Character
from workers.simulation.motion.clip import JOINTS


def _y_up(vector: np.ndarray) -> list[float]:
    x, y, z = vector
    return [float(x), float(z), float(-y)]


def _y_up_quat(quat: np.ndarray) -> list[float]:
    w, x, y, z = quat / np.linalg.norm(quat)
    return [float(w), float(x), float(z), float(-y)]


def clip_text(character: Character, qpos: np.ndarray, fps: float, loop: bool) -> str:
    """DeepMimic's JSON for `qpos` (frames, nq); a DeepMimic joint the character does not play
    stays at rest."""
    rows = []
    for f, q in enumerate(qpos):
        row = [0.0 if f == len(qpos) - 1 else 1.0 / fps, *_y_up(q[0:3]), *_y_up_quat(q[3:7])]
        for name, width in JOINTS:
            at = character.qpos_adr.get(name)
            if width == 4:
                row += [1.0, 0.0, 0.0, 0.0] if at is None else _y_up_quat(q[at : at + 4])
            else:
                row.append(0.0 if at is None else float(q[at]))
        rows.append(row)
    return json.dumps({"Loop": "wrap" if loop else "none", "Frames": rows}) + "\n"
