"""The tracking reward term by term as DeepMimic's code computes it (cSceneImitate::CalcRewardImitate):
end effectors relative to their own root in their own heading frame, the root's angular velocity in
the world's frame, the joint weights of DeepMimic's humanoid file."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tests.test_motion import humanoid_task
from workers.contract.motion import TRACKING_COLUMNS
from workers.simulation.motion.character import JOINT_WEIGHTS, ROOT_WEIGHT
from workers.simulation.motion.imitate import Imitation

T = 0.4  # a time of walk's clip


def terms(env: Imitation) -> dict[str, float]:
    reward = env.reward()
    return {"reward": reward, **dict(zip(TRACKING_COLUMNS, env.tracking))}


def on_reference(env: Imitation, t: float = T) -> None:
    env.set_reference(env.data, t)
    env.set_reference(env.ghost, t)


def moved(env: Imitation, shift=(0.0, 0.0), yaw: float = 0.0, still: bool = False) -> None:
    """The character turned by `yaw` about the vertical through its root and shifted on the ground,
    its pose (every joint's angle) as it was; `still`: no velocity, the reference's too."""
    data = env.data
    turn = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, turn, data.qpos[3:7].copy())
    data.qpos[3:7] = quat
    data.qpos[0:2] += shift
    if still:
        data.qvel[:] = 0.0
        env.ghost.qvel[:] = 0.0
        env.kinematics(env.ghost)
    env.kinematics(data)


def test_the_joint_weights_are_deepmimic_s_diff_weights_over_their_sum():
    assert ROOT_WEIGHT == 1.0 / 4.8
    assert JOINT_WEIGHTS["chest"] == 0.5 / 4.8 and JOINT_WEIGHTS["left_elbow"] == 0.2 / 4.8
    assert math.isclose(ROOT_WEIGHT + sum(JOINT_WEIGHTS.values()), 1.0, rel_tol=1e-15)


def test_the_reference_against_itself_is_reward_1_and_every_error_0():
    env = humanoid_task("walk")
    on_reference(env)
    row = terms(env)
    assert row["reward"] == pytest.approx(1.0, abs=1e-12)
    for name in ("root_error", "root_rotation_error", "body_error", "joint_velocity_error", "end_effector_error"):
        assert row[name] == pytest.approx(0.0, abs=1e-12), name
    assert row["joint_angle_error"] == pytest.approx(0.0, abs=1e-7)  # arccos of a dot product near 1


def test_the_joint_angle_error_is_the_mean_over_joints_of_each_local_rotation_angle():
    """A knee bent 0.3 rad further and a hip turned 0.6 rad about an axis: (0.3 + 0.6) over the
    character's 12 mapped joints (8 balls, 4 hinges), whatever the root does."""
    env = humanoid_task("walk")
    on_reference(env)
    model, data = env.model, env.data
    knee, hip = (model.jnt_qposadr[model.joint(name).id] for name in ("right_knee", "left_hip"))
    data.qpos[knee] += 0.3
    turn = np.array([math.cos(0.3), 0.0, math.sin(0.3), 0.0])  # 0.6 rad about y
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, data.qpos[hip : hip + 4].copy(), turn)
    data.qpos[hip : hip + 4] = quat
    moved(env, shift=(0.2, 0.0), yaw=0.5)
    assert terms(env)["joint_angle_error"] == pytest.approx(0.9 / 12, abs=1e-7)


def test_half_a_metre_beside_the_reference_costs_the_root_term_only():
    env = humanoid_task("walk")
    on_reference(env)
    moved(env, shift=(0.3, 0.4))
    row = terms(env)
    assert row["end_effector_reward"] == pytest.approx(1.0, abs=1e-12)
    assert row["pose_reward"] == pytest.approx(1.0, abs=1e-12)
    assert row["root_reward"] == pytest.approx(math.exp(-5.0 * 0.5**2), rel=1e-12)  # root_err = 0.25 m^2
    assert row["end_effector_error"] == pytest.approx(0.0, abs=1e-12)


def test_turned_as_well_the_end_effectors_still_agree_and_pose_and_root_pay_for_the_turn():
    env = humanoid_task("walk")
    on_reference(env)
    moved(env, shift=(0.3, 0.4), yaw=math.pi / 2, still=True)
    row = terms(env)
    assert row["end_effector_reward"] == pytest.approx(1.0, abs=1e-12)
    turn = (math.pi / 2) ** 2
    assert row["pose_reward"] == pytest.approx(math.exp(-2.0 * ROOT_WEIGHT * turn), rel=1e-9)
    assert row["root_reward"] == pytest.approx(math.exp(-5.0 * (0.25 + 0.1 * turn)), rel=1e-9)
    assert row["root_rotation_error"] == pytest.approx(math.pi / 2, rel=1e-9)


