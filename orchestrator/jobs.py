"""Between an algorithm's requests and the wire: batching requests into jobs, replies into results.

Requests of one iteration that share what a job holds once (policy parameters for a collection,
the normalizer for both kinds) can go out together; each comes back as its own row, so how they
are batched never changes a number.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from algorithms.base import Collect, Collected, Evaluate, Evaluated, SlotStart
from orchestrator.sweep import TrialConfig
from workers import protocol


def _evaluate_job(job_id: str, config: TrialConfig, chunk: list[Evaluate]) -> protocol.RolloutJob:
    return protocol.RolloutJob(
        job_id=job_id,
        task=config.task,
        policy=config.policy,
        params=np.stack([r.params for r in chunk]),
        obs_mean=chunk[0].obs_mean,
        obs_std=chunk[0].obs_std,
        seeds=np.stack([r.seeds for r in chunk]),
    )


def _evaluated(result: protocol.RolloutResult) -> list[Evaluated]:
    return [
        Evaluated(result.returns[i], result.lengths[i], int(result.obs_count[i]), result.obs_mean[i], result.obs_m2[i])
        for i in range(result.returns.shape[0])
    ]


def _collect_job(job_id: str, config: TrialConfig, chunk: list[Collect]) -> protocol.CollectJob:
    first, starts = chunk[0], [r.start for r in chunk]
    physics = [s.physics for s in starts if s.started]
    state_size = physics[0].shape[0] if physics else 0
    return protocol.CollectJob(
        job_id=job_id,
        task=config.task,
        policy=config.policy,
        frames=first.frames,
        obs_clip=first.obs_clip,
        reset_seed=first.reset_seed,
        noise_seed=first.noise_seed,
        params=first.params,
        log_std=first.log_std,
        obs_mean=first.obs_mean,
        obs_std=first.obs_std,
        slots=np.array([r.slot for r in chunk], dtype=np.int64),
        started=np.array([s.started for s in starts], dtype=np.uint8),
        physics=np.stack([s.physics if s.started else np.zeros(state_size) for s in starts]),
        obs=np.stack([s.obs for s in starts]),
        steps=np.array([s.steps for s in starts], dtype=np.int64),
        episodes=np.array([s.episodes for s in starts], dtype=np.int64),
        episode_returns=np.array([s.episode_return for s in starts]),
    )


def _collected(result: protocol.Trajectories) -> list[Collected]:
    rows = []
    for i, episodes in enumerate(_episodes_of_rows(result)):
        mine = result.final_at[:, 0] == i
        rows.append(
            Collected(
                obs=result.obs[i],
                actions=result.actions[i],
                rewards=result.rewards[i],
                terminated=result.terminated[i].astype(bool),
                truncated=result.truncated[i].astype(bool),
                final_obs=result.final_obs[mine],
                final_steps=result.final_at[mine, 1],
                episode_returns=result.episode_returns[episodes],
                episode_lengths=result.episode_lengths[episodes],
                end=SlotStart(
                    True,
                    result.end_physics[i],
                    result.end_obs[i],
                    int(result.end_steps[i]),
                    int(result.end_episodes[i]),
                    float(result.end_episode_returns[i]),
                ),
            )
        )
    return rows


def _episodes_of_rows(result: protocol.Trajectories) -> list[slice]:
    """Completed episodes are listed row after row, one per episode end of each row."""
    counts = np.bincount(result.final_at[:, 0], minlength=result.obs.shape[0])
    edges = np.concatenate([[0], np.cumsum(counts)])
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def _same(a, b, scalars: tuple[str, ...], arrays: tuple[str, ...]) -> bool:
    return all(getattr(a, k) == getattr(b, k) for k in scalars) and all(
        np.array_equal(getattr(a, k), getattr(b, k)) for k in arrays
    )


@dataclass(frozen=True)
class JobKind:
    build: Callable  # (job id, trial config, requests) -> job message
    reply: type[protocol.Message]
    results: Callable  # reply -> one result per request, in order
    rows: Callable  # reply -> how many requests it answers
    shared: Callable  # (request, request) -> whether both can go in one job


JOB_KINDS: dict[type, JobKind] = {
    Evaluate: JobKind(
        _evaluate_job,
        protocol.RolloutResult,
        _evaluated,
        lambda reply: reply.returns.shape[0],
        lambda a, b: _same(a, b, (), ("obs_mean", "obs_std")),
    ),
    Collect: JobKind(
        _collect_job,
        protocol.Trajectories,
        _collected,
        lambda reply: reply.obs.shape[0],
        lambda a, b: _same(
            a, b, ("frames", "obs_clip", "reset_seed", "noise_seed"), ("params", "log_std", "obs_mean", "obs_std")
        ),
    ),
}
