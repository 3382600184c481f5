"""The dispatch round trip: an empty job (a `ping`) from the coordinator to a worker and back,
through the real scheduler and one real worker process on loopback, beside the same round trip in
the libraries users would pick instead: a multiprocessing `Pool.apply`, and (where the optional
extra `pip install -c constraints.txt -e '.[bench]'` brought Ray) a Ray task and a Ray actor call.
Also the floor under ours: a bare Zenoh get answered by a bare queryable in another process.

    .venv/bin/python benchmarks/dispatch_rtt.py [--json FILE]     # about a minute on 2 cores

Each does SEQUENTIAL round trips one at a time (median and p99, after WARMUP), then PIPELINED
calls with IN_FLIGHT outstanding (calls/s); all alternate REPEATS times, and medians are printed.
choreograph's pipelined rate is one worker's: the scheduler keeps `per_worker` (2) jobs in flight
on each worker, so that it never waits on the network between two jobs.
"""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import importlib.metadata  # noqa: E402
import multiprocessing  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from typing import Any  # noqa: E402

import zenoh  # noqa: E402
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from orchestrator import local_workers  # noqa: E402
from orchestrator.coordinator import free_loopback_endpoint  # noqa: E402
from orchestrator.scheduler import Scheduler  # noqa: E402
from workers.contract import keys, wire  # noqa: E402
from workers.contract.kinds import Ping  # noqa: E402
from workers.contract.policies.linear import LinearPolicy  # noqa: E402

REPEATS = 3
WARMUP, SEQUENTIAL, IN_FLIGHT, PIPELINED = 200, 2000, 64, 10_000
TARGET_MS = 0.30
FLOOR_KEY = "dispatch-rtt/floor"

Trip = tuple[float, float, float]  # median ms, p99 ms, calls/s pipelined


def timed(call: Callable[[], object], pipelined: Callable[[int], None]) -> Trip:
    for _ in range(WARMUP):
        call()
    trips = []
    for _ in range(SEQUENTIAL):
        started = time.perf_counter()
        call()
        trips.append(time.perf_counter() - started)
    trips.sort()
    started = time.perf_counter()
    pipelined(PIPELINED)
    rate = PIPELINED / (time.perf_counter() - started)
    return 1e3 * statistics.median(trips), 1e3 * trips[int(0.99 * len(trips))], rate


# -- choreograph ------------------------------------------------------------------------------------


def ping(i: int) -> wire.Job:
    return wire.Job(job_id=f"p/{i}", task="InvertedPendulum-v5", policy=LinearPolicy(), requests=(Ping(),))


@contextmanager
def coordinator() -> Iterator[tuple[zenoh.Session, str]]:
    endpoint = free_loopback_endpoint()
    session = keys.open_session(keys.config("peer", listen=[endpoint]), "the benchmark's coordinator")
    try:
        yield session, endpoint
    finally:
        session.close()


def choreograph() -> Trip:
    with coordinator() as (session, endpoint):
        procs = local_workers.spawn(1, [endpoint], namespace=keys.DEFAULT_NAMESPACE, wait_s=30)
        try:
            scheduler = Scheduler(session)
            while scheduler.workers < 1:
                scheduler.wait(0.1)
            count = iter(range(10**9))

            def one() -> None:
                scheduler.submit(ping(next(count)), (0,))
                while not scheduler.wait(1.0):
                    pass

            def many(n: int) -> None:
                sent = done = 0
                while done < n:
                    while sent < n and sent - done < IN_FLIGHT:
                        scheduler.submit(ping(next(count)), (sent,))
                        sent += 1
                    done += len(scheduler.wait(1.0))

            return timed(one, many)
        finally:
            local_workers.stop(procs)


def zenoh_floor() -> Trip:
    """A bare get, its handler a FifoChannel, answered by a bare queryable: what Zenoh itself costs."""
    with coordinator() as (session, endpoint):
        proc = subprocess.Popen([sys.executable, __file__, "--floor-queryable", endpoint])
        try:
            while not any(reply.ok for reply in session.liveliness().get(FLOOR_KEY)):
                time.sleep(0.1)

            def one() -> None:
                for _ in session.get(FLOOR_KEY, payload=b"p", consolidation=zenoh.ConsolidationMode.NONE):
                    pass

            def many(n: int) -> None:
                outstanding = []
                for _ in range(n):
                    outstanding.append(session.get(FLOOR_KEY, payload=b"p", consolidation=zenoh.ConsolidationMode.NONE))
                    if len(outstanding) >= IN_FLIGHT:
                        for _ in outstanding.pop(0):
                            pass
                for replies in outstanding:
                    for _ in replies:
                        pass

            return timed(one, many)
        finally:
            proc.kill()
            proc.wait()


