"""How many requests a job holds: jobs of about 50 ms on a few workers, longer with many, so the
coordinator's per-job cost stays a fixed share of its time (benchmarks/scale.py measures it)."""

from orchestrator import batching
from workers.contract import wire


def test_jobs_last_about_50_ms_on_a_few_workers():
    assert batching.requests_per_job(0.005, requests=64, workers=2) == 10
    assert batching.requests_per_job(None, requests=64, workers=2) == 1  # not timed yet


def test_every_worker_still_gets_two_jobs_of_an_iteration():
    assert batching.requests_per_job(0.001, requests=64, workers=8) == 4


def test_jobs_grow_with_the_workers_until_the_coordinator_s_share_is_bounded():
    seconds, plenty = 0.005, 10**7
    per_job = {n: batching.requests_per_job(seconds, plenty, n) for n in (10, 100, 1000)}
    assert per_job[10] == 10 and per_job[100] < per_job[1000] <= wire.MAX_ROWS
    for workers, rows in per_job.items():
        # A job of rows x seconds is long enough that the per-job costs of all workers' jobs stay
        # within the coordinator's share: the rule's arithmetic, not a measured time.
        assert rows * seconds * batching.COORDINATOR_BUSY >= workers * batching.COORDINATOR_S_PER_JOB - 1e-12