@pytest.mark.parametrize("shift, yaw", [((0.0, 0.0), 0.0), ((1.5, -0.7), 2.0), ((-3.0, 2.0), -1.2)])
def test_a_limb_moved_by_an_offset_is_that_end_effector_error_wherever_the_root_is(shift, yaw):
    env = humanoid_task("walk")
    on_reference(env)
    hand = list(env.character.end_effectors).index(mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "left_hand"))
    elbow = env.character.qpos_adr["left_elbow"]
    env.data.qpos[elbow] += 0.6
    env.kinematics(env.data)
    offset = env.data.xpos[env.character.end_effectors[hand]] - env.ghost.xpos[env.character.end_effectors[hand]]
    moved(env, shift, yaw)
    terms(env)
    differences = env.end_effector_offsets(env.data) - env.end_effector_offsets(env.ghost)
    distances = np.linalg.norm(differences, axis=1)
    assert distances[hand] == pytest.approx(np.linalg.norm(offset), rel=1e-9)
    assert np.delete(distances, hand) == pytest.approx(0.0, abs=1e-9)
    row = dict(zip(TRACKING_COLUMNS, env.tracking))
    assert row["end_effector_error"] == pytest.approx(np.linalg.norm(offset) / len(distances), rel=1e-9)


def _heading(quat: np.ndarray) -> float:
    """The yaw of the body's x axis (DeepMimic's CalcHeading, Z-up)."""
    x_axis = np.empty(9)
    mujoco.mju_quat2Mat(x_axis, quat)
    return math.atan2(x_axis[3], x_axis[0])


def _angle(q0: np.ndarray, q1: np.ndarray) -> float:
    return 2.0 * math.acos(min(abs(float(q0 @ q1)), 1.0))


def deepmimic_reward(env: Imitation) -> float:
    """CalcRewardImitate written out again from DeepMimic's code, on MuJoCo's quantities."""
    sim, ref, character = env.data, env.ghost, env.character
    root, ee = character.root_body, character.end_effectors
    pose_err = ROOT_WEIGHT * _angle(sim.qpos[3:7], ref.qpos[3:7]) ** 2
    vel_err = 0.0
    for name in character.joints:
        q, d = character.qpos_adr[name], character.dof_adr[name]
        ball = env.model.jnt_type[env.model.dof_jntid[d]] == mujoco.mjtJoint.mjJNT_BALL
        width = 3 if ball else 1
        if ball:
            pose_err += JOINT_WEIGHTS[name] * _angle(sim.qpos[q : q + 4], ref.qpos[q : q + 4]) ** 2
        else:
            pose_err += JOINT_WEIGHTS[name] * (sim.qpos[q] - ref.qpos[q]) ** 2
        vel_err += JOINT_WEIGHTS[name] * float(np.sum((sim.qvel[d : d + width] - ref.qvel[d : d + width]) ** 2))

    def world_omega(data):  # the free joint's angular velocity is the body's, MuJoCo's qvel[3:6]
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, data.qpos[3:7])
        return rotation.reshape(3, 3) @ data.qvel[3:6]

    d_omega = world_omega(sim) - world_omega(ref)
    vel_err += ROOT_WEIGHT * float(d_omega @ d_omega)
    end_err = 0.0
    for body in ee:
        rel = []
        for data in (sim, ref):
            offset = data.xpos[body] - data.xpos[root]
            offset[2] = data.xpos[body][2]  # the height above the floor, at z = 0
            heading = _heading(data.xquat[root])
            c, s = math.cos(-heading), math.sin(-heading)
            rel.append(np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1], offset[2]]))
        end_err += float(np.sum((rel[1] - rel[0]) ** 2))
    root_err = (
        float(np.sum((sim.qpos[0:3] - ref.qpos[0:3]) ** 2))
        + 0.1 * _angle(sim.qpos[3:7], ref.qpos[3:7]) ** 2
        + 0.01 * float(np.sum((sim.qvel[0:3] - ref.qvel[0:3]) ** 2))
        + 0.001 * float(d_omega @ d_omega)
    )
    com_err = 0.1 * float(np.sum((sim.subtree_linvel[root] - ref.subtree_linvel[root]) ** 2))
    weights = (0.5, 0.05, 0.15, 0.2, 0.1)
    rewards = (
        math.exp(-2.0 * pose_err),
        math.exp(-0.1 * vel_err),
        math.exp(-10.0 * end_err),
        math.exp(-5.0 * root_err),
        math.exp(-10.0 * com_err),
    )
    return sum(w * r for w, r in zip(weights, rewards)) / sum(weights)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_reward_is_deepmimic_s_formula_term_by_term(seed):
    rng = np.random.default_rng(seed)
    env = humanoid_task("walk")
    env.set_reference(env.ghost, float(rng.uniform(0.0, env.clip.duration)))
    env.set_reference(env.data, float(rng.uniform(0.0, env.clip.duration)))
    env.data.qpos[:] += rng.normal(scale=0.05, size=env.model.nq)
    mujoco.mj_normalizeQuat(env.model, env.data.qpos)
    env.data.qvel[:] += rng.normal(scale=0.5, size=env.model.nv)
    moved(env, shift=tuple(rng.normal(size=2)), yaw=float(rng.uniform(-math.pi, math.pi)))
    assert env.reward() == pytest.approx(deepmimic_reward(env), abs=1e-12)
