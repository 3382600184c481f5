"""What the Rerun dashboard costs a run: env-steps/s with it on and off, side by side.

    .venv/bin/python benchmarks/dashboard_cost.py [--json FILE]     # about 3 minutes on 2 cores

The same trial loop as `choreograph run` (RunLoop, the scheduler, 2 local worker processes over
Zenoh on loopback), on CMA-ES Hopper-v5 (linear policy, popsize 16, 4 seeds x 320 episodes),
alternating runs without an observer and with the dashboard (curves, plus motion every 5
iterations: five times the default rate, so motion jobs are not lost in the noise). Prints the
median env-steps/s of each, their ratio (target: within 2%), and the coordinator time spent in the
dashboard's own calls per iteration.
"""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import rerun as rr  # noqa: E402
import yaml  # noqa: E402
import zenoh  # noqa: E402
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from orchestrator import local_workers, sweep  # noqa: E402
from orchestrator.coordinator import free_loopback_endpoint  # noqa: E402
from orchestrator.dashboard import Dashboard  # noqa: E402
from orchestrator.loop import RunLoop  # noqa: E402
from orchestrator.rundir import RunDir  # noqa: E402
from orchestrator.scheduler import Scheduler  # noqa: E402
from orchestrator.trials import Trial  # noqa: E402
from workers.contract import keys  # noqa: E402

REPEATS = 3
MOTION_EVERY = 5
TARGET = 0.98  # on/off
SWEEP = {
    "name": "dashboard-cost",
    "algorithm": "cma_es",
    "task": "Hopper-v5",
    "seeds": [0, 1, 2, 3],
    "budget": {"episodes": 320},
    "params": {"popsize": 16},
}


class Timed:
    """The dashboard, with the coordinator time of each of its calls recorded."""

    def __init__(self, dashboard: Dashboard):
        self.dashboard, self.seconds = dashboard, []

    def iteration(self, trial, row):
        started = time.perf_counter()
        jobs = self.dashboard.iteration(trial, row)
        self.seconds.append(time.perf_counter() - started)
        return jobs

    def side_done(self, trial, completion):
        started = time.perf_counter()
        self.dashboard.side_done(trial, completion)
        self.seconds.append(time.perf_counter() - started)


def one_run(folder: Path, with_dashboard: bool) -> tuple[float, list[float]]:
    path = folder / "sweep.yaml"
    path.write_text(yaml.safe_dump(SWEEP))
    plan = sweep.load(path)
    trials = [Trial(spec, i) for i, spec in enumerate(plan.trials)]
    endpoint = free_loopback_endpoint()
    zsession = zenoh.open(keys.config("peer", listen=[endpoint]))
    procs = local_workers.spawn(2, [endpoint], namespace=keys.DEFAULT_NAMESPACE, wait_s=30)
    scheduler = Scheduler(zsession)
    while scheduler.workers < 2:
        scheduler.wait(0.1)
    rundir = RunDir.create(folder / "run", plan.resolved)
    observer = Timed(Dashboard(rundir.path / "dashboard", trials, MOTION_EVERY)) if with_dashboard else None
    started = time.perf_counter()
    try:
        RunLoop(trials).run(scheduler, rundir, plan.checkpoint, observer=observer)
        seconds = time.perf_counter() - started
        if observer is not None:
            observer.dashboard.close()
    finally:
        local_workers.stop(procs)
        zsession.close()
        rundir.close()
    steps = sum(trial.env_steps for trial in trials)
    return steps / seconds, [] if observer is None else observer.seconds


def main() -> None:
    args = arguments(__doc__)
    figures = Figures(describe({"rerun-sdk": rr.__version__, "numpy": np.__version__}))
    rates = {False: [], True: []}
    calls: list[float] = []
    for repeat in range(REPEATS):
        for with_dashboard in (False, True) if repeat % 2 == 0 else (True, False):
            with tempfile.TemporaryDirectory() as folder:
                rate, seconds = one_run(Path(folder), with_dashboard)
            rates[with_dashboard].append(rate)
            calls += seconds
            print(f"repeat {repeat}: dashboard {'on ' if with_dashboard else 'off'} {rate:,.0f} env-steps/s")
    off, on = statistics.median(rates[False]), statistics.median(rates[True])
    print(f"median env-steps/s: off {off:,.0f}, on {on:,.0f}; on/off = {on / off:.3f} (target >= {TARGET})")
    print(
        f"dashboard calls on the coordinator: median {statistics.median(calls) * 1e3:.2f} ms, "
        f"p99 {np.percentile(calls, 99) * 1e3:.2f} ms, {len(calls)} calls"
    )
    figures.add("dashboard on/off", on / off, "ratio", TARGET)
    figures.add("env-steps/s, dashboard on", on, "env-steps/s", None, {"dashboard off": off})
    figures.add("dashboard call median", statistics.median(calls) * 1e3, "ms")
    figures.add("dashboard call p99", float(np.percentile(calls, 99)) * 1e3, "ms")
    figures.write(args.json)


if __name__ == "__main__":
    main()
