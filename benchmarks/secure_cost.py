"""What running safely across hosts costs: job round trips over plain TCP, over mutual TLS with
access control (`choreograph certs init`), and through a router, side by side; and what admitting
a worker costs (its physics fingerprint of each task).

    .venv/bin/python benchmarks/secure_cost.py [--json FILE]     # about a minute on 2 cores

Each link carries the same small job (one InvertedPendulum-v5 episode of a policy that topples it
within a few steps) through the real scheduler to one real worker process, all on loopback:
first one job at a time (the round trip), then 2,000 submitted 64 at a time (throughput; the
scheduler keeps 2 in flight per worker, so this is one worker's pipelined rate). The three links
alternate, REPEATS times; medians are printed, and the ratios to plain TCP.
"""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import importlib.metadata  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from orchestrator import certs, local_workers  # noqa: E402
from orchestrator.coordinator import free_loopback_endpoint  # noqa: E402
from orchestrator.motion import ImitateConfig, resolve  # noqa: E402
from orchestrator.scheduler import Scheduler  # noqa: E402
from workers.contract import keys, wire  # noqa: E402
from workers.contract.kinds import Evaluate  # noqa: E402
from workers.contract.policies.linear import LinearPolicy  # noqa: E402
from workers.simulation.environment import fingerprint  # noqa: E402

REPEATS = 3
SEQUENTIAL, IN_FLIGHT, PIPELINED = 300, 64, 2000
NS = keys.DEFAULT_NAMESPACE


def job(i: int) -> wire.Job:
    request = Evaluate(params=np.full(5, 3.0), obs_mean=np.zeros(4), obs_std=np.ones(4), seeds=np.array([i % 7]))
    return wire.Job(job_id=f"b/{i}", task="InvertedPendulum-v5", policy=LinearPolicy(), requests=(request,))


def measure(scheduler: Scheduler) -> tuple[float, float]:
    """(median round trip in ms, jobs/s with IN_FLIGHT in flight)."""
    trips = []
    for i in range(SEQUENTIAL):
        started = time.perf_counter()
        scheduler.submit(job(i), (i,))
        while not scheduler.wait(1.0):
            pass
        trips.append(time.perf_counter() - started)
    started, done, sent = time.perf_counter(), 0, 0
    while done < PIPELINED:
        while sent < PIPELINED and sent - done < IN_FLIGHT:
            scheduler.submit(job(SEQUENTIAL + sent), (sent,))
            sent += 1
        done += len(scheduler.wait(1.0))
    return 1e3 * statistics.median(trips), PIPELINED / (time.perf_counter() - started)


def link(name: str, folder: Path) -> tuple[float, float]:
    endpoint = free_loopback_endpoint()
    coordinator, worker, router = None, None, []
    if name == "tcp":
        conf = keys.config("peer", listen=[endpoint])
    elif name == "tls":
        endpoint = endpoint.replace("tcp/", "tls/")
        coordinator, worker = folder / "coordinator.json5", folder / "worker.json5"
        conf = keys.config("peer", listen=[endpoint], base=coordinator)
    else:  # tls through a router, both ends its clients
        endpoint = endpoint.replace("tcp/", "tls/")
        coordinator, worker = folder / "coordinator.json5", folder / "worker.json5"
        cli = [sys.executable, "-m", "orchestrator.cli", "router", "--listen", endpoint]
        router = [subprocess.Popen([*cli, "--zenoh-config", str(folder / "router.json5")], stdout=subprocess.DEVNULL)]
        time.sleep(1.0)
        conf = keys.config("client", connect=[endpoint], base=coordinator)
    session = keys.open_session(conf, name)
    procs = local_workers.spawn(1, [endpoint], namespace=NS, zenoh_config=worker, wait_s=30)
    try:
        scheduler = Scheduler(session)
        while scheduler.workers < 1:
            scheduler.wait(0.1)
        return measure(scheduler)
    finally:
        local_workers.stop(procs + router)
        session.close()


def main() -> None:
    args = arguments(__doc__)
    figures = Figures(describe({"eclipse-zenoh": importlib.metadata.version("eclipse-zenoh")}))
    links = ["tcp", "tls", "tls via router"]
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch) / "certs"
        certs.init(folder, ["127.0.0.1"], [NS])
        results: dict[str, list[tuple[float, float]]] = {name: [] for name in links}
        for _ in range(REPEATS):
            for name in links:
                results[name].append(link(name, folder))
    tcp_trip = statistics.median(r[0] for r in results["tcp"])
    tcp_rate = statistics.median(r[1] for r in results["tcp"])
    print(f"\none worker process on loopback, medians of {REPEATS} repeats")
    print(f"{'link':<16}{'round trip':>12}{'vs tcp':>8}{'jobs/s, pipelined':>24}{'vs tcp':>8}")
    for name in links:
        trip = statistics.median(r[0] for r in results[name])
        rate = statistics.median(r[1] for r in results[name])
        print(f"{name:<16}{trip:>9.3f} ms{trip / tcp_trip:>8.2f}{rate:>24,.0f}{rate / tcp_rate:>8.2f}")
        if name != "tcp":
            figures.add(f"{name} / tcp round trip", trip / tcp_trip, "ratio")
            figures.add(f"{name} / tcp jobs/s", rate / tcp_rate, "ratio")
    figures.add("tcp round trip", tcp_trip, "ms")
    figures.add("tcp jobs/s", tcp_rate, "jobs/s")

    print("\nadmitting a worker: its physics fingerprint of a task, built cold in this process")
    for label, spec in (("Hopper-v5", "Hopper-v5"), ("imitate walk", resolve(ImitateConfig(imitate="walk")))):
        seconds = []
        for _ in range(REPEATS):
            fingerprint.cache_clear()
            started = time.perf_counter()
            fingerprint(spec)
            seconds.append(time.perf_counter() - started)
        print(f"{label:<16}{1e3 * statistics.median(seconds):>9.1f} ms")
        figures.add(f"fingerprint, {label}", 1e3 * statistics.median(seconds), "ms")
    figures.write(args.json)


if __name__ == "__main__":
    main()
