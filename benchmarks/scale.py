"""The scheduler at 10 to 1,000 workers: the real coordinator (Scheduler, jobs encoded and replies
decoded as in a run) driven by simulated workers, many to a process, that answer each job after
the time its requests would take on a real worker.

    .venv/bin/python benchmarks/scale.py [--json FILE]     # about 6 minutes on 2 cores

First it measures what a request takes on a worker, in this process, on the real trial loop: the
episodes of Hopper-v5 CMA-ES candidates (popsize 16, a linear policy, the first iterations) and
Hopper-v5 PPO collection slots (the default 8 slots of 256 steps). Then, for each distribution
and worker count, simulated workers (PROCESSES processes, one Zenoh session per SESSION_WORKERS
workers) each run one job at a time: a job of k requests is answered after the sum of k draws
from the distribution, with k pings (the empty request) as its results. The coordinator keeps
every worker `per_worker` jobs deep from an endless supply of requests, batched two ways:
- "50 ms": jobs of JOB_TARGET_S whatever the number of workers (what choreograph did before);
- "adaptive": orchestrator/batching.py's rule, jobs that grow with the workers.
Over a WINDOW_S window it records the jobs/s the coordinator sustained, its CPU per job (this
process: scheduler, Zenoh's threads, encoding and decoding), and the utilization real workers
would get: the simulated work done in the window (each simulator logs the stretch of its worker's
time every job takes) over workers x window. The coordinator's share is 1 - that: the part of the
workers' time spent waiting on it. Target: under 5% at 1,000 workers.
"""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import heapq  # noqa: E402
import importlib.metadata  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import random  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import yaml  # noqa: E402
import zenoh  # noqa: E402
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from orchestrator import batching, sweep  # noqa: E402
from orchestrator.coordinator import free_loopback_endpoint  # noqa: E402
from orchestrator.scheduler import Scheduler  # noqa: E402
from orchestrator.trials import Trial  # noqa: E402
from workers.contract import keys, wire  # noqa: E402
from workers.contract.kinds import Ping, Pong  # noqa: E402
from workers.contract.policies.linear import LinearPolicy  # noqa: E402
from workers.simulation.handlers import JobRunner  # noqa: E402

WORKERS = [10, 100, 300, 1000]
PROCESSES, SESSION_WORKERS = 4, 50
WINDOW_S, WARMUP_S = 12.0, 3.0
SHARE_TARGET = 0.05
NS = keys.DEFAULT_NAMESPACE
SWEEPS = {
    "Hopper CMA-ES": {"algorithm": "cma_es", "budget": {"iterations": 6}, "params": {"popsize": 16}},
    "Hopper PPO collection": {"algorithm": "ppo", "budget": {"iterations": 3}},
}


