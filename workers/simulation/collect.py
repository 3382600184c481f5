"""On-policy collection for PPO: environment slots that continue across jobs.

A slot is one copy of the task. Between jobs its whole state travels with the job (MuJoCo's
integration state, the current observation, the step count, return and, on a tracking task,
tracking sums of the episode in progress, how many episodes it has started), so any worker can
continue any slot exactly where the last one stopped, and a batch's numbers do not depend on which
worker ran which slot. A new episode in a slot resets with a seed derived from (reset_seed, slot,
episode number); actions are sampled around the policy's mean with noise from (noise_seed, slot).
"""

from __future__ import annotations

import mujoco
import numpy as np

from workers.contract.kinds import WIDTH, Collected, SlotState
from workers.contract.policies.base import Actor
from workers.simulation.motion.imitate import episode_row
from workers.simulation.tasks import STATE_SPEC, Task, state_size


def episode_seed(reset_seed: int, slot: int, episode: int) -> int:
    return int(np.random.SeedSequence([reset_seed, slot, episode]).generate_state(1)[0])


def run_slot(
    task: Task,
    policy: Actor,
    log_std: np.ndarray,
    start: SlotState,
    slot: int,
    frames: int,
    reset_seed: int,
    noise_seed: int,
) -> Collected:
    env, info = task.env, task.info
    imitation = task.reference
    rng = np.random.default_rng([noise_seed, slot])
    std = np.exp(log_std)
    episode, steps, episode_return, sums = start.episodes, start.steps, start.episode_return, start.tracking.copy()
    if start.started:
        mujoco.mj_setState(env.model, env.data, start.physics, STATE_SPEC)
        obs = start.obs
    else:
        obs, _ = env.reset(seed=episode_seed(reset_seed, slot, episode))
        episode, steps, episode_return, sums = episode + 1, 0, 0.0, np.zeros(0 if imitation is None else WIDTH)
    obs_buf = np.empty((frames, info.obs_dim))
    act_buf = np.empty((frames, info.act_dim))
    rewards = np.empty(frames)
    terminated = np.zeros(frames, dtype=bool)
    truncated = np.zeros(frames, dtype=bool)
    finals, final_steps, returns, lengths, rows = [], [], [], [], []
    for t in range(frames):
        action = policy(obs) + std * rng.standard_normal(info.act_dim)
        obs_buf[t], act_buf[t] = obs, action
        obs, reward, term, trunc, _ = task.step(np.clip(action, info.act_low, info.act_high))
        rewards[t] = reward
        steps += 1
        episode_return += float(reward)
        if imitation is not None:
            sums += imitation.tracking
        if term or trunc or steps >= info.max_episode_steps:
            terminated[t], truncated[t] = term, not term
            finals.append(obs)
            final_steps.append(t)
            returns.append(episode_return)
            lengths.append(steps)
            if imitation is not None:
                rows.append(episode_row(sums, steps))
            obs, _ = env.reset(seed=episode_seed(reset_seed, slot, episode))
            episode, steps, episode_return, sums = episode + 1, 0, 0.0, np.zeros_like(sums)
    physics = np.empty(state_size(task))
    mujoco.mj_getState(env.model, env.data, physics, STATE_SPEC)
    return Collected(
        obs=obs_buf,
        actions=act_buf,
        rewards=rewards,
        terminated=terminated,
        truncated=truncated,
        final_obs=np.array(finals).reshape(len(finals), info.obs_dim),
        final_steps=np.array(final_steps, dtype=np.int64),
        episode_returns=np.array(returns),
        episode_lengths=np.array(lengths, dtype=np.int64),
        tracking=np.array(rows).reshape(len(rows), WIDTH),
        end=SlotState(
            started=True,
            physics=physics,
            obs=np.array(obs, dtype=np.float64),
            steps=steps,
            episodes=episode,
            episode_return=float(episode_return),
            tracking=sums,
        ),
    )
