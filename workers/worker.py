"""A worker process: one Zenoh session, one queryable, one job at a time.

The worker declares its job queryable before its liveliness token, so the coordinator never sees
a member it cannot reach. Each query carries one encoded job; the reply is its result
(RolloutResult, Trajectories or Motion), or a JobError (sent with `reply_err`) that says why the job
could not run. Nothing received is executed or unpickled: `protocol.decode` validates every
message first.
"""

from __future__ import annotations

import os
import secrets
import signal
import socket
import sys
import threading
import time
import traceback

import numpy as np
import zenoh

from workers import protocol, session
from workers.collect import SlotState, run_slot, state_size
from workers.policies import NumpyPolicy, num_params, unflatten
from workers.rollout import evaluate, record_episode
from workers.tasks import Task


def new_worker_id() -> str:
    host = "".join(c if c.isalnum() or c == "-" else "-" for c in socket.gethostname())[:40]
    return f"{host}-{os.getpid()}-{secrets.token_hex(2)}"


class JobRunner:
    """Runs decoded jobs; keeps one environment per task between jobs."""

    def __init__(self, worker_id: str):
        self.worker_id = worker_id
        self._tasks: dict[str, Task] = {}

    def handle(self, payload: bytes) -> tuple[bool, bytes]:
        """(ok, encoded reply) for one request payload; never raises."""
        job_id = "?"
        try:
            job = protocol.decode(payload, protocol.RolloutJob, protocol.CollectJob, protocol.MotionJob)
            job_id = job.job_id
            run = {
                protocol.RolloutJob: self.evaluate,
                protocol.CollectJob: self.collect,
                protocol.MotionJob: self.motion,
            }
            result = run[type(job)](job)
            return True, protocol.encode(result)
        except protocol.ProtocolError as exc:
            reason = f"rejected message: {exc}"
        except Exception as exc:  # a failure inside the job goes back to the coordinator, not down
            reason = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"
        return False, protocol.encode(protocol.JobError(job_id=job_id, reason=reason[-4000:]))

    def _task(self, job: protocol.RolloutJob | protocol.CollectJob | protocol.MotionJob, n_params: int) -> Task:
        """The job's task, after checking the job's arrays fit it."""
        if job.task not in self._tasks:
            self._tasks[job.task] = Task(job.task)
        task = self._tasks[job.task]
        info = task.info
        expected = num_params(job.policy, info.obs_dim, info.act_dim)
        if n_params != expected or job.obs_mean.shape != (info.obs_dim,):
            raise ValueError(
                f"{job.task} with a {job.policy.type} policy needs {expected} parameters and "
                f"{info.obs_dim} normalizer entries, got {n_params} and {job.obs_mean.shape[0]}"
            )
        return task

    def evaluate(self, job: protocol.RolloutJob) -> protocol.RolloutResult:
        started = time.perf_counter()
        task = self._task(job, job.params.shape[1])
        info = task.info
        rows = []
        for theta, seeds in zip(job.params, job.seeds):
            arrays = unflatten(job.policy, info.obs_dim, info.act_dim, theta)
            rows.append(
                evaluate(task, NumpyPolicy(arrays, job.obs_mean, job.obs_std, info.act_low, info.act_high), seeds)
            )
        return protocol.RolloutResult(
            job_id=job.job_id,
            worker=self.worker_id,
            seconds=time.perf_counter() - started,
            returns=np.stack([r.returns for r in rows]),
            lengths=np.stack([r.lengths for r in rows]),
            obs_count=np.array([r.obs_count for r in rows], dtype=np.int64),
            obs_mean=np.stack([r.obs_mean for r in rows]),
            obs_m2=np.stack([r.obs_m2 for r in rows]),
        )

    def motion(self, job: protocol.MotionJob) -> protocol.Motion:
        started = time.perf_counter()
        task = self._task(job, job.params.shape[0])
        info = task.info
        arrays = unflatten(job.policy, info.obs_dim, info.act_dim, job.params)
        clip = job.obs_clip or None
        policy = NumpyPolicy(arrays, job.obs_mean, job.obs_std, info.act_low, info.act_high, obs_clip=clip)
        episode_return, xpos, xquat = record_episode(task, policy, job.seed)
        return protocol.Motion(
            job_id=job.job_id,
            worker=self.worker_id,
            seconds=time.perf_counter() - started,
            episode_return=episode_return,
            frame_dt=task.info.frame_dt,
            xpos=xpos,
            xquat=xquat,
        )

    def collect(self, job: protocol.CollectJob) -> protocol.Trajectories:
        started = time.perf_counter()
        task = self._task(job, job.params.shape[0])
        info = task.info
        if job.log_std.shape != (info.act_dim,) or (job.started.any() and job.physics.shape[1] != state_size(task)):
            raise ValueError(f"{job.task} needs {info.act_dim} log_std entries and {state_size(task)}-long states")
        arrays = unflatten(job.policy, info.obs_dim, info.act_dim, job.params)
        policy = NumpyPolicy(arrays, job.obs_mean, job.obs_std, obs_clip=job.obs_clip)
        runs = [
            run_slot(
                task,
                policy,
                job.log_std,
                SlotState(bool(started_), physics, obs, int(steps), int(episodes), float(ret)),
                int(slot),
                job.frames,
                job.reset_seed,
                job.noise_seed,
            )
            for slot, started_, physics, obs, steps, episodes, ret in zip(
                job.slots, job.started, job.physics, job.obs, job.steps, job.episodes, job.episode_returns
            )
        ]
        final_at = [(row, t) for row, run in enumerate(runs) for t in run.final_steps]
        return protocol.Trajectories(
            job_id=job.job_id,
            worker=self.worker_id,
            seconds=time.perf_counter() - started,
            obs=np.stack([r.obs for r in runs]),
            actions=np.stack([r.actions for r in runs]),
            rewards=np.stack([r.rewards for r in runs]),
            terminated=np.stack([r.terminated for r in runs]),
            truncated=np.stack([r.truncated for r in runs]),
            final_obs=np.concatenate([r.final_obs for r in runs]),
            final_at=np.array(final_at, dtype=np.int64).reshape(len(final_at), 2),
            episode_returns=np.concatenate([r.episode_returns for r in runs]),
            episode_lengths=np.concatenate([r.episode_lengths for r in runs]),
            end_physics=np.stack([r.end.physics for r in runs]),
            end_obs=np.stack([r.end.obs for r in runs]),
            end_steps=np.array([r.end.steps for r in runs], dtype=np.int64),
            end_episodes=np.array([r.end.episode for r in runs], dtype=np.int64),
            end_episode_returns=np.array([r.end.episode_return for r in runs]),
        )


