"""DAgger's expert as a controller: experiments/walk-dagger.yaml's iLQR (its horizon, iterations
and costs, from the zero plan at every state) planning every control step of a walk episode from
the held-out reference-state starts that docs/tracking.md evaluates the student on, its first action
applied. Prints, for each start, the control steps it kept the walk without a fall, and beside the
task's own step (zero actions, the same episode length) the core-seconds per simulated second each
costs: what the student would save, and whether the labels it learns from can walk at all.

With `--student RUN` (a dagger run's folder: its first trial's best student, its sweep's expert), each step
applies the expert's action plus `--share` W of the student's difference from it, a = e + W (s - e),
for each W given: 0 is the expert, 1 the student alone. Prints the steps kept and the student's mean
squared difference from the expert along the way, for each W and start: how much nearer the expert
the student has to act before its own walk would last.

    .venv/bin/python benchmarks/dagger_expert.py [--starts N] [--json FILE]   # or: make bench
    (about 9 minutes on 2 cores: one start per core)
    .venv/bin/python benchmarks/dagger_expert.py --student runs/walk-dagger-augment --share 0.5 0.75 1

Each start runs in its own process, which runs the expert's jobs itself (the workers' JobRunner,
no Zenoh): the figure is the jobs' compute, without dispatch.
"""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import argparse  # noqa: E402
import multiprocessing  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from algorithms.dagger import Dagger, _Labelling  # noqa: E402
from orchestrator import sweep  # noqa: E402
from orchestrator.errors import UserError  # noqa: E402
from orchestrator.replay import motion_job  # noqa: E402
from orchestrator.trials import trial_shape  # noqa: E402
from workers.contract import wire  # noqa: E402
from workers.contract.kinds import Record  # noqa: E402
from workers.simulation.handlers import JobRunner, actor  # noqa: E402
from workers.simulation.tasks import STATE_SPEC, Task, state_size, task_info  # noqa: E402

SWEEP = Path(__file__).resolve().parents[1] / "experiments" / "walk-dagger.yaml"
FIRST_HELD_OUT = 1_000_000  # the first of docs/tracking_results.py's held-out starts


def episode(seed: int, student: Path | None = None, share: float = 0.0) -> tuple[int, float, float, float, float]:
    """The expert, or with `student` (a run's folder) its mix with the run's best student, from the
    start `seed` draws: control steps without a fall, the simulated seconds they last, the seconds
    the expert took, the seconds the task's own step takes for as many, and the student's mean
    squared difference from the expert (nan without one)."""
    # the expert alone labels one state by its plan
    [trial] = sweep.load(_sweep(student), ["params.states=1", "params.augment=0", "params.student_cost=0"]).trials
    spec, policy, shape = trial.task, trial.policy, trial_shape(trial)
    expert = Dagger(trial.params, shape)
    runner, task = JobRunner("bench"), Task(spec)
    if student is not None:
        [saved] = motion_job(student, "c0-s0", None, seed)[1].requests
        assert isinstance(saved, Record)
        learnt = actor(task, policy, saved.params, saved.obs_mean, saved.obs_std, saved.obs_clip)
    obs, _ = task.env.reset(seed=seed)
    state, differences = np.empty(state_size(task)), list[float]()
    started, steps = time.perf_counter(), 0
    while steps < task.info.max_episode_steps:
        mujoco.mj_getState(task.env.model, task.env.data, state, STATE_SPEC)
        label(expert, runner, trial, state, obs)
        action = np.clip(expert.data_labels[-1], shape.act_low, shape.act_high)
        if student is not None:
            own = learnt(obs)
            differences.append(np.mean((own - action) ** 2))
            action = action + share * (own - action)
        obs, _, fell, _, _ = task.step(action)
        steps += 1
        if fell:
            break
    seconds = time.perf_counter() - started
    task.env.reset(seed=seed)
    zero, started = np.zeros(shape.act_dim), time.perf_counter()
    for _ in range(steps):
        task.step(zero)
    difference = float(np.mean(differences)) if differences else float("nan")
    return steps, steps * shape.frame_dt, seconds, time.perf_counter() - started, difference


