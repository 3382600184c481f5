"""How many requests one job holds.

A job should last long enough that what each job costs the coordinator stays small next to it,
and short enough that an iteration's jobs still spread evenly over the workers. What a job costs
the coordinator (encoding, Zenoh, the scheduler, decoding the reply) is paid once per job, and
with N workers each finishing a job every `job_s`, it pays it N / job_s times a second: so jobs
grow with the number of workers, until the coordinator spends at most COORDINATOR_BUSY of its time
on them (benchmarks/scale.py measures both sides of this). How requests are batched never changes
a number: each request runs on its own seeds and comes back as its own result.
"""

from __future__ import annotations

from workers.contract import wire

JOB_TARGET_S = 0.05  # the shortest a job is made to last
COORDINATOR_S_PER_JOB = 0.5e-3  # one job's cost to the coordinator, measured by benchmarks/scale.py
COORDINATOR_BUSY = 0.2  # the share of the coordinator's time jobs may take


def job_seconds(workers: int) -> float:
    """How long a job should last with this many workers."""
    return max(JOB_TARGET_S, workers * COORDINATOR_S_PER_JOB / COORDINATOR_BUSY)


def requests_per_job(seconds_per_request: float | None, requests: int, workers: int) -> int:
    """For `requests` that can travel together, taking `seconds_per_request` each on a worker
    (None: not known yet), while every worker still gets two jobs of them."""
    if seconds_per_request is None:
        return 1
    by_time = round(job_seconds(workers) / max(seconds_per_request, 1e-6))
    by_balance = requests // (2 * max(workers, 1))
    return max(1, min(by_time, by_balance, wire.MAX_ROWS))
