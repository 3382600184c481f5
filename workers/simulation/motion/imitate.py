"""The tracking task: a character follows a clip under PD control, rewarded as in DeepMimic.

The clip's time is the simulation's own clock (`data.time`), so MuJoCo's integration state is the
whole state of an episode: a slot's state that travels between workers carries its place in the
clip. A second MjData, the ghost, holds the reference pose at the current time; the reward and the
tracking errors compare the two.

Actions are offsets to PD targets: the targets are the reference pose at the end of the control
step (a rotation vector per ball joint, an angle per hinge) plus the action, so a zero action
tracks the clip with PD control alone.

After every step (and the reset) `tracking` holds that step's row of TRACKING_COLUMNS
(workers/contract/motion.py), character (data) against reference (ghost), bodies being every body
of the model but the world:
- root_error (m): the distance between the roots' positions;
- root_rotation_error (rad): the angle of the rotation between the roots' orientations;
- body_error (m): the mean over bodies of the distance between the body's position relative to its
  own character's root, character's and reference's (world axes, not turned by the root): a root
  off by some offset with the pose right is 0 here, and that offset in root_error;
- body_rotation_error (rad): the mean over bodies of the angle between their world orientations;
- joint_angle_error (rad): the mean over the mapped joints of the angle between the character's and
  the reference's local rotations (a ball joint's rotation angle, a hinge's absolute difference);
- joint_velocity_error (rad/s): the mean over the mapped joints' degrees of freedom (three per ball
  joint, MuJoCo's angular velocity in the joint's frame; one per hinge) of the absolute difference;
- end_effector_error (m): the mean over end effectors of the distance between their positions as
  the reward's end-effector term compares them (relative to each character's own root, in its
  heading frame): how well the limbs follow, wherever the root is;
- the reward's five terms, each exp(-scale * its error) as `reward()` weighs them;
- failed: 1.0 when the mean over bodies of the distance between their world positions exceeds
  FAILURE_DISTANCE_M (ProtoMotions' rule; world positions, so that a character whose root drifts
  off the clip fails however well it holds the pose), else 0.0.
A step whose physics failed (non-finite state) repeats the last step's errors and terms, failed.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from workers.contract.motion import TRACKING_COLUMNS, ImitateOptions, ImitateSpec
from workers.simulation.motion import rotations
from workers.simulation.motion.character import Character, CharacterError, build
from workers.simulation.motion.clip import Clip, Pose, parse

ACTION_BOUND = 1.0  # radians of offset per target component
NO_EARLY_TERMINATION = ("crawl", "roll", "getup_faceup", "getup_facedown")
FAILURE_DISTANCE_M = 0.5  # ProtoMotions' threshold on the mean body position error


class Imitation:
    def __init__(self, clip: Clip, character: Character, options: ImitateOptions, clip_name: str):
        self.clip, self.character, self.options = clip, character, options
        self.model = model = character.model
        self.data, self.ghost = mujoco.MjData(model), mujoco.MjData(model)
        self.substeps = max(1, round(1.0 / (options.control_hz * model.opt.timestep)))
        self.dt = self.substeps * model.opt.timestep
        if clip.loop:
            self.max_episode_steps = max(1, math.ceil(options.episode_seconds / self.dt))
        else:
            self.max_episode_steps = max(1, math.floor(clip.duration / self.dt + 1e-9))
        early = options.early_termination
        self.early_termination = clip_name not in NO_EARLY_TERMINATION if early is None else early
        balls = [i for i, name in enumerate(clip.balls) if name in character.joints]
        hinges = [i for i, name in enumerate(clip.hinges) if name in character.joints]
        self._clip_quats = np.array([0, *(1 + i for i in balls)])  # the root first
        self._clip_angles = np.array(hinges, dtype=np.int64)
        ball_names, hinge_names = [clip.balls[i] for i in balls], [clip.hinges[i] for i in hinges]
        adr, dof, ctrl = character.qpos_adr, character.dof_adr, character.ctrl_adr
        self._quat_qpos = np.array([np.arange(3, 7)] + [np.arange(adr[n], adr[n] + 4) for n in ball_names])
        self._angle_qpos = np.array([adr[n] for n in hinge_names], dtype=np.int64)
        self._ball_dofs = np.array([np.arange(dof[n], dof[n] + 3) for n in ball_names], dtype=np.int64).reshape(-1, 3)
        self._hinge_dofs = np.array([dof[n] for n in hinge_names], dtype=np.int64)
        self._joint_dofs = np.concatenate([self._ball_dofs.ravel(), self._hinge_dofs])
        self._ball_ctrl = np.array([np.arange(ctrl[n], ctrl[n] + 3) for n in ball_names], dtype=np.int64).reshape(-1, 3)
        self._hinge_ctrl = np.array([ctrl[n] for n in hinge_names], dtype=np.int64)
        self._ball_w = np.array([character.weights[n] for n in ball_names])
        self._hinge_w = np.array([character.weights[n] for n in hinge_names])
        self._root_w = character.root_weight
        self._frame_qpos, self._frame_qvel = self._frames()
        if options.fall_bodies is None:
            self._forbidden = ~np.isin(model.geom_bodyid, character.feet)
        else:
            fall = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) for name in options.fall_bodies]
            if min(fall, default=0) < 0:
                missing = options.fall_bodies[fall.index(-1)]
                raise CharacterError(f"fall_bodies: the model has no body {missing!r}")
            self._forbidden = np.isin(model.geom_bodyid, fall)
        self._floor = np.zeros(model.ngeom, dtype=bool)
        self._floor[character.floor_geoms] = True
        self._forbidden[self._floor] = False
        planes = [g for g in character.floor_geoms if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE]
        self._ground = max((float(model.geom_pos[g, 2]) for g in planes), default=0.0)  # a flat floor's height
        self._bodies = np.arange(1, model.nbody)
        self._not_root = self._bodies != character.root_body
        self.act_dim = model.nu
        self.obs_dim = len(self.observation())
        self.tracking = np.zeros(len(TRACKING_COLUMNS))  # the last step's (see the module's docstring)

    # -- the reference ----------------------------------------------------------------------------

    def _frames(self) -> tuple[np.ndarray, np.ndarray]:
        """Each frame's qpos, and the velocity that carries it to the next frame (DeepMimic's
        finite differences), in MuJoCo's layouts."""
        clip, model = self.clip, self.model
        qpos = np.tile(model.qpos0, (len(clip.times), 1))
        qpos[:, 0:3] = clip.root_pos
        qpos[:, self._quat_qpos] = clip.quats[:, self._clip_quats]
        qpos[:, self._angle_qpos] = clip.angles[:, self._clip_angles]
        qvel = np.zeros((len(clip.times), model.nv))
        for i in range(len(clip.times) - 1):
            dt = clip.times[i + 1] - clip.times[i]
            mujoco.mj_differentiatePos(model, qvel[i], dt, qpos[i], qpos[i + 1])
        qvel[-1] = qvel[-2] if clip.loop else 0.0
        return qpos, qvel

    def set_reference(self, data: mujoco.MjData, t: float, pose: Pose | None = None) -> None:
        """Put `data` in the clip's state at time t (`pose`: the clip's pose there, if known):
        positions interpolated, velocities those of the frame interval; kinematics computed."""
        pose = pose or self.clip.pose(t)
        data.qpos[:] = self._frame_qpos[pose.frame]
        data.qpos[0:3] = pose.root_pos
        data.qpos[self._quat_qpos] = pose.quats[self._clip_quats]
        data.qpos[self._angle_qpos] = pose.angles[self._clip_angles]
        data.qvel[:] = self._frame_qvel[pose.frame] if (self.clip.loop or t < self.clip.duration) else 0.0
        data.time = t
        self.kinematics(data)

    def targets(self, pose: Pose) -> np.ndarray:
        """PD targets of a reference pose, in actuator order (0 for a model's own actuators)."""
        ctrl = np.zeros(self.act_dim)
        ctrl[self._ball_ctrl] = rotations.rotvec(pose.quats[self._clip_quats[1:]])
        ctrl[self._hinge_ctrl] = pose.angles[self._clip_angles]
        return ctrl

    def kinematics(self, data: mujoco.MjData) -> None:
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_comPos(self.model, data)
        mujoco.mj_comVel(self.model, data)
        mujoco.mj_subtreeVel(self.model, data)

    # -- the environment ----------------------------------------------------------------------------

    def start_time(self, seed: int) -> float:
        if not self.options.reference_init:
            return 0.0
        span = self.clip.duration if self.clip.loop else self.clip.duration - self.dt
        return float(np.random.default_rng(seed).uniform(0.0, max(span, 0.0)))

    def reset(self, seed: int, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """The reference state at a seeded time (options {"time": t}: at t), pushed by
        `perturb_start`."""
        mujoco.mj_resetData(self.model, self.data)
        self.set_reference(self.data, (options or {}).get("time", self.start_time(seed)))
        if self.options.perturb_start:
            push = np.random.default_rng([seed, 1]).standard_normal(3)
            self.data.qvel[0:3] += self.options.perturb_start * push
        mujoco.mj_forward(self.model, self.data)
        self.set_reference(self.ghost, self.data.time)
        self.reward()  # for the start state's errors
        return self.observation(), {}

    def controls(self, action: np.ndarray) -> np.ndarray:
        """The PD targets the next step sets for `action`: the reference pose at its end, plus the action."""
        return self.targets(self.clip.pose(self.data.time + self.dt)) + action

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        data = self.data
        end = data.time + self.dt
        pose = self.clip.pose(end)
        data.ctrl[:] = self.targets(pose) + action
        mujoco.mj_step(self.model, data, nstep=self.substeps)
        self.kinematics(data)
        self.set_reference(self.ghost, end, pose)
        last = self.tracking
        reward = self.reward()
        finite = bool(np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all())
        if not finite:  # nothing measured is: the last step's numbers, failed
            self.tracking = np.concatenate([last[:-1], [1.0]])
        terminated = not finite or (self.early_termination and self.fallen())
        truncated = not self.clip.loop and data.time + self.dt > self.clip.duration + 1e-9
        return self.observation(), reward if finite else 0.0, terminated, truncated and not terminated, {}

    def close(self) -> None:
        pass

    def fallen(self) -> bool:
        """Whether a body other than the feet touches the ground."""
        contacts = self.data.contact.geom[: self.data.ncon]
        if not len(contacts):
            return False
        a, b = contacts[:, 0], contacts[:, 1]
        return bool(np.any((self._floor[a] & self._forbidden[b]) | (self._floor[b] & self._forbidden[a])))

    def observation(self) -> np.ndarray:
        """The root's height; every body's position (but the root's), rotation (two axes of its
        frame), linear and angular velocity relative to the root in its heading frame; the phase."""
        data, root = self.data, self.character.root_body
        yaw = rotations.heading(data.xquat[root])
        c, s = math.cos(yaw), math.sin(yaw)
        to_heading = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        bodies = self._bodies
        xpos = data.xpos[bodies]
        rel = (xpos - data.xpos[root]) @ to_heading.T
        frames = to_heading @ data.xmat[bodies].reshape(-1, 3, 3)
        omega, v_com = data.cvel[bodies, :3], data.cvel[bodies, 3:]
        velocity = v_com + np.cross(omega, xpos - data.subtree_com[self.model.body_rootid[bodies]])
        phase = 2.0 * math.pi * self.phase(data.time)
        return np.concatenate(
            [
                [data.xpos[root, 2]],
                rel[self._not_root].ravel(),
                frames[:, :, 0].ravel(),
                frames[:, :, 2].ravel(),
                (velocity @ to_heading.T).ravel(),
                (omega @ to_heading.T).ravel(),
                [math.sin(phase), math.cos(phase)],
            ]
        )

    def control_step(self) -> int:
        """The control step now, counted from the clip's start."""
        return int(self.data.time / self.dt + 0.5)

    def cycle_steps(self) -> int:
        """Control steps in one cycle of a looping clip (0: the clip does not loop)."""
        return round(self.clip.duration / self.dt) if self.clip.loop else 0

    def deviation(self) -> np.ndarray:
        """The reduced state of the character less the reference's (the feedback policy's 12 numbers)."""
        return self._reduced(self.data) - self._reduced(self.ghost)

    def _reduced(self, data: mujoco.MjData) -> np.ndarray:
        root = self.character.root_body
        quat = data.xquat[root]
        yaw = rotations.heading(quat)
        c, s = math.cos(yaw), math.sin(yaw)
        to_heading = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        tilt = np.empty(4)
        mujoco.mju_mulQuat(tilt, np.array([math.cos(yaw / 2), 0.0, 0.0, -math.sin(yaw / 2)]), quat)
        omega, v_com = data.cvel[root, :3], data.cvel[root, 3:]
        velocity = v_com + np.cross(omega, data.xpos[root] - data.subtree_com[self.model.body_rootid[root]])
        com = to_heading @ (data.subtree_com[root] - data.xpos[root])
        return np.concatenate(
            [[data.xpos[root, 2]], rotations.rotvec(tilt), to_heading @ velocity, to_heading @ omega, com[:2]]
        )

    def phase(self, t: float) -> float:
        """Where in the clip time t falls, from 0 to 1."""
        duration = self.clip.duration
        return (t % duration) / duration if self.clip.loop else min(t / duration, 1.0)

    # -- the reward ---------------------------------------------------------------------------------

    def reward(self) -> float:
        """DeepMimic's tracking reward between the character (data) and the reference (ghost), term by
        term as its published code computes it (cSceneImitate::CalcRewardImitate,
        DeepMimicCore/scenes/SceneImitate.cpp); 1 when they agree:
        - pose: the root's and each joint's weighted squared rotation angle (a hinge's squared angle);
        - velocity: the root's world angular velocity's and each joint's weighted squared difference;
        - end effector: the sum over end effectors of the squared distance between their positions
          relative to their own character's root, with the height above the ground in place of the
          vertical offset, each turned into its own character's heading frame (BuildOriginTrans), so
          a character off the clip as a whole loses the root term only;
        - root: squared position distance, + 0.1 x squared rotation angle, + 0.01 x squared linear
          and 0.001 x squared world angular velocity differences;
        - centre of mass: 0.1 x its velocity's squared difference.
        MuJoCo gives the free joint's angular velocity in the body's frame; DeepMimic compares them
        in the world's, as `cvel` holds them."""
        sim, ref, w = self.data, self.ghost, self.options.reward
        root = self.character.root_body
        quat_angles = rotations.angle_between(sim.qpos[self._quat_qpos], ref.qpos[self._quat_qpos])
        hinge_err = sim.qpos[self._angle_qpos] - ref.qpos[self._angle_qpos]
        root_angle = quat_angles[0]
        pose_err = self._root_w * root_angle**2 + self._ball_w @ quat_angles[1:] ** 2 + self._hinge_w @ hinge_err**2
        dv = sim.qvel - ref.qvel
        d_omega = sim.cvel[root, :3] - ref.cvel[root, :3]
        vel_err = (
            self._root_w * d_omega @ d_omega
            + self._ball_w @ (dv[self._ball_dofs] ** 2).sum(axis=1)
            + self._hinge_w @ dv[self._hinge_dofs] ** 2
        )
        ee_offsets = self.end_effector_offsets(sim) - self.end_effector_offsets(ref)
        ee_dist = np.sqrt(np.einsum("ij,ij->i", ee_offsets, ee_offsets))
        ee_err = float(ee_dist @ ee_dist)
        root_dist = float(np.linalg.norm(sim.qpos[0:3] - ref.qpos[0:3]))
        root_err = root_dist**2 + 0.1 * root_angle**2 + 0.01 * dv[0:3] @ dv[0:3] + 0.001 * d_omega @ d_omega
        dcom = sim.subtree_linvel[root] - ref.subtree_linvel[root]
        com_err = 0.1 * dcom @ dcom
        terms = (
            (w.pose_weight, w.pose_scale, pose_err),
            (w.velocity_weight, w.velocity_scale, vel_err),
            (w.end_effector_weight, w.end_effector_scale, ee_err),
            (w.root_weight, w.root_scale, root_err),
            (w.com_weight, w.com_scale, com_err),
        )
        values = [math.exp(-scale * err) for _, scale, err in terms]
        total = sum(weight for weight, _, _ in terms)
        joint_angles = np.concatenate([quat_angles[1:], np.abs(hinge_err)])
        self.tracking = self._measure(root_dist, root_angle, joint_angles, dv, ee_dist, values)
        if total == 0:
            return 0.0
        return float(sum(weight * value for (weight, _, _), value in zip(terms, values)) / total)

    def end_effector_offsets(self, data: mujoco.MjData) -> np.ndarray:
        """Each end effector's position relative to the root, its height above the ground in place of
        the vertical offset, in the character's heading frame (DeepMimic's end-effector positions)."""
        root, ee = self.character.root_body, self.character.end_effectors
        offsets = data.xpos[ee] - data.xpos[root]
        offsets[:, 2] = data.xpos[ee, 2] - self._ground
        yaw = rotations.heading(data.xquat[root])
        c, s = math.cos(yaw), math.sin(yaw)
        return offsets @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def _measure(
        self,
        root_dist: float,
        root_angle: float,
        joint_angles: np.ndarray,
        dv: np.ndarray,
        ee_dist: np.ndarray,
        terms: list[float],
    ) -> np.ndarray:
        """This step's row of TRACKING_COLUMNS, from what the reward computed of it."""
        sim, ref, root = self.data, self.ghost, self.character.root_body
        world = sim.xpos[1:] - ref.xpos[1:]  # every body but the world's
        relative = world - world[root - 1]
        joint_dv = dv[self._joint_dofs]
        errors = [
            root_dist,
            root_angle,
            np.sqrt(np.einsum("ij,ij->i", relative, relative)).mean(),
            rotations.angle_between(sim.xquat[1:], ref.xquat[1:]).mean(),
            joint_angles.mean() if len(joint_angles) else 0.0,
            np.abs(joint_dv).mean() if len(joint_dv) else 0.0,
            ee_dist.mean() if len(ee_dist) else 0.0,
        ]
        failed = np.sqrt(np.einsum("ij,ij->i", world, world)).mean() > FAILURE_DISTANCE_M
        return np.array([*errors, *terms, float(failed)])


def episode_row(sums: np.ndarray, steps: int) -> np.ndarray:
    """An episode's row of TRACKING_COLUMNS from the sums of its steps' rows: each error and term
    its mean over the steps, failed 1.0 when any step failed."""
    row = sums / steps
    row[-1] = float(sums[-1] > 0)
    return row


def from_spec(spec: ImitateSpec) -> Imitation:
    """The task a spec describes; raises ClipError or CharacterError naming what is wrong."""
    motion = parse(spec.clip_text, spec.clip)
    widths = dict(motion.joints)
    body = build(spec.character_xml, dict(spec.joints), spec.end_effectors, spec.character, widths)
    return Imitation(motion, body, spec, spec.clip)
