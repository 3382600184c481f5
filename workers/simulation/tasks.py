"""A job's task built: gymnasium's MuJoCo v5 environments, named by their ids, and tracking tasks (a
character imitating a clip), given whole as an ImitateSpec."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache
from typing import Any, cast

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

from workers.contract.motion import ImitateSpec
from workers.contract.policies.base import StateSize
from workers.contract.tasks import TaskSpec
from workers.simulation.lean import Step, lean_step
from workers.simulation.motion import imitate

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION  # the physics state that travels in jobs


@lru_cache(maxsize=1)
def task_ids() -> tuple[str, ...]:
    """Every registered gymnasium MuJoCo v5 env id."""
    return tuple(
        sorted(
            env_id
            for env_id, spec in gym.envs.registry.items()
            if isinstance(spec.entry_point, str)
            and spec.entry_point.startswith("gymnasium.envs.mujoco")
            and env_id.endswith("-v5")
        )
    )


@dataclass(frozen=True)
class TaskInfo:
    obs_dim: int
    act_dim: int
    act_low: np.ndarray
    act_high: np.ndarray
    max_episode_steps: int
    frame_dt: float  # simulated seconds per env step
    tracked: bool  # a tracking task: it has a reference, and its results carry tracking rows
    root_body: int  # the body a view follows (a tracking task's character's root; else the first body)
    state: StateSize  # of its physics state


class Task:
    """One environment instance, stepped without gymnasium's wrappers.

    Rollouts call `step`, which is `env.unwrapped`'s step, or its lean equivalent
    (workers/simulation/lean.py) where there is one (`lean`), and count the time limit themselves:
    the wrappers add per-step Python calls and checks that a validated policy does not need. A
    tracking task has a `reference` (the clip it follows); other tasks have none.
    """

    env: MujocoEnv | imitate.Imitation
    step: Step
    lean: bool
    substeps: int  # physics steps per control step
    reference: imitate.Imitation | None = None

    def __init__(self, spec: TaskSpec):
        if isinstance(spec, ImitateSpec):
            self.task_id = spec.label
            self.env = self.reference = env = imitate.from_spec(spec)
            self.step, self.lean, self.substeps = env.step, False, env.substeps
            self.info = TaskInfo(
                obs_dim=env.obs_dim,
                act_dim=env.act_dim,
                act_low=np.full(env.act_dim, -imitate.ACTION_BOUND),
                act_high=np.full(env.act_dim, imitate.ACTION_BOUND),
                max_episode_steps=env.max_episode_steps,
                frame_dt=env.dt,
                tracked=True,
                root_body=env.character.root_body,
                state=StateSize(env.model.nq, env.model.nv, env.model.na),
            )
            return
        if spec not in task_ids():
            raise ValueError(f"unknown task {spec!r}")
        wrapped = gym.make(spec)
        self.task_id = spec
        self.env = cast(MujocoEnv, wrapped.unwrapped)
        lean = lean_step(self.env)
        self.step, self.lean = lean or self.env.step, lean is not None
        self.substeps = int(self.env.frame_skip)
        box = cast(gym.spaces.Box, self.env.action_space)
        assert wrapped.spec is not None and wrapped.spec.max_episode_steps is not None
        self.info = TaskInfo(
            obs_dim=int(np.prod(self.env.observation_space.shape or ())),
            act_dim=int(np.prod(box.shape)),
            act_low=np.asarray(box.low, dtype=np.float64),
            act_high=np.asarray(box.high, dtype=np.float64),
            max_episode_steps=int(wrapped.spec.max_episode_steps),
            frame_dt=float(self.env.dt),
            tracked=False,
            root_body=1,
            state=StateSize(self.env.model.nq, self.env.model.nv, self.env.model.na),
        )

    def deviation_from(self, point: np.ndarray) -> np.ndarray:
        """The physics state now less `point` (qpos, qvel, act) in MuJoCo's tangent space."""
        model, data = self.env.model, self.env.data
        nq, nv = model.nq, model.nv
        dq = np.empty(nv)
        mujoco.mj_differentiatePos(model, dq, 1.0, point[:nq], data.qpos)
        return np.concatenate([dq, data.qvel - point[nq : nq + nv], data.act - point[nq + nv :]])

    def move_to(self, start: np.ndarray, dx: np.ndarray) -> None:
        """Set the physics state to integration state `start` moved by `dx` in the tangent space
        (deviation_from's inverse; kinematics not computed)."""
        model, data = self.env.model, self.env.data
        nv = model.nv
        mujoco.mj_setState(model, data, start, STATE_SPEC)
        mujoco.mj_integratePos(model, data.qpos, dx[:nv], 1.0)
        data.qvel[:] += dx[nv : 2 * nv]
        data.act[:] += dx[2 * nv :]

    def observe(self) -> np.ndarray:
        """The observation of the physics state now, as a reset or a step returns it."""
        mujoco.mj_forward(self.env.model, self.env.data)
        if self.reference is not None:
            return self.reference.observation()
        return cast(Any, self.env)._get_obs()  # what gymnasium's v5 MuJoCo envs' reset and step return

    def control_step(self) -> int:
        """Control steps since the episode's reset (a tracking task's: since the clip's start)."""
        if self.reference is not None:
            return self.reference.control_step()
        return int(self.env.data.time / self.info.frame_dt + 0.5)

    def target(self) -> np.ndarray:
        """The (qpos, qvel, act) a trajectory optimizer drives the state towards now: a tracking
        task's reference state, else the model's reference configuration at rest."""
        model = self.env.model
        if self.reference is not None:
            ghost = self.reference.ghost
            return np.concatenate([ghost.qpos, ghost.qvel, np.zeros(model.na)])
        return np.concatenate([model.qpos0, np.zeros(model.nv + model.na)])

    def controls(self, action: np.ndarray) -> np.ndarray:
        """The actuator controls a step from the state now applies for `action` (a tracking task's:
        the reference's PD targets plus the action)."""
        return action if self.reference is None else self.reference.controls(action)


def state_size(task: Task) -> int:
    return mujoco.mj_stateSize(task.env.model, STATE_SPEC)


@cache
def task_info(spec: TaskSpec) -> TaskInfo:
    task = Task(spec)
    task.env.close()
    return task.info
