"""mpc on walk, by predictive sampling and by iLQR: how much of two cores its jobs use, and its
compute per simulated second (MJPC's testspeed figure). Prints both for each planner (medians of
alternated repeats) in one go.

    .venv/bin/python benchmarks/mpc_speed.py [--json FILE]    # or: make bench   (about 2 minutes on 2 cores)

1. utilization = run env-steps/s / (2 x bare env-steps/s), for predictive sampling (iLQR's
   linearizations step MuJoCo alone, without the task's reward and observation, so its env steps
   are cheaper than the bare one and the ratio would mean nothing)
   run:  `choreograph run --workers 2` (as `python -m orchestrator.cli`, so the code beside this
         script runs) of experiments/walk-mpc.yaml and experiments/walk-mpc-ilqr.yaml for STEPS
         control steps; env steps (every sample's, rollout's, linearization's and executed step's)
         from summary.json over the trial's elapsed time.
   bare: the tracking task's own step (`Imitation.step`, walk, zero actions) in this process.
   Every step of predictive sampling's run is a step of that task, so the ratio is what the rest
   costs: the coordinator's planning, the jobs' encoding and dispatch, setting each sample's start
   state.
2. core-seconds per simulated second = 2 x the run's elapsed time / (STEPS / 30 Hz); the issue's
   target is <= 30 (MJPC's tracking demo: about 800 on 8 cores, issue 23).
"""

import os

_CLI_ENV = dict(os.environ)  # the CLI runs as a user would start it, not with this process's settings
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# ... but with the code beside this script, wherever the venv's editable install points.
_CLI_ENV["PYTHONPATH"] = os.pathsep.join([_ROOT, *filter(None, [os.environ.get("PYTHONPATH")])])
from workers.simulation.threads import pin_single_thread  # noqa: E402

pin_single_thread()  # as a worker does

import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from orchestrator.motion import ImitateConfig, resolve  # noqa: E402
from workers.simulation.motion.imitate import Imitation  # noqa: E402
from workers.simulation.tasks import Task  # noqa: E402

STEPS, REPEATS, WORKERS, BARE_STEPS = 60, 3, 2, 3000
# Each planner's sweep file, and its trial iterations per control step (ilqr: a linearization and a
# line search, after the zero plan's rollout).
SWEEPS = {
    "predictive_sampling": (Path(_ROOT) / "experiments" / "walk-mpc.yaml", STEPS),
    "ilqr": (Path(_ROOT) / "experiments" / "walk-mpc-ilqr.yaml", 2 * STEPS + 1),
}


def cli_run(run_dir: Path, planner: str) -> dict:
    sweep, iterations = SWEEPS[planner]
    command = [sys.executable, "-m", "orchestrator.cli", "run", str(sweep), "--workers", str(WORKERS)]
    overrides = [
        "-o",
        f"policy.steps={STEPS}",
        "-o",
        f"budget.iterations={iterations}",
        "-o",
        "dashboard.motion_every=0",
    ]
    done = subprocess.run(
        [*command, *overrides, "--run-dir", str(run_dir)], env=_CLI_ENV, capture_output=True, text=True
    )
    if done.returncode != 0:
        sys.exit(f"choreograph run failed ({done.returncode}):\n{done.stdout[-3000:]}{done.stderr[-3000:]}")
    [trial] = json.loads((run_dir / "summary.json").read_text())["trials"]
    return {"steps": trial["env_steps"], "seconds": trial["elapsed_s"]}


def bare_rate() -> float:
    """Env steps/s of the tracking task's step from the clip's start, early termination off so
    that every stretch is the same length."""
    spec = resolve(ImitateConfig(imitate="walk", early_termination=False, episode_seconds=BARE_STEPS / 30))
    env = Task(spec).env
    assert isinstance(env, Imitation)
    zero = np.zeros(env.act_dim)
    env.reset(seed=0, options={"time": 0.0})
    started = time.perf_counter()
    for _ in range(BARE_STEPS):
        env.step(zero)
    return BARE_STEPS / (time.perf_counter() - started)


def main() -> None:
    args = arguments(__doc__)
    figures = Figures(describe({"mujoco": mujoco.__version__, "numpy": np.__version__}))
    runs: dict[str, list[dict]] = {planner: [] for planner in SWEEPS}
    bares: list[float] = []
    with tempfile.TemporaryDirectory() as scratch:
        for repeat in range(REPEATS):
            measures = [
                *(
                    lambda planner=planner: runs[planner].append(cli_run(Path(scratch) / f"{planner}{repeat}", planner))  # noqa: B023
                    for planner in SWEEPS
                ),
                lambda: bares.append(bare_rate()),
            ]
            for measure in measures if repeat % 2 == 0 else reversed(measures):  # drifting load hits all alike
                measure()
    bare = statistics.median(bares)
    simulated = STEPS / 30.0
    print(f"tracking task's step alone, one core: {bare:,.0f} env steps/s")
    for planner, (sweep, _) in SWEEPS.items():
        run_rate = statistics.median(r["steps"] / r["seconds"] for r in runs[planner])
        core_seconds = statistics.median(WORKERS * r["seconds"] / simulated for r in runs[planner])
        print(f"mpc {planner} ({sweep.name}, {STEPS} control steps, {WORKERS} workers): {run_rate:,.0f} env steps/s")
        name = "mpc" if planner == "predictive_sampling" else f"mpc {planner}"
        if planner == "predictive_sampling":  # every env step of its run is a step of the task
            utilization = run_rate / (WORKERS * bare)
            print(f"  utilization = run / ({WORKERS} x bare): {utilization:.2f}   (medians of {REPEATS} repeats)")
            details = {"run env steps/s": run_rate, "bare env steps/s": bare}
            figures.add(f"{name} utilization", utilization, "ratio", None, details)
        print(f"  core-seconds per simulated second: {core_seconds:.1f}   (target <= 30)")
        figures.add(f"{name} core-seconds per simulated second", core_seconds, "core-s/s", 30.0)
    figures.write(args.json)


if __name__ == "__main__":
    main()
