"""gymnasium's MuJoCo v5 steps without their per-step Python, for the tasks rollouts run most.

Each step here is gymnasium's `step` for one task class, with the same arithmetic in the same
order, so it returns the same bits (tests/test_lean.py compares them on every v5 task). What it
leaves out is what a rollout does not use:
- the action-shape check (a job's policy is checked against its task once, before any step);
- `mj_rnePostConstraint` (it computes cacc, cfrc_int, cfrc_ext, which none of these tasks reads
  and the next mj_step recomputes);
- the info dict;
- the generic helpers (`state_vector`, `flatten`, properties that recompute `dt`).

Options come from the environment itself, so a task made with other arguments steps as it was
made. A task without a lean step here (Ant, Humanoid, HumanoidStandup, Pusher, Reacher: their
observations need contact forces or more) keeps gymnasium's step: `lean_step` returns None.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
from gymnasium.envs.mujoco.hopper_v5 import HopperEnv
from gymnasium.envs.mujoco.inverted_double_pendulum_v5 import InvertedDoublePendulumEnv
from gymnasium.envs.mujoco.inverted_pendulum_v5 import InvertedPendulumEnv
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.envs.mujoco.swimmer_v5 import SwimmerEnv
from gymnasium.envs.mujoco.walker2d_v5 import Walker2dEnv

Step = Callable[[np.ndarray], tuple[np.ndarray, Any, bool, bool, dict]]


def lean_step(env: MujocoEnv) -> Step | None:
    make = _STEPS.get(type(env))
    return make(env) if make is not None else None


def _simulate(env: Any) -> Callable[[np.ndarray], None]:
    model, data, frames = env.model, env.data, env.frame_skip

    def simulate(action: np.ndarray) -> None:
        data.ctrl[:] = action
        mujoco.mj_step(model, data, nstep=frames)

    return simulate


def _upright(env: Any, healthy: Callable[[list[float], list[float]], bool]) -> Step:
    """Hopper and Walker2d: forward speed plus a reward while `healthy(qpos, qvel)`, less the
    control cost; terminated once not healthy.

    Their dozen state entries are read out as Python floats once per step: elementwise NumPy calls
    on arrays this small cost ~1-5 us each, and took Hopper's step 34 us beside 89 us of physics
    (16 us now; docs/performance.md). Python floats are float64 and the operations are the same,
    so are the bits."""
    simulate, qpos, qvel, dt = _simulate(env), env.data.qpos, env.data.qvel, env.dt
    forward, ctrl_cost, healthy_reward = env._forward_reward_weight, env._ctrl_cost_weight, env._healthy_reward
    terminate, skip = env._terminate_when_unhealthy, 1 if env._exclude_current_positions_from_observation else 0

    def step(action: np.ndarray) -> tuple[np.ndarray, Any, bool, bool, dict]:
        before = float(qpos[0])
        simulate(action)
        position, velocity = qpos.tolist(), qvel.tolist()
        x_velocity = (position[0] - before) / dt
        # np.clip(qvel, -10, 10), NaN kept as NaN
        clipped = [-10.0 if v < -10.0 else 10.0 if v > 10.0 else v for v in velocity]
        observation = np.array(position[skip:] + clipped)
        ok = healthy(position, velocity)
        reward = (forward * x_velocity + ok * healthy_reward) - ctrl_cost * np.square(action).sum()
        return observation, reward, (not ok) and terminate, False, {}

    return step


def _hopper(env: Any) -> Step:
    (min_state, max_state), (min_z, max_z) = env._healthy_state_range, env._healthy_z_range
    min_angle, max_angle = env._healthy_angle_range

    def healthy(qpos: list[float], qvel: list[float]) -> bool:
        # all of state_vector()[2:] strictly inside the range: NaN is not
        ok = all(min_state < v < max_state for v in qpos[2:]) and all(min_state < v < max_state for v in qvel)
        return ok and min_z < qpos[1] < max_z and min_angle < qpos[2] < max_angle

    return _upright(env, healthy)


def _walker2d(env: Any) -> Step:
    (min_z, max_z), (min_angle, max_angle) = env._healthy_z_range, env._healthy_angle_range
    return _upright(env, lambda qpos, qvel: min_z < qpos[1] < max_z and min_angle < qpos[2] < max_angle)


def _runner(env: Any, skip_if_excluded: int) -> Step:
    """HalfCheetah and Swimmer: forward speed less the control cost, never terminated."""
    simulate, qpos, qvel, dt = _simulate(env), env.data.qpos, env.data.qvel, env.dt
    forward, ctrl_cost = env._forward_reward_weight, env._ctrl_cost_weight
    skip = skip_if_excluded if env._exclude_current_positions_from_observation else 0

    def step(action: np.ndarray) -> tuple[np.ndarray, Any, bool, bool, dict]:
        before = qpos[0]
        simulate(action)
        x_velocity = (qpos[0] - before) / dt
        observation = np.concatenate((qpos[skip:], qvel))
        return observation, forward * x_velocity - ctrl_cost * np.sum(np.square(action)), False, False, {}

    return step


def _inverted_pendulum(env: Any) -> Step:
    simulate, qpos, qvel = _simulate(env), env.data.qpos, env.data.qvel

    def step(action: np.ndarray) -> tuple[np.ndarray, Any, bool, bool, dict]:
        simulate(action)
        observation = np.concatenate((qpos, qvel))
        terminated = bool(not np.isfinite(observation).all() or (np.abs(observation[1]) > 0.2))
        return observation, int(not terminated), terminated, False, {}

    return step


def _inverted_double_pendulum(env: Any) -> Step:
    simulate, data, healthy_reward = _simulate(env), env.data, env._healthy_reward
    qpos, qvel, site_xpos, constraint = data.qpos, data.qvel, data.site_xpos, data.qfrc_constraint

    def step(action: np.ndarray) -> tuple[np.ndarray, Any, bool, bool, dict]:
        simulate(action)
        x, _, y = site_xpos[0]
        angles = qpos[1:]
        observation = np.concatenate(
            (qpos[:1], np.sin(angles), np.cos(angles), np.clip(qvel, -10, 10), np.clip(constraint[:1], -10, 10))
        )
        terminated = bool(y <= 1)
        v1, v2 = qvel[1:3]
        dist_penalty = 0.01 * x**2 + (y - 2) ** 2
        vel_penalty = 1e-3 * v1**2 + 5e-3 * v2**2
        reward = healthy_reward * int(not terminated) - dist_penalty - vel_penalty
        return observation, reward, terminated, False, {}

    return step


_STEPS: dict[type, Callable[[Any], Step]] = {
    HopperEnv: _hopper,
    Walker2dEnv: _walker2d,
    HalfCheetahEnv: lambda env: _runner(env, 1),
    SwimmerEnv: lambda env: _runner(env, 2),
    InvertedPendulumEnv: _inverted_pendulum,
    InvertedDoublePendulumEnv: _inverted_double_pendulum,
}
