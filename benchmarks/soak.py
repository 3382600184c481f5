"""Memory over a long run: the coordinator's RSS (and its one worker's) over JOBS empty jobs (`ping`)
through the real scheduler and one real worker process on loopback, IN_FLIGHT submitted at a time,
sampled every EVERY jobs; beside it, the same number of bare Zenoh gets (no scheduler) to the same
kind of worker process, with the scheduler's reply handler and timeout: the floor under ours.

    .venv/bin/python benchmarks/soak.py [--jobs N] [--job-timeout S] [--json FILE]   # ~9 min on 2 cores

Targets: the coordinator grows < 50 MB after the first tenth of the jobs (100,000 of 1,000,000),
and the coordinator and its worker together (no physics: a ping builds its task once and never
steps it) stay < 150 MB. The Python heap (objects gc tracks, pymalloc blocks) is printed beside
RSS: flat objects with growing RSS is memory held outside Python.

Zenoh (1.10) keeps a task per get (~0.8 KB) until the get's timeout runs out, answered or not, so
a coordinator holds about jobs/s x `job_timeout_s` x 0.8 KB: at ping rates (thousands a second)
and the scheduler's default of 120 s that is some 300,000 jobs' worth, so RSS grows until then and
levels off; `--job-timeout 10` shows it level off early.

Each leg runs in a fresh process of its own, so neither inherits the other's memory.
"""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import gc  # noqa: E402
import importlib.metadata  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import queue  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import zenoh  # noqa: E402
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from orchestrator import local_workers  # noqa: E402
from orchestrator.coordinator import free_loopback_endpoint  # noqa: E402
from orchestrator.scheduler import JOB_TIMEOUT_S, Scheduler  # noqa: E402
from workers.contract import keys, wire  # noqa: E402
from workers.contract.kinds import Ping  # noqa: E402
from workers.contract.policies.linear import LinearPolicy  # noqa: E402

JOBS, EVERY, IN_FLIGHT = 1_000_000, 10_000, 64
GROWTH_TARGET_MB, TOTAL_TARGET_MB = 50.0, 150.0
LEGS = {"choreograph": "scheduler + worker", "zenoh get (floor)": "bare gets, same handler"}


def rss_mb(pid: int | str = "self") -> float:
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError(f"no VmRSS for {pid}")


def ping(i: int) -> wire.Job:
    return wire.Job(job_id=f"soak/{i}", task="InvertedPendulum-v5", policy=LinearPolicy(), requests=(Ping(),))


# -- one leg, in a process of its own: JSON lines on stdout ---------------------------------------


def leg(name: str, jobs: int, job_timeout_s: float) -> None:
    endpoint = free_loopback_endpoint()
    session = keys.open_session(keys.config("peer", listen=[endpoint]), "the soak's coordinator")
    # The worker's output would interleave with the samples on stdout.
    with open(os.devnull, "w") as quiet:
        procs = local_workers.spawn(1, [endpoint], namespace=keys.DEFAULT_NAMESPACE, wait_s=30, log=quiet)
    worker_pid = procs[0].pid
    started = time.perf_counter()

    def sample(done: int) -> None:
        gc.collect()  # what is left is what is held
        row = {
            "jobs": done,
            "seconds": time.perf_counter() - started,
            "coordinator_mb": rss_mb(),
            "worker_mb": rss_mb(worker_pid),
            "objects": len(gc.get_objects()),
            "blocks": sys.getallocatedblocks(),
        }
        print(json.dumps(row), flush=True)

    try:
        run = choreograph if name == "choreograph" else zenoh_floor
        run(session, jobs, job_timeout_s, lambda: sample(0), sample)
    finally:
        local_workers.stop(procs)
        session.close()


def choreograph(
    session: zenoh.Session, jobs: int, job_timeout_s: float, ready: Callable[[], None], sample: Callable[[int], None]
) -> None:
    scheduler = Scheduler(session, job_timeout_s=job_timeout_s)
    while scheduler.workers < 1:
        scheduler.wait(0.1)
    ready()
    sent = done = 0
    due = EVERY
    while done < jobs:
        # As the trial loop does: keep IN_FLIGHT submitted, the scheduler keeps `per_worker` of them on the worker.
        while sent < jobs and sent - done < IN_FLIGHT:
            scheduler.submit(ping(sent), (sent,))
            sent += 1
        for completion in scheduler.wait(1.0):
            if completion.error is not None:
                raise RuntimeError(f"{completion.job_id}: {completion.error}")
            done += 1
        if done >= due:
            sample(done)
            due += EVERY


def zenoh_floor(
    session: zenoh.Session, jobs: int, job_timeout_s: float, ready: Callable[[], None], sample: Callable[[int], None]
) -> None:
    """The scheduler's gets without the scheduler: same payload, handler (Callback, indirect=False)
    and options, IN_FLIGHT outstanding."""
    worker_id = None
    while worker_id is None:
        for reply in session.liveliness().get(keys.worker_tokens(keys.DEFAULT_NAMESPACE)):
            if reply.ok is not None:
                worker_id = keys.worker_id_of(str(reply.ok.key_expr))
        if worker_id is None:
            time.sleep(0.1)
    key, payload = keys.job_key(keys.DEFAULT_NAMESPACE, worker_id), wire.encode(ping(0))
    finals: queue.SimpleQueue = queue.SimpleQueue()

    def on_reply(reply: zenoh.Reply) -> None:
        assert reply.ok is not None
        reply.ok.payload.to_bytes()  # as the scheduler's callback copies it out

    def on_final() -> None:
        finals.put(None)

    ready()
    sent = done = 0
    due = EVERY
    while done < jobs:
        while sent < jobs and sent - done < IN_FLIGHT:
            session.get(
                key,
                zenoh.handlers.Callback(on_reply, on_final, indirect=False),
                payload=payload,
                consolidation=zenoh.ConsolidationMode.NONE,
                congestion_control=zenoh.CongestionControl.BLOCK,
                timeout=job_timeout_s,
            )
            sent += 1
        finals.get()
        done += 1
        if done >= due:
            sample(done)
            due += EVERY


