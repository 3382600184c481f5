"""PPO collection: slots that continue exactly across jobs, whoever runs them."""

from __future__ import annotations

import numpy as np

from workers.contract import wire
from workers.contract.kinds import Collect, SlotState
from workers.contract.policies import num_params
from workers.contract.policies.mlp import MlpPolicy
from workers.simulation.handlers import JobRunner
from workers.simulation.tasks import Task, state_size

POLICY = MlpPolicy(hidden=[16])


def collect_job(
    job_id: str,
    slots: list[int],
    frames: int,
    previous: wire.Reply | None = None,
    task: str = "Hopper-v5",
    noise_seed: int = 5,
) -> wire.Job:
    t = Task(task)
    info = t.info
    rng = np.random.default_rng(0)
    fresh = SlotState(
        started=False,
        physics=np.zeros(state_size(t)),
        obs=np.zeros(info.obs_dim),
        steps=0,
        episodes=0,
        episode_return=0.0,
    )
    starts = [fresh] * len(slots) if previous is None else [r.end for r in previous.results]
    params = rng.normal(scale=0.3, size=num_params(POLICY, info.obs_dim, info.act_dim))
    requests = tuple(
        Collect(
            slot=slot,
            frames=frames,
            params=params,
            log_std=np.full(info.act_dim, -0.5),
            obs_mean=np.zeros(info.obs_dim),
            obs_std=np.ones(info.obs_dim),
            obs_clip=10.0,
            reset_seed=1,
            noise_seed=noise_seed,
            start=start,
        )
        for slot, start in zip(slots, starts)
    )
    return wire.Job(job_id=job_id, task=task, policy=POLICY, requests=requests)


def assert_same(a, b) -> None:
    from tests.test_protocol import assert_same as same_parts

    same_parts(a.results, b.results)


def test_trajectories_are_valid_messages_with_episode_ends_marked():
    job = collect_job("a", [0, 1], 300)
    reply = JobRunner("here").run(job)
    decoded = wire.decode(wire.encode(reply), wire.Reply, Collect)
    assert_same(decoded, reply)
    for slot in reply.results:
        ended = slot.terminated | slot.truncated
        assert ended.sum() == len(slot.episode_returns) == len(slot.final_obs) > 0  # a random Hopper falls quickly
        assert slot.obs.shape == (300, 11) and slot.actions.shape == (300, 3)
        assert slot.end.episodes == 1 + ended.sum()


def test_a_slot_continues_exactly_on_another_worker():
    first = JobRunner("a").run(collect_job("a", [0, 1], 150))
    continued_here = JobRunner("a")
    continued_here.run(collect_job("a", [0, 1], 150))  # the same runner, its env left mid-episode
    second_here = continued_here.run(collect_job("b", [0, 1], 150, previous=first, noise_seed=6))
    second_elsewhere = JobRunner("b").run(collect_job("b", [0, 1], 150, previous=first, noise_seed=6))
    assert_same(second_here, second_elsewhere)


def test_slots_do_not_depend_on_how_they_are_grouped_into_jobs():
    together = JobRunner("a").run(collect_job("ab", [3, 4], 200)).results[1]
    alone = JobRunner("b").run(collect_job("b", [4], 200)).results[0]
    assert np.array_equal(together.obs, alone.obs)
    assert np.array_equal(together.actions, alone.actions)
    assert np.array_equal(together.end.physics, alone.end.physics)