def request_seconds(config: dict) -> tuple[list[float], float]:
    """A request's seconds on a worker, from the trial loop's own jobs run here one request per job;
    and the coordinator's own work per request in that loop (the algorithm's ask and tell, building
    and encoding jobs, decoding and taking replies): everything but the worker's `handle`."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "sweep.yaml"
        path.write_text(yaml.safe_dump({"name": "scale", "task": "Hopper-v5", "seeds": [0], **config}))
        trial = Trial(sweep.load(path).trials[0], 0)
    runner, seconds, on_worker = JobRunner("scale"), [], 0.0
    started = time.process_time()
    while trial.active:
        for job in trial.next_jobs(workers=10**6):  # one request per job
            payload = wire.encode(job)
            handled = time.process_time()
            ok, reply = runner.handle(payload)
            on_worker += time.process_time() - handled
            assert ok, reply
            decoded = wire.decode(reply, wire.Reply, job.kind)
            seconds.append(decoded.seconds / len(decoded.results))
            trial.take(job.job_id, decoded)
        trial.finish_iteration()
    return seconds, (time.process_time() - started - on_worker) / len(seconds)


# -- simulated workers (each process: `scale.py --simulate ENDPOINT FIRST COUNT SEED FILE LOG`) -----


def simulate(endpoint: str, first: int, count: int, seed: int, distribution: Path, log: Path) -> None:
    """Answers jobs as `count` workers would; appends each job's stretch of its worker's time to
    `log` as "start end" (time.monotonic(), one clock for all processes of this machine)."""
    draws = json.loads(distribution.read_text())
    stretches = log.open("a", buffering=1)
    rng = random.Random(seed)
    due: list[tuple[float, int, zenoh.Query, bytes]] = []  # (when, order, query, reply)
    free_at: dict[str, float] = {}
    lock = threading.Condition()
    order = iter(range(10**12))
    sessions, held = [], []

    def on_query(worker_id: str, query: zenoh.Query) -> None:
        job_id = _job_id(query.payload.to_bytes() if query.payload is not None else b"")
        rows = int(job_id.rsplit("/", 1)[1])
        work = sum(rng.choice(draws) for _ in range(rows))
        now = time.monotonic()
        done = max(now, free_at[worker_id]) + work  # one job at a time, as a worker runs them
        free_at[worker_id] = done
        reply = wire.encode(wire.Reply(job_id=job_id, worker=worker_id, seconds=work, results=(Pong(),) * rows))
        with lock:
            stretches.write(f"{done - work} {done}\n")
            heapq.heappush(due, (done, next(order), query, reply))
            lock.notify()

    for start in range(first, first + count, SESSION_WORKERS):
        session = zenoh.open(keys.config("client", connect=[endpoint]))
        sessions.append(session)
        for index in range(start, min(start + SESSION_WORKERS, first + count)):
            worker_id = f"sim{index}-{session.zid()}"
            free_at[worker_id] = 0.0
            handler = zenoh.handlers.Callback(lambda q, w=worker_id: on_query(w, q), indirect=False)
            held.append(session.declare_queryable(keys.job_key(NS, worker_id), handler))
            held.append(session.liveliness().declare_token(keys.worker_token(NS, worker_id)))
    while True:
        with lock:
            while not due or due[0][0] > time.monotonic():
                lock.wait(None if not due else max(due[0][0] - time.monotonic(), 0.0))
            _, _, query, reply = heapq.heappop(due)
        query.reply(query.key_expr, reply)
        query.drop()


def _job_id(payload: bytes) -> str:
    """The job id, read from the header alone: the simulation answers without decoding jobs."""
    header_len = int.from_bytes(payload[6:10], "little")
    return json.loads(payload[10 : 10 + header_len])["envelope"]["job_id"]


# -- the coordinator --------------------------------------------------------------------------------


def drive(workers: int, per_request_s: float, adaptive: bool, distribution: Path) -> dict[str, float]:
    job_s = batching.job_seconds(workers) if adaptive else batching.JOB_TARGET_S
    rows = max(1, min(round(job_s / per_request_s), wire.MAX_ROWS))
    endpoint = free_loopback_endpoint()
    session = keys.open_session(keys.config("peer", listen=[endpoint]), "the benchmark's coordinator")
    share = math.ceil(workers / PROCESSES)
    logs = [distribution.with_name(f"stretches-{first}.txt") for first in range(0, workers, share)]
    for log in logs:
        log.unlink(missing_ok=True)
    procs = [
        subprocess.Popen(
            [sys.executable, __file__, "--simulate", endpoint, str(first), str(min(share, workers - first))]
            + [str(first), str(distribution), str(log)]
        )
        for first, log in zip(range(0, workers, share), logs)
    ]
    try:
        scheduler = Scheduler(session)
        deadline = time.monotonic() + 60
        while scheduler.workers < workers and time.monotonic() < deadline:
            scheduler.wait(0.2)
        assert scheduler.workers == workers, f"{scheduler.workers} of {workers} simulated workers joined"
        sent = 0

        def top_up() -> None:
            nonlocal sent
            while scheduler.queued < workers:
                job = wire.Job(
                    job_id=f"s/{sent}/{rows}",
                    task="InvertedPendulum-v5",
                    policy=LinearPolicy(),
                    requests=(Ping(),) * rows,
                )
                scheduler.submit(job, (sent,))
                sent += 1

        started = time.monotonic()
        window = (started + WARMUP_S, started + WARMUP_S + max(WINDOW_S, 6 * job_s))
        jobs, cpu = 0, 0.0
        while (now := time.monotonic()) < window[1]:
            top_up()
            done = scheduler.wait(0.05)
            if cpu == 0.0 and now >= window[0]:
                cpu = time.process_time()
            for completion in done:
                assert completion.reply is not None, completion.error
                jobs += now >= window[0]
        cpu_total = time.process_time() - cpu
        wall = window[1] - window[0]
        for proc in procs:  # before reading their logs, so that no line is half written
            proc.kill()
            proc.wait()
        work = 0.0  # the simulated workers' time within the window that jobs took
        for log in logs:
            for line in log.read_text().splitlines():
                start, end = map(float, line.split())
                work += max(0.0, min(end, window[1]) - max(start, window[0]))
        return {"rows": rows, "job_s": rows * per_request_s, "jobs_per_s": jobs / wall,
                "cpu_per_job_ms": 1e3 * cpu_total / max(jobs, 1), "coordinator_cpu": cpu_total / wall,
                "utilization": work / (workers * wall)}  # fmt: skip
    finally:
        for proc in procs:
            proc.kill()
            proc.wait()
        session.close()


def main() -> None:
    args = arguments(__doc__)
    figures = Figures(describe({"eclipse-zenoh": importlib.metadata.version("eclipse-zenoh")}))
    with tempfile.TemporaryDirectory() as scratch:
        for name, config in SWEEPS.items():
            seconds, trial_work = request_seconds(config)
            distribution = Path(scratch) / "seconds.json"
            distribution.write_text(json.dumps(seconds))
            mean = statistics.fmean(seconds)
            print(f"\n{name}: {len(seconds)} requests, mean {1e3 * mean:.1f} ms, median "
                  f"{1e3 * statistics.median(seconds):.1f} ms, max {1e3 * max(seconds):.1f} ms")  # fmt: skip
            # The simulation below answers pings, so it leaves this out: the trial's own work fills
            # one coordinator core at mean / trial_work workers, whatever the scheduler costs.
            print(f"the trial's own work per request on the coordinator: {1e6 * trial_work:.0f} us; "
                  f"it alone fills one core at {mean / trial_work:,.1f} workers")  # fmt: skip
            figures.add(f"{name}: trial work per request", 1e6 * trial_work, "us")
            figures.add(f"{name}: workers the trial work alone fills a core with", mean / trial_work, "workers")
            print(f"{'workers':>8}{'batching':>10}{'requests/job':>14}{'job':>9}{'jobs/s':>9}"
                  f"{'CPU/job':>10}{'coord. CPU':>12}{'utilization':>13}")  # fmt: skip
            for workers in WORKERS:
                for adaptive in (False, True):
                    r = drive(workers, mean, adaptive, distribution)
                    label = "adaptive" if adaptive else "50 ms"
                    print(
                        f"{workers:>8}{label:>10}{r['rows']:>14}{r['job_s']:>8.2f}s{r['jobs_per_s']:>9,.0f}"
                        f"{r['cpu_per_job_ms']:>7.2f} ms{r['coordinator_cpu']:>12.2f}{r['utilization']:>13.3f}"
                    )
                    metric = f"{name}, {workers} workers, {label}"
                    target = 1 - SHARE_TARGET if adaptive and workers == WORKERS[-1] else None
                    figures.add(f"{metric}: utilization", r["utilization"], "fraction", target)
                    figures.add(f"{metric}: jobs/s", r["jobs_per_s"], "jobs/s")
                    figures.add(f"{metric}: coordinator CPU per job", r["cpu_per_job_ms"], "ms")
    figures.write(args.json)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--simulate"]:
        endpoint, first, count, seed, distribution, log = sys.argv[2:8]
        simulate(endpoint, int(first), int(count), int(seed), Path(distribution), Path(log))
    else:
        main()
