"""A MuJoCo model drawn in Rerun: an entity per body, its geoms under it at their local poses.

Geoms are logged once, static. A recorded motion moves the bodies: per frame, each body's world
pose (MuJoCo's xpos and xquat) as a Transform3D, sent in one columnar call per body.
MuJoCo writes quaternions w x y z, Rerun x y z w; Rerun's capsules run from their origin along +z,
MuJoCo's are centred.
"""

from __future__ import annotations

import re

import mujoco
import numpy as np
import rerun as rr

PLANE_HALF_EXTENT = 10.0  # metres drawn of an infinite plane (size 0)
_G = mujoco.mjtGeom


def body_paths(model: mujoco.MjModel, root: str) -> list[str]:
    return [f"{root}/{_name(model.body(b).name, f'body{b}')}" for b in range(model.nbody)]


def log_geometry(rec: rr.RecordingStream, root: str, model: mujoco.MjModel) -> int:
    """Every geom of `model` under its body's entity; returns how many were drawn (all but
    height fields)."""
    bodies = body_paths(model, root)
    drawn = 0
    for g in range(model.ngeom):
        shape = _shape(model, g)
        if shape is None:
            continue
        path = f"{bodies[model.geom_bodyid[g]]}/{_name(model.geom(g).name, f'geom{g}')}"
        pose = rr.Transform3D(translation=model.geom_pos[g], quaternion=rr.Quaternion(xyzw=_xyzw(model.geom_quat[g])))
        rec.log(path, pose, shape, static=True)
        drawn += 1
    return drawn


def log_motion(
    rec: rr.RecordingStream, root: str, model: mujoco.MjModel, times: np.ndarray, xpos: np.ndarray, xquat: np.ndarray
) -> None:
    """Body poses per frame on the `motion` timeline (seconds); the world body never moves."""
    index = [rr.TimeColumn("motion", duration=times)]
    for b, path in enumerate(body_paths(model, root)):
        if b == 0:
            continue
        columns = rr.Transform3D.columns(translation=xpos[:, b], quaternion=_xyzw(xquat[:, b]))
        rec.send_columns(path, indexes=index, columns=columns)


def _shape(model: mujoco.MjModel, g: int):
    size, kind = model.geom_size[g], model.geom_type[g]
    color = (np.clip(model.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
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