def floor_queryable(endpoint: str) -> None:
    session = zenoh.open(keys.config("client", connect=[endpoint]))
    queryable = session.declare_queryable(FLOOR_KEY, zenoh.handlers.FifoChannel(IN_FLIGHT))
    _token = session.liveliness().declare_token(FLOOR_KEY)
    while True:
        with queryable.recv() as query:
            query.reply(query.key_expr, b"p")


# -- the peers --------------------------------------------------------------------------------------


def nothing() -> None:
    return None


def pool() -> Trip:
    with multiprocessing.get_context("spawn").Pool(1) as workers:

        def many(n: int) -> None:
            outstanding = []
            for _ in range(n):
                outstanding.append(workers.apply_async(nothing))
                if len(outstanding) >= IN_FLIGHT:
                    outstanding.pop(0).get()
            for result in outstanding:
                result.get()

        return timed(lambda: workers.apply(nothing), many)


def ray_trips() -> tuple[Trip, Trip] | None:
    """Ray's daemons run only meanwhile, so that their background work does not fall on the others."""
    try:
        import ray
    except ImportError:
        return None
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        return _ray_trips(ray)
    finally:
        ray.shutdown()


def _ray_trips(ray: Any) -> tuple[Trip, Trip]:
    @ray.remote
    def task() -> None:
        return None

    @ray.remote
    class Actor:
        def call(self) -> None:
            return None

    actor = Actor.remote()
    ray.get(actor.call.remote())

    def many(remote: Callable[[], object]) -> Callable[[int], None]:
        def run(n: int) -> None:
            outstanding = []
            for _ in range(n):
                outstanding.append(remote())
                if len(outstanding) >= IN_FLIGHT:
                    ray.get(outstanding.pop(0))
            ray.get(outstanding)

        return run

    return (
        timed(lambda: ray.get(task.remote()), many(task.remote)),
        timed(lambda: ray.get(actor.call.remote()), many(actor.call.remote)),
    )


def main() -> None:
    args = arguments(__doc__)
    try:
        ray_version = importlib.metadata.version("ray")
    except importlib.metadata.PackageNotFoundError:
        ray_version = "not installed (pip install -c constraints.txt -e '.[bench]')"
    figures = Figures(describe({"eclipse-zenoh": importlib.metadata.version("eclipse-zenoh"), "ray": ray_version}))
    results: dict[str, list[Trip]] = {}
    for _ in range(REPEATS):
        runs = {"choreograph": choreograph(), "zenoh get (floor)": zenoh_floor(), "Pool.apply": pool()}
        peers = ray_trips() if ray_version[0].isdigit() else None
        if peers is not None:
            runs["Ray task"], runs["Ray actor call"] = peers
        for name, trip in runs.items():
            results.setdefault(name, []).append(trip)

    def median(name: str, field: int) -> float:
        return statistics.median(trip[field] for trip in results[name])

    print(f"\nan empty job and back, one worker process on loopback; medians of {REPEATS} repeats")
    print(f"{'':<20}{'median':>10}{'p99':>10}{'calls/s, ' + str(IN_FLIGHT) + ' in flight':>26}")
    for name in results:
        print(f"{name:<20}{median(name, 0):>7.3f} ms{median(name, 1):>7.3f} ms{median(name, 2):>26,.0f}")
    ours = median("choreograph", 0)
    print(f"\nchoreograph's median round trip: {ours:.3f} ms (target <= {TARGET_MS} ms)")
    peers = {name: median(name, 0) for name in results if name != "choreograph"}
    for name, theirs in peers.items():
        print(f"  {name}: {theirs:.3f} ms, {theirs / ours:.2f}x ours")
    if "Ray task" not in results:
        print("  Ray: not installed, so no Ray figures (pip install -c constraints.txt -e '.[bench]')")
    figures.add("round trip median", ours, "ms", TARGET_MS, peers)
    figures.add("round trip p99", median("choreograph", 1), "ms", None, {n: median(n, 1) for n in peers})
    figures.add("pipelined", median("choreograph", 2), "calls/s", None, {n: median(n, 2) for n in peers})
    for name, target in (("Ray task", 4.0), ("Ray actor call", 2.0)):
        if name in peers:
            figures.add(f"{name} / choreograph round trip", peers[name] / ours, "ratio", target)
    figures.write(args.json)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--floor-queryable"]:
        floor_queryable(sys.argv[2])
    else:
        main()
