"""A MuJoCo model drawn in Rerun: an entity per body, its geoms under it at their local poses.

Geoms are logged once, static. A recorded motion moves the bodies: per frame, each body's world
pose (MuJoCo's xpos and xquat) as a Transform3D, sent in one columnar call per body, on the
`clip_time` timeline (seconds: the task's clock, which on a tracking task is the clip's time). A
tracking task's reference (the ghost) is the same model drawn translucent, without the world's
geoms, under <root>/ghost beside the character.
MuJoCo writes quaternions w x y z, Rerun x y z w; Rerun's capsules run from their origin along +z,
MuJoCo's are centred.
"""

from __future__ import annotations

import re

import mujoco
import numpy as np
import rerun as rr

from workers.contract.kinds import Recorded
from workers.contract.motion import ERROR_UNITS, TRACKING_ERRORS

TIMELINE = "clip_time"
PLANE_HALF_EXTENT = 10.0  # metres drawn of an infinite plane (size 0)
_G = mujoco.mjtGeom


def body_paths(model: mujoco.MjModel, root: str) -> list[str]:
    return [f"{root}/{_name(model.body(b).name, f'body{b}')}" for b in range(model.nbody)]


GHOST_RGBA = (120, 190, 255, 90)  # the reference character: pale blue, translucent
GHOST_OFFSET_M = 1.0  # beside its character, along +y
ERROR_NAMES = tuple(f"{name} ({unit})" for name, unit in ERROR_UNITS.items())  # TRACKING_ERRORS' order


def log_geometry(rec: rr.RecordingStream, root: str, model: mujoco.MjModel, ghost: bool = False) -> int:
    """Every geom of `model` under its body's entity; returns how many were drawn (all but
    height fields). A ghost (a clip's reference pose) has the bodies only, in GHOST_RGBA."""
    bodies = body_paths(model, root)
    drawn = 0
    for g in range(model.ngeom):
        if ghost and model.geom_bodyid[g] == 0:
            continue
        shape = _shape(model, g, GHOST_RGBA if ghost else None)
        if shape is None:
            continue
        path = f"{bodies[model.geom_bodyid[g]]}/{_name(model.geom(g).name, f'geom{g}')}"
        pose = rr.Transform3D(translation=model.geom_pos[g], quaternion=rr.Quaternion(xyzw=_xyzw(model.geom_quat[g])))
        rec.log(path, pose, shape, static=True)
        drawn += 1
    return drawn


def log_motion(
    rec: rr.RecordingStream,
    root: str,
    model: mujoco.MjModel,
    times: np.ndarray,
    xpos: np.ndarray,
    xquat: np.ndarray,
    iteration: int | None = None,
) -> None:
    """Body poses per frame at `times` on the TIMELINE (seconds), and where given at `iteration` on
    the `iteration` timeline; the world body never moves."""
    index = _index(times, iteration)
    for b, path in enumerate(body_paths(model, root)):
        if b == 0:
            continue
        columns = rr.Transform3D.columns(translation=xpos[:, b], quaternion=_xyzw(xquat[:, b]))
        rec.send_columns(path, indexes=index, columns=columns)


def _shape(model: mujoco.MjModel, g: int, rgba: tuple[int, ...] | None):
    size, kind = model.geom_size[g], model.geom_type[g]
    color = np.array(rgba, dtype=np.uint8) if rgba else (np.clip(model.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
    if kind == _G.mjGEOM_PLANE:
        half = [s if s > 0 else PLANE_HALF_EXTENT for s in size[:2]]
        return rr.Boxes3D(half_sizes=[[*half, 0.001]], colors=[color], fill_mode="solid")
    if kind == _G.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color], fill_mode="solid")
    if kind == _G.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=[color], fill_mode="solid")
    if kind == _G.mjGEOM_CAPSULE:
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=[color])
    if kind == _G.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color], fill_mode="solid")
    if kind == _G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode="solid")
    if kind == _G.mjGEOM_MESH:
        mesh = model.geom_dataid[g]
        first, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        faces = model.mesh_face[model.mesh_faceadr[mesh] : model.mesh_faceadr[mesh] + model.mesh_facenum[mesh]]
        return rr.Mesh3D(
            vertex_positions=model.mesh_vert[first : first + count], triangle_indices=faces, albedo_factor=color
        )
    return None  # height fields (no gymnasium MuJoCo task has one)


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.asarray(wxyz)[..., [1, 2, 3, 0]]


def _name(name: str, fallback: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "_", name) or fallback


def log_scene(rec: rr.RecordingStream, root: str, model: mujoco.MjModel, tracking: bool) -> None:
    """The model's geometry under `root`, and on a tracking task its ghost's beside it."""
    log_geometry(rec, root, model)
    if tracking:
        rec.log(f"{root}/ghost", rr.Transform3D(translation=[0.0, GHOST_OFFSET_M, 0.0]), static=True)
        log_geometry(rec, f"{root}/ghost", model, ghost=True)


def frame_times(motion: Recorded) -> np.ndarray:
    """Each frame's place on the TIMELINE: the task's clock from the recording's start, on the grid
    of control steps (the start rounded to the nearest step: at most half a step off), so that the
    frames of recordings that start anywhere in a clip fall on the same instants, and at each the
    latest recording shows rather than two alternating frame by frame."""
    first = round(motion.start_time / motion.frame_dt)
    return (first + np.arange(len(motion.xpos))) * motion.frame_dt


def log_recorded(
    rec: rr.RecordingStream, root: str, model: mujoco.MjModel, motion: Recorded, errors: str, iteration: int | None
) -> None:
    """A recorded episode at its `frame_times` (and `iteration`, where given): the character's
    bodies, and where there is one the ghost's, and the tracking errors per frame under `errors` (an
    entity per recording, so that a plot does not join one recording's errors to another's)."""
    times = frame_times(motion)
    log_motion(rec, root, model, times, motion.xpos, motion.xquat, iteration)
    if len(motion.ghost_xpos):
        log_motion(rec, f"{root}/ghost", model, times, motion.ghost_xpos, motion.ghost_xquat, iteration)
        rec.log(errors, rr.SeriesLines(names=list(ERROR_NAMES)), static=True)
        per_frame = rr.Scalars.columns(scalars=motion.tracking[:, : len(TRACKING_ERRORS)])
        rec.send_columns(errors, indexes=_index(times, iteration), columns=per_frame)


def _index(times: np.ndarray, iteration: int | None) -> list:
    index = [rr.TimeColumn(TIMELINE, duration=times)]
    if iteration is not None:
        index.append(rr.TimeColumn("iteration", sequence=np.full(len(times), iteration)))
    return index
