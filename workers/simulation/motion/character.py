"""Characters: an MJCF model, which of its joints play the clip's joints, and their PD actuators.

choreograph's own humanoid (humanoid.xml) has DeepMimic's skeleton and joint names. A user's
model names its joints as it likes; a joint map says which of its joints plays each of the clip's
joints (DeepMimic's, or those a clip of generalized positions names: the model's own). Every mapped
joint gets position actuators, DeepMimic's PD gains where it is one of DeepMimic's joints
(DEFAULT_GAIN otherwise): a hinge one, a ball joint three, on the components of its rotation vector
(MuJoCo measures a ball joint's actuator length as the rotation vector's component along the gear
axis). The reward weighs DeepMimic's joints as DeepMimic does, and any other character's joints
and root alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import mujoco
import numpy as np

from workers.simulation.motion.clip import JOINTS

WIDTHS = dict(JOINTS)

# DeepMimic's PD gains (kp; kd = kp / 10), from its humanoid3d character.
GAINS = {
    "chest": 1000.0, "neck": 100.0, "right_hip": 500.0, "right_knee": 500.0, "right_ankle": 400.0,
    "right_shoulder": 400.0, "right_elbow": 300.0, "left_hip": 500.0, "left_knee": 500.0, "left_ankle": 400.0,
    "left_shoulder": 400.0, "left_elbow": 300.0,
}  # fmt: skip
DEFAULT_GAIN = 300.0  # kp of a joint that is not one of DeepMimic's

# DeepMimic's pose and velocity weights per joint: the DiffWeight of each joint of its humanoid3d
# character (data/characters/humanoid3d.txt; the fixed wrists' are 0) over their sum, 4.8, as
# cSceneImitate::CalcJointWeights normalizes them.
_DIFF_WEIGHTS = {
    "root": 1.0, "chest": 0.5, "neck": 0.3, "right_hip": 0.5, "right_knee": 0.3, "right_ankle": 0.2,
    "right_shoulder": 0.3, "right_elbow": 0.2, "left_hip": 0.5, "left_knee": 0.3, "left_ankle": 0.2,
    "left_shoulder": 0.3, "left_elbow": 0.2,
}  # fmt: skip
_DIFF_TOTAL = sum(_DIFF_WEIGHTS.values())
JOINT_WEIGHTS = {name: weight / _DIFF_TOTAL for name, weight in _DIFF_WEIGHTS.items() if name != "root"}
ROOT_WEIGHT = _DIFF_WEIGHTS["root"] / _DIFF_TOTAL

HUMANOID_END_EFFECTORS = ("right_foot", "right_hand", "left_foot", "left_hand")


class CharacterError(ValueError):
    """A model or joint map that cannot be used; the message names the joint or body at fault."""


def humanoid_xml() -> str:
    return resources.files("workers.simulation.motion").joinpath("humanoid.xml").read_text()


@dataclass(frozen=True)
class Character:
    model: mujoco.MjModel
    joints: tuple[str, ...]  # DeepMimic's joints this character plays, in DeepMimic's order
    qpos_adr: dict[str, int]
    dof_adr: dict[str, int]
    ctrl_adr: dict[str, int]  # the first of the joint's actuators
    root_body: int
    end_effectors: np.ndarray  # body ids
    feet: np.ndarray  # body ids of the bodies allowed to touch the ground (and their descendants)
    floor_geoms: np.ndarray  # geom ids of the ground
    weights: dict[str, float]  # each joint's weight in the reward's pose and velocity terms
    root_weight: float


def build(
    xml: str, joint_map: dict[str, str], end_effectors: tuple[str, ...], source: str, widths: dict[str, int] = WIDTHS
) -> Character:
    """Compile `xml` with PD actuators for the mapped joints (the clip's joints, `widths`: 4 for a
    ball joint, 1 for a hinge, by name); raises CharacterError."""
    try:
        spec = mujoco.MjSpec.from_string(xml)
        bare = spec.compile()
    except Exception as exc:  # mujoco raises ValueError for XML and compile errors alike
        raise CharacterError(f"{source}: the model does not load: {exc}") from None
    for clip_joint, model_joint in joint_map.items():
        if clip_joint not in widths:
            what = "DeepMimic's clips" if widths == WIDTHS else "the clip"
            raise CharacterError(
                f"{source}: joints: {clip_joint!r} is not a joint of {what}; expected one of: {', '.join(widths)}"
            )
        jid = mujoco.mj_name2id(bare, mujoco.mjtObj.mjOBJ_JOINT, model_joint)
        if jid < 0:
            raise CharacterError(f"{source}: joints: {clip_joint}: the model has no joint {model_joint!r}")
        want = mujoco.mjtJoint.mjJNT_BALL if widths[clip_joint] == 4 else mujoco.mjtJoint.mjJNT_HINGE
        if bare.jnt_type[jid] != want:
            kind = "ball" if widths[clip_joint] == 4 else "hinge"
            raise CharacterError(f"{source}: joints: {clip_joint}: {model_joint!r} must be a {kind} joint")
    if bare.njnt == 0 or bare.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
        raise CharacterError(f"{source}: the model's first joint must be the root's free joint")
    for clip_joint, model_joint in joint_map.items():
        kp = GAINS.get(clip_joint, DEFAULT_GAIN)
        gears = np.eye(3) if widths[clip_joint] == 4 else np.ones((1, 1))
        for axis, gear in enumerate(gears):
            actuator = spec.add_actuator()
            actuator.name = f"{clip_joint}_{axis}"
            actuator.target = model_joint
            actuator.trntype = mujoco.mjtTrn.mjTRN_JOINT
            actuator.gear = [*gear, *[0.0] * (6 - len(gear))]
            actuator.set_to_position(kp=kp, kv=kp / 10)
    deepmimic = all(name in JOINT_WEIGHTS for name in joint_map)
    if not deepmimic:  # PD gains tuned for no model of its own: their damping integrated implicitly, stably
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    model = spec.compile()
    ordered = tuple(name for name in widths if name in joint_map)
    qpos_adr, dof_adr, ctrl_adr = {}, {}, {}
    for name in ordered:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint_map[name])
        qpos_adr[name], dof_adr[name] = int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid])
        ctrl_adr[name] = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{name}_0")
    root_body = int(model.jnt_bodyid[0])
    ankles = [joint_map[name] for name in ("right_ankle", "left_ankle") if name in joint_map]
    feet = [int(model.jnt_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]) for j in ankles]
    weights = {n: JOINT_WEIGHTS[n] if deepmimic else 1.0 / (len(ordered) + 1) for n in ordered}
    return Character(
        model=model,
        joints=ordered,
        qpos_adr=qpos_adr,
        dof_adr=dof_adr,
        ctrl_adr=ctrl_adr,
        root_body=root_body,
        end_effectors=np.array([_body(model, name, source) for name in end_effectors], dtype=np.int64),
        feet=_subtrees(model, feet or lowest_bodies(model)),
        floor_geoms=np.flatnonzero(model.geom_bodyid == 0),
        weights=weights,
        root_weight=ROOT_WEIGHT if deepmimic else 1.0 / (len(ordered) + 1),
    )


FOOT_BAND = 0.05  # m: a body this close to the lowest at rest is a foot (a character without ankles mapped)


def lowest_bodies(model: mujoco.MjModel) -> list[int]:
    """The bodies whose geoms reach within FOOT_BAND of the lowest any body's do, the model at rest."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    lows = np.full(model.nbody, np.inf)
    for geom in range(model.ngeom):
        body = int(model.geom_bodyid[geom])
        if body:
            lows[body] = min(lows[body], float(low_points(model, data, geom)[:, 2].min()))
    return [int(b) for b in np.flatnonzero(lows <= lows.min() + FOOT_BAND)]


def low_points(model: mujoco.MjModel, data: mujoco.MjData, geom: int) -> np.ndarray:
    """Where a geom can touch the ground from: a box's corners, a capsule's ends' bottoms, a
    sphere's bottom (another shape's centre less its bounding radius), (points, 3)."""
    centre, size, axes = data.geom_xpos[geom], model.geom_size[geom], data.geom_xmat[geom].reshape(3, 3)
    kind = model.geom_type[geom]
    up = np.array([0.0, 0.0, 1.0])
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        return centre + (signs * size) @ axes.T
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return (centre - size[0] * up)[None]
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return centre + np.outer([-size[1], size[1]], axes[:, 2]) - size[0] * up
    return (centre - model.geom_rbound[geom] * up)[None]


def _body(model: mujoco.MjModel, name: str, source: str) -> int:
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if bid < 0:
        raise CharacterError(f"{source}: end_effectors: the model has no body {name!r}")
    return bid


def _subtrees(model: mujoco.MjModel, roots: list[int]) -> np.ndarray:
    inside = np.zeros(model.nbody, dtype=bool)
    for body in range(model.nbody):  # parents come before their children
        inside[body] = body in roots or (body > 0 and inside[model.body_parentid[body]])
    return np.flatnonzero(inside)
