"""Retargeting a BVH skeleton's motion onto a MuJoCo character by inverse kinematics (GMR's recipe).

1. The skeleton's forward kinematics, turned Z-up (its up axis: from its feet to its root at rest)
   and about the vertical so that its rest pose faces as the character's does (the line from its
   right foot to its left onto the character's).
2. Targets: the hips' and the feet's paths (the feet: the lowest two mapped bodies at rest; the
   hips: the bodies below the root on their way) scaled by `scale` (auto: the character's leg
   length over the skeleton's, hip to ankle along the bones, so metres, centimetres and legs apart
   at rest import alike), so that the feet stand where the skeleton's do. The root sits on the
   hips as the character's does, turning with the skeleton's root. The children of a body with an
   orientation weight (pelvis, torso in the built-in maps: upright in every rest pose) sit where
   the character's own sit on it, turning with its joint; every other mapped body sits at its
   character's own distance from its mapped parent, in the direction the skeleton gives
   (skeletons' proportions differ: GAMES-105's shoulders sit 8 cm lower on its spine than the
   humanoid's, CMU's Hips 10 cm above its hip joints). A body with an orientation weight follows
   its joint's turn from the skeleton's rest pose.
3. Each frame's differential IK (mink: a frame task per mapped body, a small posture task for the
   turns no target fixes, a velocity limit of 3 pi rad/s), warm-started from the frame before.
4. The character lowered or raised so that in every contact frame (its lowest foot within
   GROUND_BAND of the clip's lowest) the lowest foot touches the ground, the lift linear across the
   frames between (a run's flights). Sliding is measured in the skeleton's stances (`_stances`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mink
import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from orchestrator.clips.bvh import Bvh, forward_kinematics
from orchestrator.clips.maps import BodyMap
from orchestrator.errors import UserError
from workers.simulation.motion.character import low_points

IK_ITERATIONS = 10  # at most, per frame (GMR's)
IK_TOLERANCE = 1e-3  # m: stop when an iteration improves the squared error by less than its square
MAX_JOINT_SPEED = 3 * np.pi  # rad/s
GROUND_BAND = 0.03  # m: a frame whose lowest foot is this close to the clip's lowest is in contact
CONTACT = 0.01  # m: a foot whose lowest point is this close to the ground touches it (for sliding)
STANCE_BAND = 0.03  # m: a skeleton's foot whose lowest point is this close to its lowest may be in stance
STANCE_SPEED = 0.5  # m/s over the ground: ... and is, when that point moves slower than this


@dataclass(frozen=True)
class Quality:
    """How closely the character follows the skeleton, and how its feet meet the ground."""

    bodies: tuple[str, ...]
    mean_error: np.ndarray  # (bodies,) m, per mapped body, between its origin and its target
    max_error: np.ndarray  # (bodies,) m
    penetration: float  # m, the deepest any foot goes below the floor
    sliding: float  # m per frame, the most a foot in contact moves over the ground in one frame
    source_sliding: float  # the same of the skeleton's own feet on the same floor: what the clip brings
    frames: int
    seconds: float  # the IK's wall time


@dataclass(frozen=True)
class Retargeted:
    qpos: np.ndarray  # (frames, nq)
    fps: float
    skeleton: np.ndarray  # (frames, joints, 3) the skeleton, turned, scaled and lifted as the character
    quality: Quality


def _resampled(positions: np.ndarray, rotations: np.ndarray, fps: float, to: float) -> tuple[np.ndarray, np.ndarray]:
    frames = len(positions)
    times = np.arange(frames) / fps
    new = np.arange(0.0, times[-1] + 1e-9, 1.0 / to)
    i = np.minimum(np.searchsorted(times, new, side="right") - 1, frames - 2)
    a = ((new - times[i]) * fps)[:, None, None]
    moved = (1 - a) * positions[i] + a * positions[i + 1]
    turned = np.stack(
        [Slerp(times, Rotation.from_matrix(rotations[:, k]))(new).as_matrix() for k in range(rotations.shape[1])],
        axis=1,
    )
    return moved, turned


def _up_turn(up: np.ndarray) -> np.ndarray:
    """The rotation taking the axis nearest `up` to +z (Y-up's: (x, y, z) -> (x, -z, y))."""
    axis = np.zeros(3)
    k = int(np.argmax(np.abs(up)))
    axis[k] = np.sign(up[k])
    if axis[2] < 0:
        return np.diag([1.0, -1.0, -1.0])
    turn, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [axis])
    return turn.as_matrix()


