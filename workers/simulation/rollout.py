"""Episodes of a policy in a MuJoCo task: returns, lengths, observation statistics, recordings."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from workers.contract.kinds import Evaluated, Recorded
from workers.contract.policies.base import Actor
from workers.simulation.motion.imitate import Imitation
from workers.simulation.tasks import Task


def run_episode(
    task: Task, policy: Actor, seed: int, obs_buffer: np.ndarray, on_frame: Callable[[int], None] | None = None
) -> tuple[float, int]:
    """One episode from `reset(seed=seed)` to termination, truncation or the time limit.

    Observations the policy saw are written to `obs_buffer` rows [0, length); `on_frame(i)` is
    called after the reset (i = 0) and after each step i.
    """
    obs, _ = task.env.reset(seed=int(seed), options=policy.reset_options)
    total, max_steps = 0.0, min(task.info.max_episode_steps, policy.horizon or task.info.max_episode_steps)
    if on_frame is not None:
        on_frame(0)
    for t in range(max_steps):
        obs_buffer[t] = obs
        obs, reward, terminated, truncated, _ = task.step(policy(obs))
        total += float(reward)
        if on_frame is not None:
            on_frame(t + 1)
        if terminated or truncated:  # truncated: a clip that does not loop has ended
            return total, t + 1
    return total, max_steps


def record_episode(task: Task, policy: Actor, seed: int) -> Recorded:
    """One episode's poses per frame from the reset on, and on a tracking task the reference's and
    the tracking errors."""
    env = task.env
    tracked = isinstance(env, Imitation)
    frames, bodies = task.info.max_episode_steps + 1, env.model.nbody
    xpos, xquat = np.empty((frames, bodies, 3)), np.empty((frames, bodies, 4))
    ghost = (frames, bodies) if tracked else (0, 0)
    ghost_xpos, ghost_xquat, errors = np.empty((*ghost, 3)), np.empty((*ghost, 4)), np.empty((ghost[0], 3))

    def frame(i: int) -> None:
        xpos[i], xquat[i] = env.data.xpos, env.data.xquat
        if isinstance(env, Imitation):
            ghost_xpos[i], ghost_xquat[i] = env.ghost.xpos, env.ghost.xquat
            errors[i] = env.errors

    total, length = run_episode(task, policy, seed, np.empty((frames, task.info.obs_dim)), frame)
    kept = slice(0, length + 1 if tracked else 0)
    return Recorded(
        episode_return=float(total),
        frame_dt=task.info.frame_dt,
        xpos=xpos[: length + 1],
        xquat=xquat[: length + 1],
        ghost_xpos=ghost_xpos[kept],
        ghost_xquat=ghost_xquat[kept],
        errors=errors[kept],
    )


def evaluate(task: Task, policy: Actor, seeds: np.ndarray) -> Evaluated:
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
