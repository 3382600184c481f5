"""Episodes of a numpy policy in a MuJoCo task: returns, lengths and observation statistics."""

from __future__ import annotations

import numpy as np

from workers.contract.kinds import Evaluated
from workers.contract.policies import NumpyPolicy
from workers.contract.tasks import Task


def run_episode(
    task: Task,
    policy: NumpyPolicy,
    seed: int,
    obs_buffer: np.ndarray,
    poses: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[float, int]:
    """One episode from `reset(seed=seed)` to termination, truncation or the time limit.

    Observations the policy saw are written to `obs_buffer` rows [0, length); with `poses`
    (xpos and xquat buffers), every body's world pose to rows [0, length], after the reset first.
    """
    env = task.env
    obs, _ = env.reset(seed=int(seed))
    total, max_steps = 0.0, task.info.max_episode_steps
    if poses is not None:
        poses[0][0], poses[1][0] = env.data.xpos, env.data.xquat
    for t in range(max_steps):
        obs_buffer[t] = obs
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += float(reward)
        if poses is not None:
            poses[0][t + 1], poses[1][t + 1] = env.data.xpos, env.data.xquat
        if terminated or truncated:  # truncated: a clip that does not loop has ended
            return total, t + 1
    return total, max_steps


def record_episode(task: Task, policy: NumpyPolicy, seed: int) -> tuple[float, np.ndarray, np.ndarray]:
    """(return, xpos, xquat) of one episode, poses per frame from the reset on."""
    frames, bodies = task.info.max_episode_steps + 1, task.env.model.nbody
    xpos, xquat = np.empty((frames, bodies, 3)), np.empty((frames, bodies, 4))
    total, length = run_episode(task, policy, seed, np.empty((frames, task.info.obs_dim)), (xpos, xquat))
    return total, xpos[: length + 1], xquat[: length + 1]


def evaluate(task: Task, policy: NumpyPolicy, seeds: np.ndarray) -> Evaluated:
    """One episode per seed, in order."""
    max_steps, obs_dim = task.info.max_episode_steps, task.info.obs_dim
    returns = np.zeros(len(seeds))
    lengths = np.zeros(len(seeds), dtype=np.int64)
    observations = np.empty((len(seeds) * max_steps, obs_dim))
    used = 0
    for i, seed in enumerate(seeds):
        returns[i], lengths[i] = run_episode(task, policy, seed, observations[used:])
        used += lengths[i]
    seen = observations[:used]
    mean = seen.mean(axis=0)
    return Evaluated(
        returns=returns, lengths=lengths, obs_count=int(used), obs_mean=mean, obs_m2=((seen - mean) ** 2).sum(axis=0)
    )
