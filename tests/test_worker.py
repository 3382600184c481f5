"""Real worker processes behind a real Zenoh session, driven through the scheduler."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
import zenoh

from orchestrator import local_workers
from orchestrator.coordinator import free_loopback_endpoint
from orchestrator.scheduler import Scheduler
from tests.conftest import pose_as_worker
from tests.test_protocol import assert_same
from workers.contract import keys, wire
from workers.contract.kinds import Evaluate
from workers.contract.policies.linear import LinearPolicy
from workers.simulation.handlers import JobRunner


@pytest.fixture
def cluster(request):
    """A coordinator session with a scheduler and N local worker processes (N from the marker)."""
    count = getattr(request, "param", 1)
    endpoint = free_loopback_endpoint()
    zsession = zenoh.open(keys.config("peer", listen=[endpoint]))
    scheduler = Scheduler(zsession, job_timeout_s=60)
    procs = local_workers.spawn(count, [endpoint], namespace=keys.DEFAULT_NAMESPACE, wait_s=30)
    deadline = time.monotonic() + 60
    while scheduler.workers < count and time.monotonic() < deadline:
        scheduler.wait(0.1)
    assert scheduler.workers == count
    yield scheduler, procs
    local_workers.stop(procs)
    zsession.close()


def hopper_job(job_id: str, seed: int = 3, n_params: int = 36) -> wire.Job:
    rng = np.random.default_rng(seed)
    obs_mean, obs_std = rng.normal(size=11), rng.uniform(0.5, 2, size=11)
    requests = tuple(
        Evaluate(params=rng.normal(scale=0.3, size=n_params), obs_mean=obs_mean, obs_std=obs_std, seeds=seeds)
        for seeds in (np.array([1, 2]), np.array([3, 4]))
    )
    return wire.Job(job_id=job_id, task="Hopper-v5", policy=LinearPolicy(), requests=requests)


def assert_same_rows(remote: wire.Reply, local: wire.Reply) -> None:
    assert_same(remote.results, local.results)


def collect(scheduler: Scheduler, count: int, timeout_s: float = 60) -> dict[str, object]:
    done, deadline = {}, time.monotonic() + timeout_s
    while len(done) < count and time.monotonic() < deadline:
        done.update({c.job_id: c for c in scheduler.wait(0.2)})
    assert len(done) == count, f"only {sorted(done)} completed"
    return done


def test_a_worker_process_computes_what_this_process_computes_bit_for_bit(cluster):
    scheduler, _ = cluster
    job = hopper_job("a")
    scheduler.submit(job, (0,))
    assert_same_rows(collect(scheduler, 1)["a"].reply, JobRunner("here").run(job))


def test_bad_jobs_get_error_replies_and_the_worker_stays_up(cluster):
    scheduler, procs = cluster
    scheduler.submit_encoded("garbage", b"\x80\x04\x95pickle, no thanks", (0,))
    scheduler.submit_encoded("oversized", b"CHOR" + b"\0" * (wire.MAX_MESSAGE_BYTES + 1), (1,))
    scheduler.submit(hopper_job("wrong", n_params=5), (2,))
    scheduler.submit(hopper_job("good"), (3,))
    done = collect(scheduler, 4)
    assert "rejected message: not a choreograph message" in done["garbage"].error
    assert "exceeds the" in done["oversized"].error
    assert "needs 36 parameters" in done["wrong"].error
    assert done["good"].error is None and [r.returns.shape for r in done["good"].reply.results] == [(2,), (2,)]
    assert procs[0].poll() is None


@pytest.mark.parametrize("cluster", [2], indirect=True)
def test_jobs_of_a_killed_worker_go_to_the_other(cluster):
    scheduler, procs = cluster
    jobs = {f"j{i}": hopper_job(f"j{i}", seed=i) for i in range(12)}
    for i, job in enumerate(jobs.values()):
        scheduler.submit(job, (i,))
    early = {c.job_id: c for c in scheduler.wait(0.05)}
    os.kill(procs[0].pid, signal.SIGKILL)
    done = early | collect(scheduler, len(jobs) - len(early))
    here = JobRunner("here")
    for job_id, job in jobs.items():
        assert done[job_id].error is None
        assert_same_rows(done[job_id].reply, here.run(job))
    assert scheduler.workers == 1


def test_malformed_replies_are_rejected_and_retried_then_the_job_fails():
    """A peer posing as a worker that answers every job with garbage: nothing of it is accepted."""
    endpoint = free_loopback_endpoint()
    coordinator = zenoh.open(keys.config("peer", listen=[endpoint]))
    impostor = zenoh.open(keys.config("client", connect=[endpoint]))
    here = JobRunner("impostor")
    replies = iter(
        [b"not a message", wire.encode(wire.JobError(job_id="x", reason="r"))[:-1]]
        + [wire.encode(hopper_job("j")), wire.encode(here.run(hopper_job("other-job")))] * 5
    )

    def answer(query: zenoh.Query) -> None:
        query.reply(query.key_expr, next(replies))

    queryable, token = pose_as_worker(impostor, "impostor", answer)
    try:
        scheduler = Scheduler(coordinator, max_attempts=4)
        scheduler.submit(hopper_job("j"), (0,))
        done = collect(scheduler, 1)["j"]
        assert done.reply is None and "gave up after 4 attempts" in done.error
        assert "rejected reply: it names job other-job" in done.error
        assert scheduler.jobs_sent == 4
    finally:
        token.undeclare()
        queryable.undeclare()
        impostor.close()
        coordinator.close()


def test_a_worker_process_collects_what_this_process_collects(cluster):
    from tests.test_collect import assert_same, collect_job

    scheduler, _ = cluster
    job = collect_job("c", [0, 1, 2], 120)
    scheduler.submit(job, (0,))
    assert_same(collect(scheduler, 1)["c"].reply, JobRunner("here").run(job))
