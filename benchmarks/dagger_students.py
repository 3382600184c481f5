"""Whether another student would have walked on a dagger run's labels: fresh students of other
sizes (`--hidden`) and training lengths (`--epochs`), each trained as the run trains its own (its
Adam, learning rate, batch size, observation normalizer and seed) but once, on the run's whole
dataset from its last checkpoint, then run from the held-out reference-state starts that
docs/tracking.md evaluates the run's best student on (`--starts`, default all 100). Beside each,
the same student trained on the dataset before the run's last labelling, and its mean squared error
on that labelling's states: how far what it learnt carries to the states the run's student visited
next, against what the clip's phase alone predicts there (docs/phase_alone.py, as docs/tracking.md's
DAgger table does).

Prints, per student: its fit, its error on the last labelling, the share of starts that reach the
episode's end and the mean length; first the run's own best student's share and length, and the
phase alone's error.

    .venv/bin/python benchmarks/dagger_students.py RUN [--hidden 64,64 256,256 ...] [--epochs 10 30 ...]
    (about 4 minutes on 2 cores for runs/walk-dagger at the defaults; a run with more labels takes longer)

Each student trains and runs in its own process (one per core), with the workers' JobRunner (an
`evaluate` job, no Zenoh).
"""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import json  # noqa: E402
import multiprocessing  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for docs/phase_alone.py

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from dagger_expert import FIRST_HELD_OUT, check_student  # noqa: E402  (beside this script)
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from algorithms.dagger import Dagger  # noqa: E402
from docs.phase_alone import last_labelling, phase_alone_error  # noqa: E402
from orchestrator import sweep  # noqa: E402
from orchestrator.replay import motion_job  # noqa: E402
from orchestrator.trials import trial_shape  # noqa: E402
from workers.contract import wire  # noqa: E402
from workers.contract.kinds import Evaluate, Evaluated, Record  # noqa: E402
from workers.simulation.handlers import JobRunner  # noqa: E402
from workers.simulation.tasks import task_info  # noqa: E402

TRIAL = Path("trials") / "c0-s0"


class Labels:
    """A dagger run's dataset from its last checkpoint, and where in it the run's last labelling's
    states lie (their copies follow them)."""

    def __init__(self, run: Path):
        rows = [json.loads(line) for line in (run / TRIAL / "metrics.jsonl").read_text().splitlines()]
        # the last visit's row holds the dataset's size before the last labelling
        self.earlier = [r for r in rows if r.get("mean_return") is not None][-1]["dataset"]
        [trial] = sweep.load(run / "sweep.yaml").trials
        self.obs, self.labels, self.labelled = last_labelling(run / TRIAL, self.earlier, trial.params.augment)


def student(run: Path, hidden: list[int], epochs: int, starts: int) -> tuple[float, float, np.ndarray, int]:
    """A fresh student of `hidden` layers trained `epochs` passes: its fit on the whole dataset, the
    error on the last labelling's states of one trained on the data before them, its lengths from
    the held-out starts and the episode's limit."""
    torch.set_num_threads(1)
    overrides = [f"policy.hidden={hidden}", f"params.epochs={epochs}"]
    data = Labels(run)
    before, _ = _trained(run, overrides, data.obs[: data.earlier], data.labels[: data.earlier])
    new = slice(data.earlier, data.earlier + data.labelled)
    error = before._error(data.obs[new], data.labels[new])
    whole, fit = _trained(run, overrides, data.obs, data.labels)
    policy = whole.policies()["latest"]
    lengths, limit = _walk(run, overrides, policy.params, policy.obs_mean, policy.obs_std, starts)
    return fit, error, lengths, limit


def _trained(run: Path, overrides: list[str], obs: np.ndarray, labels: np.ndarray) -> tuple[Dagger, float]:
    """A fresh student trained on obs and labels, and its fit."""
    [trial] = sweep.load(run / "sweep.yaml", overrides).trials
    fresh = Dagger(trial.params, trial_shape(trial))
    fresh.data_obs, fresh.data_labels = obs, labels
    return fresh, fresh._train()


def own(run: Path, starts: int) -> tuple[np.ndarray, int]:
    """The run's best student's lengths from the held-out starts, and the episode's limit."""
    [saved] = motion_job(run, TRIAL.name, None, 0)[1].requests  # its params and normalizer, checked
    assert isinstance(saved, Record)
    return _walk(run, [], saved.params, saved.obs_mean, saved.obs_std, starts)


def _walk(run: Path, overrides: list[str], params: np.ndarray, mean: np.ndarray, std: np.ndarray, starts: int):
    [trial] = sweep.load(run / "sweep.yaml", overrides).trials
    seeds = np.arange(FIRST_HELD_OUT, FIRST_HELD_OUT + starts)
    request = Evaluate(params=params, obs_mean=mean, obs_std=std, seeds=seeds)
    job = wire.Job(job_id="bench", task=trial.task, policy=trial.policy, requests=(request,))
    [done] = JobRunner("bench").run(job).results
    assert isinstance(done, Evaluated)
    return done.lengths, task_info(trial.task).max_episode_steps


def main() -> None:
    def options(parser):
        parser.add_argument("run", type=Path, metavar="RUN", help="a dagger run's folder")
        parser.add_argument("--starts", type=int, default=100, help="held-out starts (default 100)")
        parser.add_argument(
            "--hidden", nargs="+", default=["64,64", "256,256", "1024,1024"], help="layer sizes (default 64,64 ...)"
        )
        parser.add_argument("--epochs", type=int, nargs="+", default=[10, 30, 100, 300], help="default 10 30 100 300")

    args = arguments(__doc__, options)
    try:
        sizes = [[int(n) for n in h.split(",")] for h in args.hidden]
    except ValueError:
        sizes = []
    if args.starts < 1 or not sizes or min(min(s) for s in sizes) < 1 or min(args.epochs) < 1:
        print("--starts and --epochs take 1 or more, --hidden comma-separated positive sizes", file=sys.stderr)
        sys.exit(2)
    check_student(args.run, "RUN")
    figures = Figures(describe({"mujoco": mujoco.__version__, "torch": torch.__version__}))
    data = Labels(args.run)
    phase = phase_alone_error(data.obs, data.labels, data.earlier, data.labelled)
    lengths, limit = own(args.run, args.starts)
    print(
        f"{args.run}: {len(data.obs):,} labels, the last labelling {data.labelled} states; its best student: "
        f"{np.mean(lengths == limit):.0%} of {args.starts} starts to the end, mean {lengths.mean():.1f} steps; "
        f"the phase alone's error on the last labelling {phase:.4f}"
    )
    figures.add("run's student: mean length", float(lengths.mean()), "control steps", None, {"phase alone": phase})
    grid = [(hidden, epochs) for hidden in sizes for epochs in args.epochs]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        results = pool.starmap(student, [(args.run, hidden, epochs, args.starts) for hidden, epochs in grid])
    for (hidden, epochs), (fit, error, lengths, limit) in zip(grid, results):
        name = f"hidden {','.join(map(str, hidden))}, {epochs} epochs"
        print(
            f"{name}: fit {fit:.4f}, error on the last labelling {error:.4f}; "
            f"{np.mean(lengths == limit):.0%} to the end, mean {lengths.mean():.1f} steps"
        )
        figures.add(f"{name}: mean length", float(lengths.mean()), "control steps", None, {"error": error})
    figures.write(args.json)


if __name__ == "__main__":
    main()