def _body_ids(model: mujoco.MjModel, bodies: list[str]) -> list[int]:
    ids = []
    for body in bodies:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            names = [model.body(i).name for i in range(1, model.nbody)]
            raise UserError(f"map: bodies: the character has no body {body!r}; its bodies: {', '.join(names)}")
        ids.append(bid)
    return ids


def _mapped_parents(model: mujoco.MjModel, ids: list[int]) -> list[int]:
    """For each mapped body, the index (in `ids`) of its nearest mapped ancestor (-1: none)."""
    out = []
    for bid in ids:
        parent = int(model.body_parentid[bid])
        while parent > 0 and parent not in ids:
            parent = int(model.body_parentid[parent])
        out.append(ids.index(parent) if parent in ids else -1)
    return out


def _leg_ratio(
    bvh: Bvh,
    rest_pos: np.ndarray,
    char_pos: np.ndarray,
    parents: list[int],
    at: list[int],
    feet: tuple[int, int],
    hips: list[int],
) -> float:
    """The character's leg length over the skeleton's: hip to ankle along the bones, the same in any
    rest pose (CMU's has its legs apart); where the map has no hips, the root's height above the
    feet at rest."""
    if all(hip != foot for foot, hip in zip(feet, hips)):
        skeleton_parents = [j.parent for j in bvh.joints]
        theirs = sum(_chain_length(rest_pos, skeleton_parents, at[foot], at[hip]) for foot, hip in zip(feet, hips))
        return sum(_chain_length(char_pos, parents, foot, hip) for foot, hip in zip(feet, hips)) / theirs
    a, b = feet
    leg = rest_pos[at[0]] - (rest_pos[at[a]] + rest_pos[at[b]]) / 2
    return float((char_pos[0, 2] - (char_pos[a, 2] + char_pos[b, 2]) / 2) / np.linalg.norm(leg))


def _below_root(parents: list[int], k: int) -> int:
    """The mapped body on the path from the root to body `k` that is the root's child (k itself
    when k's parent is the root)."""
    while parents[k] > 0:
        k = parents[k]
    return k


def _chain_length(positions: np.ndarray, parents: list[int], k: int, top: int) -> float:
    """The length from point `k` up to its ancestor `top`, link by link (`parents`: each point's
    parent; the character's mapped bodies or the skeleton's joints)."""
    length = 0.0
    while k != top:
        length += float(np.linalg.norm(positions[k] - positions[parents[k]]))
        k = parents[k]
    return length


def _descends(parents: list[int], joint: int, ancestor: int) -> bool:
    while joint >= 0:
        joint = parents[joint]
        if joint == ancestor:
            return True
    return False


def _mapped(bvh: Bvh, model: mujoco.MjModel, body_map: BodyMap) -> tuple[list[str], list[int], list[int], list[int]]:
    """The mapped bodies, parents before children (the root first), their ids, the index of each
    one's nearest mapped ancestor, and their joints' indices in the skeleton; raises UserError."""
    bodies = list(body_map.bodies)
    joints = [body_map.bodies[b] for b in bodies]
    index = {name: k for k, name in enumerate(bvh.names)}
    missing = [j for j in joints if j not in index]
    if missing:
        raise UserError(f"map: the BVH has no joint {missing[0]!r}; its joints: {', '.join(bvh.names)}")
    ids = _body_ids(model, bodies)
    root = int(model.jnt_bodyid[0])
    if root not in ids:
        raise UserError(f"map: bodies: the character's root body {model.body(root).name!r} must be mapped")
    order = sorted(range(len(ids)), key=lambda k: ids[k])  # parents before children, the root first
    bodies, joints, ids = [bodies[k] for k in order], [joints[k] for k in order], [ids[k] for k in order]
    return bodies, ids, _mapped_parents(model, ids), [index[j] for j in joints]