def label(expert: Dagger, runner: JobRunner, trial: sweep.TrialSpec, state: np.ndarray, obs: np.ndarray) -> _Labelling:
    """The expert's labelling of physics state `state` alone (where the student sees `obs`), its jobs
    run here; the label joins the expert's dataset."""
    job = expert.labelling = _Labelling(starts=state[None].copy(), obs=obs[None])
    while expert.labelling is not None:
        requests = expert.ask()
        jobs = [wire.Job(job_id="bench", task=trial.task, policy=trial.policy, requests=(q,)) for q in requests]
        expert.tell([result for job in jobs for result in runner.run(job).results])
    return job


def check_student(run: Path, argument: str) -> None:
    """A dagger run's folder, with a best student in its first trial; else exit 2 saying why, naming
    the command line's `argument` that gave it."""
    try:
        config, _ = motion_job(run, "c0-s0", None, 0)  # reads and checks the trial's config and best student
        problem = None if config.algorithm == "dagger" else "not a dagger run"
    except UserError as exc:
        problem = str(exc)
    if problem is not None:
        print(f"{argument} {run}: {problem}", file=sys.stderr)
        sys.exit(2)


def _sweep(student: Path | None) -> Path:
    return SWEEP if student is None else student / "sweep.yaml"


def main() -> None:
    def options(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--starts", type=int, default=2, help="starts (default 2)")
        parser.add_argument("--student", type=Path, metavar="RUN", help="a dagger run whose best student to mix in")
        parser.add_argument("--share", type=float, nargs="+", metavar="W", help="the student's shares, with --student")

    args = arguments(__doc__, options)
    if args.starts < 1 or (args.student is None) != (args.share is None):
        print("--starts takes 1 or more; --student and --share go together", file=sys.stderr)
        sys.exit(2)
    if args.student is not None:
        check_student(args.student, "--student")
    figures = Figures(describe({"mujoco": mujoco.__version__, "numpy": np.__version__}))
    seeds = list(range(FIRST_HELD_OUT, FIRST_HELD_OUT + args.starts))
    shares = args.share or [0.0]
    runs = [(seed, args.student, share) for share in shares for seed in seeds]
    with multiprocessing.get_context("spawn").Pool(min(len(runs), 2)) as pool:
        episodes = pool.starmap(episode, runs)
    max_steps = task_info(sweep.load(_sweep(args.student)).trials[0].task).max_episode_steps
    for (seed, _, share), (steps, simulated, seconds, bare, difference) in zip(runs, episodes):
        mixed = f"student's share {share:g} (its difference from the expert {difference:.4f}): " if args.student else ""
        print(
            f"{mixed}start {seed}: {steps} of {max_steps} control steps without a fall ({simulated:.1f} s simulated) "
            f"in {seconds:.0f} s; the task's own step: {bare:.2f} s"
        )
    expert = statistics.median(seconds / simulated for _, simulated, seconds, _, _ in episodes)
    bare = statistics.median(b / simulated for _, simulated, _, b, _ in episodes)
    for share in shares:
        kept = [steps for (_, _, w), (steps, *_) in zip(runs, episodes) if w == share]
        survived = float(np.mean([steps == max_steps for steps in kept]))
        who = f"expert with the student's share {share:g}" if args.student else "expert"
        print(f"the {who} kept the walk for the whole episode from {survived:.0%} of {len(seeds)} starts")
        figures.add(f"{who} survived", survived, "share of starts")
    print(
        f"core-seconds per simulated second: the expert {expert:.1f}, the task's own step {bare:.3f}, "
        f"ratio {expert / bare:,.0f} (medians over the starts)"
    )
    figures.add("expert compute", expert, "core-seconds per simulated second", None, {"the task's own step": bare})
    figures.write(args.json)


if __name__ == "__main__":
    main()