# -- the report -----------------------------------------------------------------------------------


def run_leg(name: str, jobs: int, job_timeout_s: float) -> list[dict]:
    print(f"\n{name} ({LEGS[name]}), {jobs:,} jobs, {IN_FLIGHT} in flight, timeout {job_timeout_s:g} s")
    print(f"{'jobs':>10}{'s':>8}{'jobs/s':>9}{'coordinator':>14}{'worker':>10}{'py objects':>12}{'py blocks':>11}")
    command = [sys.executable, __file__, "--leg", name, str(jobs), str(job_timeout_s)]
    rows = []
    with subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True) as proc:
        assert proc.stdout is not None
        for line in proc.stdout:
            row = json.loads(line)
            rate = row["jobs"] / row["seconds"] if row["seconds"] > 0 else 0.0
            print(
                f"{row['jobs']:>10,}{row['seconds']:>8.1f}{rate:>9,.0f}{row['coordinator_mb']:>11.1f} MB"
                f"{row['worker_mb']:>7.1f} MB{row['objects']:>12,}{row['blocks']:>11,}",
                flush=True,
            )
            rows.append(row)
    if proc.returncode != 0 or not rows or rows[-1]["jobs"] < jobs:
        raise RuntimeError(f"the {name} leg failed (exit status {proc.returncode})")
    return rows


def after(rows: list[dict], warmup: int) -> dict:
    """The first sample once `warmup` jobs were done."""
    return next(row for row in rows if row["jobs"] >= warmup)


def growth_after(rows: list[dict], warmup: int) -> float:
    """The coordinator's RSS at the end over its RSS once `warmup` jobs were done."""
    return rows[-1]["coordinator_mb"] - after(rows, warmup)["coordinator_mb"]


def per_100k(rows: list[dict], warmup: int) -> float:
    return 1e5 * growth_after(rows, warmup) / max(1, rows[-1]["jobs"] - after(rows, warmup)["jobs"])


def main() -> None:
    def options(parser) -> None:
        parser.add_argument("--jobs", type=int, default=JOBS, metavar="N", help=f"jobs per leg (default {JOBS:,})")
        parser.add_argument(
            "--job-timeout",
            type=float,
            default=JOB_TIMEOUT_S,
            metavar="S",
            help=f"the scheduler's job timeout, which each get carries (default {JOB_TIMEOUT_S:g} s)",
        )

    args = arguments(__doc__, options)
    jobs, warmup = args.jobs, max(EVERY, args.jobs // 10)
    figures = Figures(describe({"eclipse-zenoh": importlib.metadata.version("eclipse-zenoh")}))
    legs = {name: run_leg(name, jobs, args.job_timeout) for name in LEGS}
    ours, floor = legs["choreograph"], legs["zenoh get (floor)"]
    total = max(row["coordinator_mb"] + row["worker_mb"] for row in ours)
    python_growth = ours[-1]["objects"] - after(ours, warmup)["objects"]

    print(f"\nafter the first {after(ours, warmup)['jobs']:,} of {jobs:,} jobs")
    print(f"  coordinator grew {growth_after(ours, warmup):.1f} MB (target < {GROWTH_TARGET_MB:g} MB)")
    print(f"    {per_100k(ours, warmup):.1f} MB per 100,000 jobs; Python objects {python_growth:+,}")
    print(f"  bare zenoh gets grew {growth_after(floor, warmup):.1f} MB, {per_100k(floor, warmup):.1f} MB per 100,000")
    print(f"  coordinator + worker at most {total:.1f} MB (target < {TOTAL_TARGET_MB:g} MB)")
    floor_total = max(row["coordinator_mb"] + row["worker_mb"] for row in floor)
    figures.add(
        "coordinator growth after warmup",
        growth_after(ours, warmup),
        "MB",
        GROWTH_TARGET_MB,
        {"zenoh get (floor)": growth_after(floor, warmup)},
    )
    figures.add(
        "coordinator growth per 100k jobs",
        per_100k(ours, warmup),
        "MB",
        None,
        {"zenoh get (floor)": per_100k(floor, warmup)},
    )
    figures.add("coordinator + worker RSS", total, "MB", TOTAL_TARGET_MB, {"zenoh get (floor)": floor_total})
    figures.add("python objects growth after warmup", python_growth, "objects")
    floor_at = {row["jobs"]: row["coordinator_mb"] for row in floor}
    for row in ours:  # the samples, for benchmarks/plots.py
        peers = {"zenoh get (floor)": floor_at[row["jobs"]]} if row["jobs"] in floor_at else {}
        figures.add(f"coordinator RSS after {row['jobs']} jobs", row["coordinator_mb"], "MB", None, peers)
        figures.add(f"worker RSS after {row['jobs']} jobs", row["worker_mb"], "MB")
    figures.write(args.json)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--leg"]:
        leg(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]))
    else:
        main()