def retarget(
    bvh: Bvh,
    model: mujoco.MjModel,
    body_map: BodyMap,
    feet: np.ndarray,
    scale: float | None,
    frames: slice,
    fps: float | None,
) -> Retargeted:
    """`bvh`'s frames `frames` on `model` (its first joint a free joint; `feet` the ids of the
    bodies that touch the ground) at `fps` (None: the file's); raises UserError."""
    bodies, ids, parents, at = _mapped(bvh, model, body_map)

    rest = Bvh(bvh.source, bvh.joints, bvh.frame_time, np.zeros((1, bvh.motion.shape[1])))
    rest_pos, rest_rot = (a[0] for a in forward_kinematics(rest))
    positions, rotations = forward_kinematics(bvh)
    positions, rotations = positions[frames], rotations[frames]
    if len(positions) < 2:
        raise UserError(f"--frames: {len(positions)} of the {len(bvh.motion)} frames selected; at least 2 are needed")
    if fps is not None:
        positions, rotations = _resampled(positions, rotations, bvh.fps, fps)

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    char_pos, char_rot = data.xpos[ids].copy(), data.xmat[ids].reshape(-1, 3, 3).copy()
    a, b = np.argsort(char_pos[:, 2])[:2]  # the lowest two mapped bodies at rest: the feet's
    leg = rest_pos[at[0]] - (rest_pos[at[a]] + rest_pos[at[b]]) / 2  # the skeleton's, root above feet
    if np.linalg.norm(leg) < 1e-9:
        raise UserError(f"{bvh.source}: at rest the skeleton's root is where its feet are: no leg to scale by")
    up = _up_turn(leg)
    hips = [_below_root(parents, foot) for foot in (a, b)]  # the thighs' bodies, where the map has them
    legs = [foot for foot, hip in zip((a, b), hips) if hip != foot]
    factor = scale if scale is not None else _leg_ratio(bvh, rest_pos, char_pos, parents, at, (a, b), hips)
    theirs, ours = up @ (rest_pos[at[b]] - rest_pos[at[a]]), char_pos[b] - char_pos[a]
    yaw = np.arctan2(ours[1], ours[0]) - np.arctan2(theirs[1], theirs[0])
    world = Rotation.from_rotvec([0.0, 0.0, yaw]).as_matrix() @ up
    positions = np.einsum("ij,fkj->fki", world, positions)
    rotations = world @ rotations
    rest_rot = world @ rest_rot

    targets = _targets(positions, rotations, rest_rot, char_pos, factor, at, parents, bodies, body_map, hips, legs)
    rate = fps or bvh.fps
    clouds = {k: factor * _foot_cloud(bvh, positions, rotations, at[k]) for k in (a, b)}
    stances = {ids[k]: _stances(clouds[k], rate) for k in (a, b)}
    for k in (a, b):  # planted where the skeleton plants them
        targets[:, k] = factor * positions[:, at[k]]
    orientations = rotations[:, at] @ np.swapaxes(rest_rot[at], 1, 2) @ char_rot

    start = time.perf_counter()
    try:
        qpos = _solve(model, bodies, ids, body_map, targets, orientations, rate)
    except mink.MinkError as exc:
        raise UserError(f"{bvh.source}: the inverse kinematics failed: {exc}") from None
    if not np.isfinite(qpos).all():
        raise UserError(f"{bvh.source}: the inverse kinematics diverged (non-finite positions)")
    seconds = time.perf_counter() - start
    achieved = np.empty_like(targets)
    for f, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        achieved[f] = data.xpos[ids]
    errors = np.linalg.norm(achieved - targets, axis=2)
    every = np.ones(len(qpos), dtype=bool)  # a foot the map does not follow: its every frame may be a stance
    lift, penetration, sliding = _grounded(model, qpos, feet, [stances.get(int(foot), every) for foot in feet])
    qpos[:, 2] += lift
    source = max(float(_slides(clouds[k], lift, stances[ids[k]]).max(initial=0.0)) for k in (a, b))
    quality = Quality(
        tuple(bodies), errors.mean(axis=0), errors.max(axis=0), penetration, sliding, source, len(qpos), seconds
    )
    skeleton = factor * positions
    skeleton[..., 2] += lift[:, None]
    return Retargeted(qpos, fps or bvh.fps, skeleton, quality)


