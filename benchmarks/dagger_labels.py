"""How rough DAgger's labels are in the state: experiments/walk-dagger.yaml's expert (its iLQR from
the zero plan, as benchmarks/dagger_expert.py runs it) labels states off the clip, as a student's
are, and the same states moved a little. Each state is one of the held-out reference-state starts
that docs/tracking.md evaluates the student on, walked `--wander` control steps (default 10) with
actions drawn from N(0, 0.13^2): a mean square of 0.017, about the students' own difference from
the expert along their walks (benchmarks/README.md). Each move is dx ~ N(0, diag(s on the
positions, 10 s on the velocities)^2) in the tangent space, for each scale s.

Prints the labels' own mean square, and per scale the mean and median over the moves of the label's
change, |u(x + dx) - u(x)|^2, and of what the expert's own feedback there leaves of it,
|u(x + dx) - u(x) - K_0 dx|^2 (each a mean over the actions). A student is a smooth function of
what it sees, so what the feedback does not predict, at moves far smaller than a student's own
errors, is noise it cannot fit.

    .venv/bin/python benchmarks/dagger_labels.py [--starts N] [--wander K] [--moves M] [--scales S ...]
    (about 2 minutes on 2 cores at the defaults: one start per core)

Each start runs in its own process, which runs the expert's jobs itself (the workers' JobRunner,
no Zenoh).
"""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import multiprocessing  # noqa: E402
import sys  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dagger_expert import FIRST_HELD_OUT, SWEEP, label  # noqa: E402  (beside this script)
from report import Figures, arguments, describe  # noqa: E402

from algorithms.dagger import Dagger  # noqa: E402
from orchestrator import sweep  # noqa: E402
from orchestrator.trials import trial_shape  # noqa: E402
from workers.simulation.handlers import JobRunner  # noqa: E402
from workers.simulation.tasks import STATE_SPEC, Task, state_size  # noqa: E402

WANDER_SD = 0.13  # the wandering actions' standard deviation (rad of PD target offset)


def changes(seed: int, wander: int, scales: list[float], moves: int) -> tuple[float, list[list[tuple[float, float]]]]:
    """The label's mean square at the state `wander` steps from the start `seed` draws, and per
    scale per move the label's change and what K_0 dx leaves of it (mean squares over the actions)."""
    # one copy per labelling, so that the labelling keeps K_0 (`feedback`); the copy itself is unused
    [trial] = sweep.load(SWEEP, ["params.states=1", "params.augment=1", "params.student_cost=0"]).trials
    shape = trial_shape(trial)
    expert, runner, task = Dagger(trial.params, shape), JobRunner("bench"), Task(trial.task)
    rng, nv = np.random.default_rng(seed), shape.state.nv
    obs, _ = task.env.reset(seed=seed)
    for _ in range(wander):
        obs, _, _, _, _ = task.step(np.clip(rng.normal(0.0, WANDER_SD, shape.act_dim), shape.act_low, shape.act_high))
    start = np.empty(state_size(task))
    mujoco.mj_getState(task.env.model, task.env.data, start, STATE_SPEC)
    job = label(expert, runner, trial, start, obs)
    assert job.actions is not None and job.feedback is not None
    u, feedback = job.actions[0, 0], job.feedback[0]
    moved, found = np.empty_like(start), []
    for scale in scales:
        per_scale = []
        for _ in range(moves):
            dx = rng.standard_normal(feedback.shape[1]) * scale
            dx[nv:] *= 10  # velocities ten times as far, as the copies' default spreads (0.02 and 0.2)
            task.move_to(start, dx)
            mujoco.mj_getState(task.env.model, task.env.data, moved, STATE_SPEC)
            there = label(expert, runner, trial, moved, obs)  # obs only pairs the label; not used here
            assert there.actions is not None
            change = there.actions[0, 0] - u
            per_scale.append((float(np.mean(change**2)), float(np.mean((change - feedback @ dx) ** 2))))
        found.append(per_scale)
    return float(np.mean(u**2)), found


def main() -> None:
    def options(parser):
        parser.add_argument("--starts", type=int, default=6, help="held-out starts (default 6)")
        parser.add_argument("--wander", type=int, default=10, help="steps off the clip first (default 10)")
        parser.add_argument("--moves", type=int, default=8, help="moves per start and scale (default 8)")
        parser.add_argument(
            "--scales", type=float, nargs="+", default=[1e-4, 1e-3, 1e-2], help="default 1e-4 1e-3 1e-2"
        )

    args = arguments(__doc__, options)
    if args.starts < 1 or args.moves < 1 or args.wander < 0 or min(args.scales) <= 0:
        print("--starts and --moves take 1 or more, --wander 0 or more, --scales positive numbers", file=sys.stderr)
        sys.exit(2)
    figures = Figures(describe({"mujoco": mujoco.__version__, "numpy": np.__version__}))
    seeds = range(FIRST_HELD_OUT, FIRST_HELD_OUT + args.starts)
    with multiprocessing.get_context("spawn").Pool(min(args.starts, 2)) as pool:
        results = pool.starmap(changes, [(seed, args.wander, args.scales, args.moves) for seed in seeds])
    own = float(np.mean([square for square, _ in results]))
    print(f"the labels' own mean square: {own:.2e} ({args.starts} starts, {args.wander} steps off the clip)")
    figures.add("labels' mean square", own, "rad^2")
    for i, scale in enumerate(args.scales):
        change, left = np.array([pair for _, found in results for pair in found[i]]).T
        print(
            f"moved by {scale:g} (velocities {10 * scale:g}), {len(change)} moves: the label's change "
            f"{change.mean():.2e} (median {np.median(change):.2e}), of which K_0 dx leaves {left.mean():.2e} "
            f"(median {np.median(left):.2e}); {change.mean() / own:.1%} of the labels' own mean square"
        )
        figures.add(
            f"label change at {scale:g}", float(change.mean()), "rad^2", None, {"after K_0 dx": float(left.mean())}
        )
    figures.write(args.json)


if __name__ == "__main__":
    main()
