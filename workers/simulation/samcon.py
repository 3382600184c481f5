"""samcon's and mpc's window: one sample of actions simulated from a kept state."""

from __future__ import annotations

import mujoco
import numpy as np

from workers.contract.kinds import WIDTH
from workers.contract.motion import FROM_CLIP_START
from workers.contract.planning import Simulate, Simulated
from workers.simulation.tasks import STATE_SPEC, Task, state_size


def simulate_window(task: Task, request: Simulate) -> Simulated:
    env, info, reference = task.env, task.info, task.reference
    start = request.start
    if len(start):
        mujoco.mj_setState(env.model, env.data, start, STATE_SPEC)
    else:
        env.reset(seed=request.seed, options=None if reference is None else FROM_CLIP_START)
        start = np.empty(state_size(task))
        mujoco.mj_getState(env.model, env.data, start, STATE_SPEC)
    actions = np.clip(request.sample(), info.act_low, info.act_high)
    window = len(actions)
    rows = window if reference is not None else 0  # another task's results carry no tracking rows
    tracking = np.zeros((rows, WIDTH))
    cost = reward = 0.0
    ended = False
    steps = window
    for k in range(window):
        _, r, terminated, truncated, _ = task.step(actions[k])
        cost, reward = cost + 1.0 - r, reward + r
        if reference is not None:
            tracking[k] = reference.tracking
        if terminated:  # a fall costs the window's remaining steps in full
            ended, cost, steps = True, cost + window - k - 1, k + 1
            break
        # a clip that does not loop has ended, or a gymnasium task's time limit has come
        if truncated or (reference is None and task.control_step() >= info.max_episode_steps):
            steps = k + 1
            break
    end = np.empty(state_size(task))
    mujoco.mj_getState(env.model, env.data, end, STATE_SPEC)
    if not np.isfinite(end).all():  # failed physics: a fall where it started, every step failed
        end, ended, cost, reward, steps = start, True, float(window), 0.0, window
        tracking = np.zeros((rows, WIDTH))
        tracking[:, -1] = 1.0
    tracking = tracking[:steps]
    return Simulated(actions=actions[:steps], cost=cost, reward=reward, tracking=tracking, ended=ended, end=end)