def _targets(
    positions: np.ndarray,
    rotations: np.ndarray,
    rest_rot: np.ndarray,
    char_pos: np.ndarray,
    factor: float,
    at: list[int],
    parents: list[int],
    bodies: list[str],
    body_map: BodyMap,
    hips: list[int],
    legs: list[int],
) -> np.ndarray:
    """Each frame's target of each mapped body (frames, bodies, 3), from the skeleton's turned
    positions and rotations, parents before children."""
    # The root's target sits where the character's root sits relative to its own hips, from the
    # skeleton's hips turning with the skeleton's root: skeletons put their root joint anywhere from
    # hip height (the humanoid's pelvis) to 10 cm above (CMU's Hips), which the legs cannot reach.
    anchor = positions[:, at[0]]
    if len(legs) == 2:
        mid = (positions[:, at[hips[0]]] + positions[:, at[hips[1]]]) / 2
        turned = rotations[:, at[0]] @ rest_rot[at[0]].T  # the root's turn since rest
        anchor = mid + turned @ ((char_pos[0] - (char_pos[hips[0]] + char_pos[hips[1]]) / 2) / factor)
    targets = np.empty((len(positions), len(bodies), 3))
    targets[:, 0] = factor * anchor
    for k in range(1, len(bodies)):
        p = parents[k]
        if body_map.weight(bodies[p]).orientation > 0:
            # A body whose turn the map follows (upright in every rest pose: pelvis, torso) carries
            # its children where the character's own sit on it (hips, shoulders, neck), turning with
            # its joint: skeletons place those joints differently (CMU's shoulders level with its
            # Spine1, the humanoid's 24 cm above its torso's origin).
            turned = rotations[:, at[p]] @ rest_rot[at[p]].T
            targets[:, k] = targets[:, p] + turned @ (char_pos[k] - char_pos[p])
            continue
        bone = positions[:, at[k]] - positions[:, at[p]]
        length = np.linalg.norm(char_pos[k] - char_pos[p])
        norms = np.maximum(np.linalg.norm(bone, axis=1, keepdims=True), 1e-12)
        targets[:, k] = targets[:, p] + length * bone / norms
    return targets


def _solve(
    model: mujoco.MjModel,
    bodies: list[str],
    ids: list[int],
    body_map: BodyMap,
    targets: np.ndarray,
    orientations: np.ndarray,
    fps: float,
) -> np.ndarray:
    configuration = mink.Configuration(model)
    body_tasks = [
        mink.FrameTask(body, "body", position_cost=w.position, orientation_cost=w.orientation)
        for body, w in ((body, body_map.weight(body)) for body in bodies)
    ]
    posture = mink.PostureTask(model, cost=1e-3)  # the turns no target fixes stay near rest
    posture.set_target(model.qpos0)
    tasks = [*body_tasks, posture]
    weights = np.array([body_map.weight(body).position for body in bodies])
    ball = mujoco.mjtJoint.mjJNT_BALL
    speeds = {
        model.joint(j).name: np.full(3 if model.jnt_type[j] == ball else 1, MAX_JOINT_SPEED)
        for j in range(model.njnt)
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE
    }
    limits = [mink.ConfigurationLimit(model), mink.VelocityLimit(model, speeds)]
    dt = 1.0 / fps
    q = model.qpos0.copy()
    q[0:3] = targets[0, 0]
    configuration.update(q)
    out = np.empty((len(targets), model.nq))
    for f in range(len(targets)):
        for k, task in enumerate(body_tasks):
            rotation = mink.SO3.from_matrix(orientations[f, k])
            task.set_target(mink.SE3.from_rotation_and_translation(rotation, targets[f, k]))
        first = f == 0  # from the rest pose: no speed limit, and as long as it takes
        last = np.inf
        for _ in range(200 if first else IK_ITERATIONS):
            bounds = limits[:1] if first else limits
            velocity = mink.solve_ik(configuration, tasks, dt, "daqp", damping=1e-3, limits=bounds)
            configuration.integrate_inplace(velocity, dt)
            error = float(weights @ np.sum((configuration.data.xpos[ids] - targets[f]) ** 2, axis=1))
            if last - error < IK_TOLERANCE**2:
                break
            last = error
        out[f] = configuration.q
    return out


