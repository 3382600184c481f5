"""Real worker processes behind a real Zenoh session, driven through the scheduler."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
import zenoh

from orchestrator import local_workers
from orchestrator.cli import _free_loopback_endpoint
from orchestrator.scheduler import Scheduler
from workers import protocol, session
from workers.policies import LinearPolicy
from workers.worker import JobRunner


@pytest.fixture
def cluster(request):
    """A coordinator session with a scheduler and N local worker processes (N from the marker)."""
    count = getattr(request, "param", 1)
    endpoint = _free_loopback_endpoint()
    zsession = zenoh.open(session.config("peer", listen=[endpoint]))
    scheduler = Scheduler(zsession, job_timeout_s=60)
    procs = local_workers.spawn(count, endpoint, wait_s=30)
    deadline = time.monotonic() + 60
    while scheduler.workers < count and time.monotonic() < deadline:
        scheduler.wait(0.1)
    assert scheduler.workers == count
    yield scheduler, procs
    local_workers.stop(procs)
    zsession.close()


def hopper_job(job_id: str, seed: int = 3) -> protocol.RolloutJob:
    rng = np.random.default_rng(seed)
    return protocol.RolloutJob(
        job_id=job_id,
        task="Hopper-v5",
        policy=LinearPolicy(),
        params=rng.normal(scale=0.3, size=(2, 36)),
        obs_mean=rng.normal(size=11),
        obs_std=rng.uniform(0.5, 2, size=11),
        seeds=np.array([[1, 2], [3, 4]]),
    )


def assert_same_rows(remote: protocol.RolloutResult, local: protocol.RolloutResult) -> None:
    for name in protocol.RolloutResult.ARRAYS:
        assert np.array_equal(getattr(remote, name), getattr(local, name)), name


def collect(scheduler: Scheduler, count: int, timeout_s: float = 60) -> dict[str, object]:
    done, deadline = {}, time.monotonic() + timeout_s
    while len(done) < count and time.monotonic() < deadline:
        done.update({c.job_id: c for c in scheduler.wait(0.2)})
    assert len(done) == count, f"only {sorted(done)} completed"
    return done


def test_a_worker_process_computes_what_this_process_computes_bit_for_bit(cluster):
    scheduler, _ = cluster
    job = hopper_job("a")
    scheduler.submit("a", protocol.encode(job), protocol.RolloutResult, (0,))
    result = collect(scheduler, 1)["a"].result
    assert_same_rows(result, JobRunner("here").evaluate(job))


def test_bad_jobs_get_error_replies_and_the_worker_stays_up(cluster):
    scheduler, procs = cluster
    wrong_size = hopper_job("wrong").model_copy(update={"params": np.zeros((2, 5))})
    scheduler.submit("garbage", b"\x80\x04\x95pickle, no thanks", protocol.RolloutResult, (0,))
    scheduler.submit("oversized", b"CHOR" + b"\0" * (protocol.MAX_MESSAGE_BYTES + 1), protocol.RolloutResult, (1,))
    scheduler.submit("wrong", protocol.encode(wrong_size), protocol.RolloutResult, (2,))
    scheduler.submit("good", protocol.encode(hopper_job("good")), protocol.RolloutResult, (3,))
    done = collect(scheduler, 4)
    assert "rejected message: not a choreograph message" in done["garbage"].error
    assert "exceeds the" in done["oversized"].error
    assert "needs 36 parameters" in done["wrong"].error
    assert done["good"].error is None and done["good"].result.returns.shape == (2, 2)
    assert procs[0].poll() is None


@pytest.mark.parametrize("cluster", [2], indirect=True)
def test_jobs_of_a_killed_worker_go_to_the_other(cluster):
    scheduler, procs = cluster
    jobs = {f"j{i}": hopper_job(f"j{i}", seed=i) for i in range(12)}
    for i, (job_id, job) in enumerate(jobs.items()):
        scheduler.submit(job_id, protocol.encode(job), protocol.RolloutResult, (i,))
    early = {c.job_id: c for c in scheduler.wait(0.05)}
    os.kill(procs[0].pid, signal.SIGKILL)
    done = early | collect(scheduler, len(jobs) - len(early))
    here = JobRunner("here")
    for job_id, job in jobs.items():
        assert done[job_id].error is None
        assert_same_rows(done[job_id].result, here.evaluate(job))
    assert scheduler.workers == 1


def test_malformed_replies_are_rejected_and_retried_then_the_job_fails():
    """A peer posing as a worker that answers every job with garbage: nothing of it is accepted."""
    endpoint = _free_loopback_endpoint()
    coordinator = zenoh.open(session.config("peer", listen=[endpoint]))
    impostor = zenoh.open(session.config("client", connect=[endpoint]))
    replies = iter(
        [b"not a message", protocol.encode(protocol.JobError(job_id="x", reason="r"))[:-1]]
        + [protocol.encode(hopper_job("other-job"))] * 10
    )

    def answer(query: zenoh.Query) -> None:
        query.reply(query.key_expr, next(replies))

    queryable = impostor.declare_queryable(session.job_key("impostor"), answer)
    token = impostor.liveliness().declare_token(session.worker_token("impostor"))
    try:
        scheduler = Scheduler(coordinator, max_attempts=3)
        scheduler.submit("j", protocol.encode(hopper_job("j")), protocol.RolloutResult, (0,))
        done = collect(scheduler, 1)["j"]
        assert done.result is None and "gave up after 3 attempts" in done.error
        assert "rejected reply" in done.error
        assert scheduler.jobs_sent == 3
    finally:
        token.undeclare()
        queryable.undeclare()
        impostor.close()
        coordinator.close()


def test_a_worker_process_collects_what_this_process_collects(cluster):
    from tests.test_collect import assert_same, collect_job

    scheduler, _ = cluster
    job = collect_job("c", [0, 1, 2], 120)
    scheduler.submit("c", protocol.encode(job), protocol.Trajectories, (0,))
    assert_same(collect(scheduler, 1)["c"].result, JobRunner("here").collect(job))
