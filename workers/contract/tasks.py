"""The tasks workers can run: gymnasium's MuJoCo v5 environments."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache
from typing import cast

import gymnasium as gym
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv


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


class Task:
    """One environment instance, stepped without gymnasium's wrappers.

    Rollouts step `env.unwrapped` and count the time limit themselves: the wrappers add per-step
    Python calls and checks that a validated policy does not need.
    """

    def __init__(self, task_id: str):
        if task_id not in task_ids():
            raise ValueError(f"unknown task {task_id!r}")
        wrapped = gym.make(task_id)
        self.task_id = task_id
        self.env = cast(MujocoEnv, wrapped.unwrapped)
        box = cast(gym.spaces.Box, self.env.action_space)
        assert wrapped.spec is not None and wrapped.spec.max_episode_steps is not None
        self.info = TaskInfo(
            obs_dim=int(np.prod(self.env.observation_space.shape or ())),
            act_dim=int(np.prod(box.shape)),
            act_low=np.asarray(box.low, dtype=np.float64),
            act_high=np.asarray(box.high, dtype=np.float64),
            max_episode_steps=int(wrapped.spec.max_episode_steps),
            frame_dt=float(self.env.dt),
        )


@cache
def task_info(task_id: str) -> TaskInfo:
    task = Task(task_id)
    task.env.close()
    return task.info
