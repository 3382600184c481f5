"""Episodes of a policy in a MuJoCo task: returns, lengths, observation statistics, recordings."""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from workers.contract.kinds import WIDTH, Evaluated, Recorded, Visited
from workers.contract.policies.base import Actor
from workers.simulation.motion.imitate import episode_row
from workers.simulation.tasks import STATE_SPEC, Task, state_size


def run_episode(
    task: Task, policy: Actor, seed: int, obs_buffer: np.ndarray, on_frame: Callable[[int], None] | None = None
) -> tuple[float, int, np.ndarray]:
    """One episode from `reset(seed=seed)` to termination, truncation or the time limit: its return,
    length and, on a tracking task, its tracking row (empty on others).

    Observations the policy saw are written to `obs_buffer` rows [0, length); `on_frame(i)` is
    called after the reset (i = 0) and after each step i.
    """
    imitation = task.reference
    obs, _ = task.env.reset(seed=int(seed), options=policy.reset_options)
    total, max_steps = 0.0, min(task.info.max_episode_steps, policy.horizon or task.info.max_episode_steps)
    sums = np.zeros(0 if imitation is None else WIDTH)
    if on_frame is not None:
        on_frame(0)
    length = max_steps
    for t in range(max_steps):
        obs_buffer[t] = obs
        obs, reward, terminated, truncated, _ = task.step(policy(obs))
        total += float(reward)
        if imitation is not None:
            sums += imitation.tracking
        if on_frame is not None:
            on_frame(t + 1)
        if terminated or truncated:  # truncated: a clip that does not loop has ended
            length = t + 1
            break
    return total, length, sums if imitation is None else episode_row(sums, length)


def record_episode(task: Task, policy: Actor, seed: int) -> Recorded:
    """One episode's poses per frame from the reset on, and on a tracking task the reference's and
    the tracking rows."""
    env, reference = task.env, task.reference
    tracked = reference is not None
    frames, bodies = task.info.max_episode_steps + 1, env.model.nbody
    xpos, xquat = np.empty((frames, bodies, 3)), np.empty((frames, bodies, 4))
    ghost = (frames, bodies) if tracked else (0, 0)
    ghost_xpos, ghost_xquat, tracking = np.empty((*ghost, 3)), np.empty((*ghost, 4)), np.empty((ghost[0], WIDTH))
    start_time = 0.0

    def frame(i: int) -> None:
        nonlocal start_time
        xpos[i], xquat[i] = env.data.xpos, env.data.xquat
        if i == 0:
            start_time = float(env.data.time)
        if reference is not None:
            ghost_xpos[i], ghost_xquat[i], tracking[i] = reference.ghost.xpos, reference.ghost.xquat, reference.tracking

    total, length, _ = run_episode(task, policy, seed, np.empty((frames, task.info.obs_dim)), frame)
    kept = slice(0, length + 1 if tracked else 0)
    return Recorded(
        episode_return=float(total),
        frame_dt=task.info.frame_dt,
        start_time=start_time,
        xpos=xpos[: length + 1],
        xquat=xquat[: length + 1],
        ghost_xpos=ghost_xpos[kept],
        ghost_xquat=ghost_xquat[kept],
        tracking=tracking[kept],
    )


def evaluate(task: Task, policy: Actor, seeds: np.ndarray) -> Evaluated:
    """One episode per seed, in order."""
    episodes, _, _ = _episodes(task, policy, seeds, every=0)
    return episodes


def visit(task: Task, policy: Actor, seeds: np.ndarray, every: int) -> Visited:
    """One episode per seed, in order, keeping every `every`-th step's state and observation."""
    episodes, states, obs = _episodes(task, policy, seeds, every)
    return Visited(episodes=episodes, states=states, obs=obs)


def _episodes(task: Task, policy: Actor, seeds: np.ndarray, every: int) -> tuple[Evaluated, np.ndarray, np.ndarray]:
    """The episodes, and every `every`-th state the policy acted from with its observation (0: none)."""
    max_steps, obs_dim = task.info.max_episode_steps, task.info.obs_dim
    model, data = task.env.model, task.env.data
    returns = np.zeros(len(seeds))
    lengths = np.zeros(len(seeds), dtype=np.int64)
    observations = np.empty((len(seeds) * max_steps, obs_dim))
    rows, states, kept = [], [], []
    used = 0

    def frame(i: int) -> None:
        if i % every == 0:
            states.append(np.empty(state_size(task)))
            mujoco.mj_getState(model, data, states[-1], STATE_SPEC)
            kept.append(used + i)

    for i, seed in enumerate(seeds):
        returns[i], lengths[i], row = run_episode(task, policy, seed, observations[used:], frame if every else None)
        if kept and kept[-1] == used + lengths[i]:  # the state after the last step: nothing acted from it
            states.pop()
            kept.pop()
        rows.append(row)
        used += lengths[i]
    seen = observations[:used]
    mean = seen.mean(axis=0)
    episodes = Evaluated(
        returns=returns,
        lengths=lengths,
        obs_count=int(used),
        obs_mean=mean,
        obs_m2=((seen - mean) ** 2).sum(axis=0),
        tracking=np.array(rows).reshape(-1, WIDTH),  # (0, WIDTH) off tracking tasks, whose rows are empty
    )
    return episodes, np.array(states).reshape(len(states), state_size(task)), observations[kept]
