"""A character's generalized positions per frame written as a clip (workers/simulation/motion/clip.py
reads both back): DeepMimic's, for a character with a DeepMimic joint map (the inverse of the
reader's Z-up turn, (x, y, z) -> (x, z, -y), and hinge angles as they are), or the positions
themselves with the model's joint names, for any other."""

from __future__ import annotations

import json

import mujoco
import numpy as np

from workers.simulation.motion.character import Character
from workers.simulation.motion.clip import JOINTS


def _y_up(vector: np.ndarray) -> list[float]:
    x, y, z = vector
    return [float(x), float(z), float(-y)]


def _y_up_quat(quat: np.ndarray) -> list[float]:
    w, x, y, z = quat / np.linalg.norm(quat)
    return [float(w), float(x), float(z), float(-y)]


def deepmimic_text(character: Character, qpos: np.ndarray, fps: float, loop: bool) -> str:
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


KINDS = {
    int(mujoco.mjtJoint.mjJNT_FREE): "free",
    int(mujoco.mjtJoint.mjJNT_BALL): "ball",
    int(mujoco.mjtJoint.mjJNT_HINGE): "hinge",
}


def qpos_text(model: mujoco.MjModel, qpos: np.ndarray, fps: float, loop: bool) -> str:
    """The clip of generalized positions: the model's joints (free, ball and hinge joints only, in
    qpos order) and each frame's qpos, quaternions normalized."""
    joints = [[model.joint(j).name, KINDS[int(model.jnt_type[j])]] for j in range(model.njnt)]
    rows = qpos.copy()
    for j in range(model.njnt):
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            at = model.jnt_qposadr[j] + (3 if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE else 0)
            rows[:, at : at + 4] /= np.linalg.norm(rows[:, at : at + 4], axis=1, keepdims=True)
    document = {"Format": "qpos", "Loop": "wrap" if loop else "none", "FPS": fps, "Joints": joints}
    return json.dumps({**document, "Frames": rows.tolist()}) + "\n"
