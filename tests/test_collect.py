"""PPO collection: slots that continue exactly across jobs, whoever runs them."""

from __future__ import annotations

import numpy as np

from workers import protocol
from workers.collect import state_size
from workers.policies import MlpPolicy, num_params
from workers.tasks import Task
from workers.worker import JobRunner

POLICY = MlpPolicy(hidden=[16])


def collect_job(
    job_id: str,
    slots: list[int],
    frames: int,
    previous: protocol.Trajectories | None = None,
    task: str = "Hopper-v5",
    noise_seed: int = 5,
) -> protocol.CollectJob:
    t = Task(task)
    info, n = t.info, len(slots)
    rng = np.random.default_rng(0)
    if previous is None:
        start = dict(
            started=np.zeros(n, np.uint8),
            physics=np.zeros((n, state_size(t))),
            obs=np.zeros((n, info.obs_dim)),
            steps=np.zeros(n, np.int64),
            episodes=np.zeros(n, np.int64),
            episode_returns=np.zeros(n),
        )
    else:
        start = dict(
            started=np.ones(n, np.uint8),
            physics=previous.end_physics,
            obs=previous.end_obs,
            steps=previous.end_steps,
            episodes=previous.end_episodes,
            episode_returns=previous.end_episode_returns,
        )
    return protocol.CollectJob(
        job_id=job_id,
        task=task,
        policy=POLICY,
        frames=frames,
        obs_clip=10.0,
        reset_seed=1,
        noise_seed=noise_seed,
        params=rng.normal(scale=0.3, size=num_params(POLICY, info.obs_dim, info.act_dim)),
        log_std=np.full(info.act_dim, -0.5),
        obs_mean=np.zeros(info.obs_dim),
        obs_std=np.ones(info.obs_dim),
        slots=np.array(slots, dtype=np.int64),
        **start,
    )


def assert_same(a: protocol.Trajectories, b: protocol.Trajectories) -> None:
    for name in protocol.Trajectories.ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_trajectories_are_valid_messages_with_episode_ends_marked():
    traj = JobRunner("here").collect(collect_job("a", [0, 1], 300))
    decoded = protocol.decode(protocol.encode(traj), protocol.Trajectories)
    assert_same(decoded, traj)
    ended = traj.terminated.astype(bool) | traj.truncated.astype(bool)
    assert ended.sum() == len(traj.episode_returns) == len(traj.final_obs) > 0  # a random Hopper falls quickly
    assert traj.obs.shape == (2, 300, 11) and traj.actions.shape == (2, 300, 3)
    assert (traj.end_episodes == 1 + ended.sum(axis=1)).all()


def test_a_slot_continues_exactly_on_another_worker():
    first = JobRunner("a").collect(collect_job("a", [0, 1], 150))
    continued_here = JobRunner("a")
    continued_here.collect(collect_job("a", [0, 1], 150))  # the same runner, its env left mid-episode
    second_here = continued_here.collect(collect_job("b", [0, 1], 150, previous=first, noise_seed=6))
    second_elsewhere = JobRunner("b").collect(collect_job("b", [0, 1], 150, previous=first, noise_seed=6))
    assert_same(second_here, second_elsewhere)


def test_slots_do_not_depend_on_how_they_are_grouped_into_jobs():
    together = JobRunner("a").collect(collect_job("ab", [3, 4], 200))
    alone = JobRunner("b").collect(collect_job("b", [4], 200))
    assert np.array_equal(together.obs[1], alone.obs[0])
    assert np.array_equal(together.actions[1], alone.actions[0])
    assert np.array_equal(together.end_physics[1], alone.end_physics[0])