def open_session(connect: list[str], wait_s: float) -> zenoh.Session:
    """Connect as a client, retrying while the coordinator is not up yet."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return zenoh.open(session.config("client", connect=connect))
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _exit_with_parent(parent_pid: int) -> None:
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, daemon=True).start()


def _raise_on_term(signum, frame):
    raise SystemExit(0)


def serve(connect: list[str], *, wait_s: float, parent_pid: int | None = None) -> None:
    signal.signal(signal.SIGTERM, _raise_on_term)
    if parent_pid is not None:
        _exit_with_parent(parent_pid)
    worker_id = new_worker_id()
    runner = JobRunner(worker_id)
    zsession = open_session(connect, wait_s)
    token = None
    try:
        queryable = zsession.declare_queryable(session.job_key(worker_id), zenoh.handlers.FifoChannel(16))
        token = zsession.liveliness().declare_token(session.worker_token(worker_id))  # dropped = undeclared
        print(f"worker {worker_id} serving {', '.join(connect)}", file=sys.stderr, flush=True)
        while True:
            with queryable.recv() as query:
                ok, reply = runner.handle(query.payload.to_bytes() if query.payload is not None else b"")
                if ok:
                    query.reply(query.key_expr, reply)
                else:
                    query.reply_err(reply)
    except KeyboardInterrupt:
        pass
    finally:
        if token is not None:
            token.undeclare()
        zsession.close()
