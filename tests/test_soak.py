"""A short soak: 50,000 empty jobs (`ping`) through the real scheduler and a real worker process,
and what the coordinator holds after them (benchmarks/soak.py runs the long one).

Two bounds on what grows after a warm-up: the blocks Python's allocator holds
(`sys.getallocatedblocks`: every object and buffer of ours, counted without tracemalloc's tracing,
which tripled the test's time), tight, and the process's RSS, looser, since it also holds Zenoh's
own memory: Zenoh keeps each get's state (~0.8 KB) until the get's timeout runs out, answered or
not, so a short job timeout here bounds that share. The first fails if each job left one object
behind (40,000 blocks over the measured jobs), the second if each left ~1 KB (40 MB).
"""

from __future__ import annotations

import gc
import sys
import time

import pytest
import zenoh

from orchestrator import local_workers
from orchestrator.coordinator import free_loopback_endpoint
from orchestrator.scheduler import Scheduler
from workers.contract import keys, wire
from workers.contract.kinds import Ping
from workers.contract.policies.linear import LinearPolicy

JOBS, WARMUP, IN_FLIGHT = 50_000, 10_000, 64
JOB_TIMEOUT_S = 5.0  # Zenoh's held state plateaus at about this many seconds of gets (~2,000/s here: ~8 MB)
PYTHON_GROWTH_BLOCKS = 10_000  # a quarter of a block per measured job
RSS_GROWTH_MB = 25.0  # measured: 1-10 MB, Zenoh's share still filling up on a slow machine


def rss_mb() -> float:
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) / 1024 for line in status if line.startswith("VmRSS:"))


def ping(i: int) -> wire.Job:
    return wire.Job(job_id=f"soak/{i}", task="InvertedPendulum-v5", policy=LinearPolicy(), requests=(Ping(),))


@pytest.fixture
def scheduler():
    endpoint = free_loopback_endpoint()
    zsession = zenoh.open(keys.config("peer", listen=[endpoint]))
    scheduler = Scheduler(zsession, job_timeout_s=JOB_TIMEOUT_S)
    procs = local_workers.spawn(1, [endpoint], namespace=keys.DEFAULT_NAMESPACE, wait_s=30)
    deadline = time.monotonic() + 60
    while scheduler.workers < 1 and time.monotonic() < deadline:
        scheduler.wait(0.1)
    assert scheduler.workers == 1
    yield scheduler
    local_workers.stop(procs)
    zsession.close()


def test_the_coordinator_holds_no_more_after_50000_jobs_than_after_10000(scheduler):
    sent = done = 0
    baseline: tuple[int, float] | None = None
    started = time.monotonic()
    deadline = started + 120
    while done < JOBS:
        assert time.monotonic() < deadline, f"only {done} of {JOBS} jobs done in 120 s"
        while sent < JOBS and sent - done < IN_FLIGHT:
            scheduler.submit(ping(sent), (sent,))
            sent += 1
        for completion in scheduler.wait(1.0):
            assert completion.error is None, completion.error
            done += 1
        # Warm until Zenoh's held gets have reached their plateau (one timeout's worth).
        if baseline is None and done >= WARMUP and time.monotonic() - started > JOB_TIMEOUT_S + 1:
            gc.collect()
            baseline = sys.getallocatedblocks(), rss_mb()
    assert scheduler.in_flight == 0 and scheduler.queued == 0
    gc.collect()
    blocks, rss = sys.getallocatedblocks(), rss_mb()
    assert baseline is not None
    block_growth, rss_growth = blocks - baseline[0], rss - baseline[1]
    print(f"after warm-up: {block_growth:+d} Python blocks, RSS {rss_growth:+.1f} MB ({rss:.1f} MB at the end)")
    assert block_growth < PYTHON_GROWTH_BLOCKS, f"Python's allocator holds {block_growth} more blocks"
    assert rss_growth < RSS_GROWTH_MB, f"RSS grew {rss_growth:.1f} MB ({block_growth:+d} Python blocks)"