def _foot_cloud(bvh: Bvh, positions: np.ndarray, rotations: np.ndarray, foot: int) -> np.ndarray:
    """The skeleton's points of a foot (frames, points, 3): its joint, the joints below it and their
    End Sites."""
    parents = [j.parent for j in bvh.joints]
    below = [k for k in range(len(parents)) if k == foot or _descends(parents, k, foot)]
    points = [positions[:, k] for k in below]
    points += [
        positions[:, k] + rotations[:, k] @ j.end_site for k in below if (j := bvh.joints[k]).end_site is not None
    ]
    return np.stack(points, axis=1)


def _stances(cloud: np.ndarray, fps: float) -> np.ndarray:
    """The frames of a foot's stances, as mocap tools label contacts, from the skeleton's points of
    the foot (frames, points, 3): its lowest point within STANCE_BAND of the lowest it gets, and
    moving over the ground slower than STANCE_SPEED into or out of the frame (so a stance keeps its
    first and last frames, and a swing skimming the floor is no stance)."""
    frames = np.arange(len(cloud))
    lowest = cloud[..., 2].argmin(axis=1)
    now, before = cloud[frames, lowest], cloud[np.maximum(frames - 1, 0), lowest]
    speed = np.linalg.norm((now - before)[1:, :2], axis=1) * fps
    slow = np.minimum(np.append(speed, np.inf), np.insert(speed, 0, np.inf)) < STANCE_SPEED
    return slow & (now[:, 2] - now[:, 2].min() < STANCE_BAND)


def _foot_points(model: mujoco.MjModel, qpos: np.ndarray, feet: np.ndarray) -> np.ndarray:
    """Each frame's candidate contact points of each foot (frames, feet, points, 3): its geoms'
    lowest points (a box's corners, a capsule's ends, a sphere's bottom)."""
    data = mujoco.MjData(model)
    geoms = [np.flatnonzero(model.geom_bodyid == foot) for foot in feet]
    if any(len(g) == 0 for g in geoms):
        raise UserError("the character's feet have no geoms to meet the ground with")
    rows = []
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        rows.append([np.concatenate([low_points(model, data, int(g)) for g in ids]) for ids in geoms])
    width = max(len(p) for p in rows[0])
    return np.array([[np.vstack([p, np.repeat(p[-1:], width - len(p), axis=0)]) for p in row] for row in rows])


def _grounded(
    model: mujoco.MjModel, qpos: np.ndarray, feet: np.ndarray, stances: list[np.ndarray]
) -> tuple[np.ndarray, float, float]:
    """Each frame's lift (m) that puts the lowest foot on the ground in contact frames (those whose
    lowest foot is within GROUND_BAND of the clip's lowest), linear across the flights between; then
    the deepest penetration (m) and the most a foot slides in its stances (`_slides`, m)."""
    points = _foot_points(model, qpos, feet)  # (frames, feet, points, 3)
    frames = np.arange(len(qpos))
    low = points[..., 2].min(axis=2)  # (frames, feet)
    floor = low.min(axis=1)
    contact = floor - floor.min() < GROUND_BAND
    lift = np.interp(frames, frames[contact], -floor[contact])
    slides = np.concatenate([_slides(points[:, k], lift, stances[k]) for k in range(len(feet))])
    return lift, float(max(0.0, -(low + lift[:, None]).min())), float(slides.max()) if slides.size else 0.0


def _slides(points: np.ndarray, lift: np.ndarray, stance: np.ndarray) -> np.ndarray:
    """Of one foot's candidate contact points (frames, points, 3), each frame raised by `lift`: how
    far the foot's lowest point of a frame moved over the ground since the frame before (the same
    point), where both frames are in the foot's stance and its lowest point within CONTACT of the
    ground."""
    z = points[..., 2] + lift[:, None]
    lowest = z.argmin(axis=1)
    low = z[np.arange(len(z)), lowest]
    frames = np.arange(1, len(points))
    moved = points[frames, lowest[1:], :2] - points[frames - 1, lowest[1:], :2]
    touching = (low < CONTACT) & stance
    return np.linalg.norm(moved, axis=1)[touching[1:] & touching[:-1]]
