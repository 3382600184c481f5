"""DAgger's expert as a controller: experiments/walk-dagger.yaml's iLQR (its horizon, iterations
and costs, from the zero plan at every state) planning every control step of a walk episode from
the held-out reference-state starts that docs/tracking.md evaluates the student on, its first action
applied. Prints, for each start, the control steps it kept the walk without a fall, and beside the
task's own step (zero actions, the same episode length) the core-seconds per simulated second each
costs: what the student would save, and whether the labels it learns from can walk at all.

    .venv/bin/python benchmarks/dagger_expert.py [--starts N] [--json FILE]   # or: make bench
    (about 9 minutes on 2 cores: one start per core)

Each start runs in its own process, which runs the expert's jobs itself (the workers' JobRunner,
no Zenoh): the figure is the jobs' compute, without dispatch.
"""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import multiprocessing  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from algorithms.dagger import Dagger, _Labelling  # noqa: E402
from orchestrator import sweep  # noqa: E402
from orchestrator.trials import trial_shape  # noqa: E402
from workers.contract import wire  # noqa: E402
from workers.simulation.handlers import JobRunner  # noqa: E402
from workers.simulation.tasks import STATE_SPEC, Task, state_size, task_info  # noqa: E402

SWEEP = Path(__file__).resolve().parents[1] / "experiments" / "walk-dagger.yaml"
FIRST_HELD_OUT = 1_000_000  # the first of docs/tracking_results.py's held-out starts


def episode(seed: int) -> tuple[int, float, float, float]:
    """The expert from the start `seed` draws: control steps without a fall, the simulated seconds
    they last, the seconds the expert took and the seconds the task's own step takes for as many."""
    [trial] = sweep.load(SWEEP, ["params.states=1"]).trials
    spec, policy, shape = trial.task, trial.policy, trial_shape(trial)
    expert = Dagger(trial.params, shape)
    runner, task = JobRunner("bench"), Task(spec)
    obs, _ = task.env.reset(seed=seed)
    state = np.empty(state_size(task))
    started, steps = time.perf_counter(), 0
    while steps < task.info.max_episode_steps:
        mujoco.mj_getState(task.env.model, task.env.data, state, STATE_SPEC)
        expert.labelling = _Labelling(starts=state[None].copy(), obs=obs[None])  # label this state alone
        while expert.labelling is not None:
            requests = expert.ask()
            jobs = [wire.Job(job_id="bench", task=spec, policy=policy, requests=(q,)) for q in requests]
            expert.tell([result for job in jobs for result in runner.run(job).results])
        action = np.clip(expert.data_labels[-1], shape.act_low, shape.act_high)
        obs, _, fell, _, _ = task.step(action)
        steps += 1
        if fell:
            break
    seconds = time.perf_counter() - started
    task.env.reset(seed=seed)
    zero, started = np.zeros(shape.act_dim), time.perf_counter()
    for _ in range(steps):
        task.step(zero)
    return steps, steps * shape.frame_dt, seconds, time.perf_counter() - started


def main() -> None:
    args = arguments(__doc__, lambda p: p.add_argument("--starts", type=int, default=2, help="starts (default 2)"))
    figures = Figures(describe({"mujoco": mujoco.__version__, "numpy": np.__version__}))
    seeds = list(range(FIRST_HELD_OUT, FIRST_HELD_OUT + args.starts))
    with multiprocessing.get_context("spawn").Pool(min(args.starts, 2)) as pool:
        episodes = pool.map(episode, seeds)
    max_steps = task_info(sweep.load(SWEEP).trials[0].task).max_episode_steps
    for seed, (steps, simulated, seconds, bare) in zip(seeds, episodes):
        print(
            f"start {seed}: {steps} of {max_steps} control steps without a fall ({simulated:.1f} s simulated) "
            f"in {seconds:.0f} s; the task's own step: {bare:.2f} s"
        )
    expert = statistics.median(seconds / simulated for _, simulated, seconds, _ in episodes)
    bare = statistics.median(b / simulated for _, simulated, _, b in episodes)
    survived = float(np.mean([steps == max_steps for steps, *_ in episodes]))
    print(f"the expert kept the walk for the whole episode from {survived:.0%} of {len(seeds)} starts")
    print(
        f"core-seconds per simulated second: the expert {expert:.1f}, the task's own step {bare:.3f}, "
        f"ratio {expert / bare:,.0f} (medians over the starts)"
    )
    figures.add("expert survived", survived, "share of starts")
    figures.add("expert compute", expert, "core-seconds per simulated second", None, {"the task's own step": bare})
    figures.write(args.json)


if __name__ == "__main__":
    main()
