"""What checkpointing costs the trial loop, against what an iteration costs anyway.

Per iteration the loop keeps a snapshot of each trial's state (`Trial.state()`), and every
`checkpoint.every` iterations it encodes one and writes it (fsync and rename). This measures both
for CMA-ES (Hopper-v5, linear policy, popsize 16, with 100 and 1,000 iterations of told fitness
values to carry) and PPO (Hopper-v5, MLP 64x64, after one update), and the time to rebuild each on
resume, and prints them as fractions of one iteration's worker time measured here.

    python benchmarks/checkpoint_cost.py [--json FILE]
"""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import importlib.metadata  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
import yaml  # noqa: E402
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from orchestrator import checkpoints, sweep  # noqa: E402
from orchestrator.rundir import RunDir, latest_checkpoint  # noqa: E402
from orchestrator.sweep_schema import CheckpointSpec  # noqa: E402
from orchestrator.trials import Trial  # noqa: E402
from workers.contract import wire  # noqa: E402
from workers.contract.kinds import Evaluated  # noqa: E402
from workers.simulation.handlers import JobRunner  # noqa: E402

REPEATS = 7
EVERY = CheckpointSpec().every
CMA = {"algorithm": "cma_es", "task": "Hopper-v5", "budget": {"iterations": 10_000}, "params": {"popsize": 16}}
PPO = {
    "algorithm": "ppo",
    "task": "Hopper-v5",
    "policy": {"type": "mlp", "hidden": [64, 64]},
    "budget": {"env_steps": 1_000_000},
}


def median_s(fn, repeats: int = REPEATS) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def trial_of(config: dict, folder: Path) -> Trial:
    path = folder / "sweep.yaml"
    path.write_text(yaml.safe_dump({"name": "bench", "seeds": [0], **config}))
    return Trial(sweep.load(path).trials[0], 0)


def one_iteration(trial: Trial) -> tuple[float, dict]:
    """One iteration with its jobs run in this process: (worker seconds, metrics row)."""
    runner = JobRunner("bench")
    seconds = 0.0
    for job in trial.next_jobs(workers=1):
        started = time.perf_counter()
        ok, reply = runner.handle(wire.encode(job))
        seconds += time.perf_counter() - started
        assert ok, reply
        trial.take(job.job_id, wire.decode(reply, wire.Reply, job.kind))
    return seconds, trial.finish_iteration()[0]


def tell_without_rollouts(trial: Trial, iterations: int) -> None:
    """Advance CMA-ES by fitness values alone: the history a long run carries, in seconds."""
    rng = np.random.default_rng(0)
    for _ in range(iterations):
        requests = trial.algorithm.ask()
        fake = [
            Evaluated(
                returns=rng.normal(size=1),
                lengths=np.array([100]),
                obs_count=100,
                obs_mean=np.zeros(11),
                obs_m2=np.zeros(11),
            )
            for _ in requests
        ]
        trial.algorithm.tell(fake)
        trial.iteration += 1


def measure(name: str, trial: Trial, iteration_s: float, folder: Path, figures: Figures) -> None:
    rundir = RunDir.create(folder / name.replace(" ", "_"), {})
    rundir.start_trial(trial.spec.id, {})
    state = trial.state()
    meta = trial.checkpoint_meta() | {"iteration": trial.iteration}
    data = checkpoints.encode(meta, state)
    snapshot = median_s(trial.state)
    encode = median_s(lambda: checkpoints.encode(meta, state))
    write = median_s(lambda: rundir.write_checkpoint(trial.spec.id, trial.iteration, data, keep=3))
    fresh = Trial(trial.spec, 0)
    resume = median_s(lambda: fresh.restore(latest_checkpoint(rundir.checkpoint_dir(trial.spec.id), print)[1]), 3)
    rundir.close()
    per_iteration = snapshot + (encode + write) / EVERY
    print(
        f"{name:<24} {len(data) / 1e3:7.0f} kB | snapshot {snapshot * 1e3:6.2f} ms, encode {encode * 1e3:6.2f} ms, "
        f"write {write * 1e3:6.2f} ms, resume {resume * 1e3:7.1f} ms | iteration {iteration_s * 1e3:7.1f} ms"
        f" | {per_iteration / iteration_s:6.2%} of an iteration with checkpoint.every = {EVERY}"
    )
    figures.add(f"{name}: checkpointing / iteration", per_iteration / iteration_s, "fraction")
    figures.add(f"{name}: resume", resume * 1e3, "ms")


def main() -> None:
    args = arguments(__doc__)
    figures = Figures(
        describe({"numpy": np.__version__, "torch": torch.__version__, "cma": importlib.metadata.version("cma")})
    )
    print(f"medians of {REPEATS} repeats; iteration = one iteration's rollouts (and PPO's update) on one core")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        trial = trial_of(CMA, folder)
        iteration_s = statistics.median(one_iteration(trial)[0] for _ in range(5))
        for total in (100, 1000):
            tell_without_rollouts(trial, total - trial.iteration)
            measure(f"cma_es, {total} iterations", trial, iteration_s, folder, figures)
        trial = trial_of(PPO, folder)
        collect_s, row = one_iteration(trial)
        update_s = trial.spec.params.frames_per_batch / row["update_fps"]
        measure("ppo, 64x64 MLP", trial, collect_s + update_s, folder, figures)
    figures.write(args.json)


if __name__ == "__main__":
    main()
