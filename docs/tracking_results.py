"""docs/tracking.md, made from run directories of tracking tasks: what samcon and mpc reconstructed,
how often a feedback policy, the planner itself, PPO's and DAgger's policies and their linear
expansions survive pushed starts, DAgger's student, PPO's progress, and the pictures of the runs.

    python docs/tracking_results.py RUN_DIR... [--out docs/tracking.md]

Numbers that training does not log are computed here with the workers' own code: the zero-offset
baseline of a samcon trial, a feedback policy's episodes on seeds it was not trained on, where a
time-varying LQR's pushed starts first touch the floor otherwise than its trajectory, and an MLP
policy's first-order expansion along its own walk.
The document is made of sections (docs/sections.py): a run of the script remakes the rows of its
runs' sweep files and keeps the other sections and rows (`sections.with_kept_rows`). Needs matplotlib
(`pip install 'choreograph[docs]'`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from algorithms.common.interface import Policy  # noqa: E402
from algorithms.dagger import DaggerParams  # noqa: E402
from algorithms.ilqr import IlqrParams  # noqa: E402
from algorithms.mpc import MpcParams  # noqa: E402
from docs import sections  # noqa: E402
from docs.phase_alone import NEIGHBOURS, last_labelling, phase_alone_error  # noqa: E402
from docs.results import read_run  # noqa: E402
from orchestrator import motion  # noqa: E402
from orchestrator.replay import trial_config  # noqa: E402
from orchestrator.rundir import read_policy  # noqa: E402
from orchestrator.sweep import resolved_policy  # noqa: E402
from orchestrator.sweep_schema import TrialConfig  # noqa: E402
from workers.contract import wire  # noqa: E402
from workers.contract.kinds import Evaluate, Evaluated  # noqa: E402
from workers.contract.motion import TRACKING_COLUMNS, ImitateSpec  # noqa: E402
from workers.contract.planning import Simulate, Simulated  # noqa: E402
from workers.contract.policies import PolicySpec, layout, pack, unflatten  # noqa: E402
from workers.contract.policies.feedback import FeedbackPolicy  # noqa: E402
from workers.contract.policies.time_varying import TimeVaryingPolicy  # noqa: E402
from workers.simulation.handlers import JobRunner, actor  # noqa: E402
from workers.simulation.motion.clip import parse  # noqa: E402
from workers.simulation.rollout import run_episode  # noqa: E402
from workers.simulation.tasks import Task, task_info  # noqa: E402

# The errors the samcon and mpc tables show, as columns of tracking rows.
SHOWN_ERRORS = ("root_error", "body_error", "body_rotation_error", "joint_angle_error", "end_effector_error")
SHOWN = [TRACKING_COLUMNS.index(name) for name in SHOWN_ERRORS]
HELD_OUT_SEEDS = np.arange(1_000_000, 1_000_100)  # never drawn by a trial's generator in practice
PUSHES = (0.0001, 0.001, 0.01, 0.05, 0.3)  # m/s: the time-varying LQR's starts, up to the feedback table's
FEEDBACK_CYCLES = 3  # the feedback table's episodes: three of the clip's cycles from its start
MILESTONES = (250_000, 500_000, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 5_000_000)


HEADER = [
    "# Tracking motion clips",
    "",
    "Made by `docs/tracking_results.py` (do not edit by hand) from run directories of `choreograph run",
    "experiments/<name>.yaml` with the sweep files named below, recorded with the tracking reward as DeepMimic's",
    "`CalcRewardImitate` computes it. Each section says the command and the runs it was made from.",
    "",
]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("tracking.md"))
    args = parser.parse_args()
    runs = [read_run(run_dir) for run_dir in args.runs]
    old = args.out.read_text() if args.out.exists() else ""
    before, remade = sections.read(old), {run["sweep"]["name"] for run in runs}
    made = {}
    for key, lines in made_sections(runs, args.out.parent).items():
        made[key] = sections.with_kept_rows(before.get(key, ""), "\n".join(lines) + "\n", remade)
    args.out.write_text(sections.merged("\n".join(HEADER) + "\n", old, made))
    kept = [key for key in before if key not in made]
    print(f"wrote {args.out}: made {', '.join(made) or 'none'}; kept {', '.join(kept) or 'none'}")


def made_sections(runs: list[dict], out: Path) -> dict[str, list[str]]:
    """The sections these runs make, by key, each saying the command that made it. Clips imported from
    BVH have their own section, so that re-importing them remakes their rows alone."""
    imported = [r for r in runs if r["algorithm"] in ("samcon", "mpc") and _imported(r)]
    pushed = [r for r in runs if r["algorithm"] == "mpc" and r["task"].get("perturb_start")]
    bundled = [r for r in runs if r not in imported and r not in pushed]
    groups = {
        "samcon": ([r for r in bundled if r["algorithm"] == "samcon"], _samcon),
        "mpc": ([r for r in bundled if r["algorithm"] == "mpc"], _mpc),
        "imported": (imported, _imported_clips),
        "feedback": ([r for r in runs if r["sweep"].get("policy", {}).get("type") == "feedback"], _feedback),
        "pushed": (pushed, _pushed),
        "tvlqr": ([r for r in runs if r["algorithm"] == "ilqr" and r["sweep"].get("policy", {}).get("a_hat")], _tvlqr),
        "dagger": ([r for r in runs if r["algorithm"] == "dagger"], _dagger),
        "mlp-pushed": ([r for r in runs if r["algorithm"] in ("ppo", "dagger")], _mlp_pushed),
    }
    made = {key: _made_by(chosen, make(chosen)) for key, (chosen, make) in groups.items() if chosen}
    for run in runs:
        if run["algorithm"] == "ppo":
            made[f"ppo-{run['task']['imitate']}"] = _made_by([run], _ppo(run, out))
    pictured = [run for run in runs if _pictures([run], out)]
    if pictured:
        made["pictures"] = _made_by(pictured, _pictures(pictured, out))
    return made


def _made_by(runs: list[dict], lines: list[str]) -> list[str]:
    """A section's lines with the command that made it under its heading."""
    command = "python docs/tracking_results.py " + " ".join(str(run["dir"]) for run in runs)
    return [*lines[:2], f"Made by `{command}`.", "", *lines[2:]]


def _imported(run: dict) -> bool:
    """Whether the run tracks clip files rather than bundled clips."""
    return any(_trial(run, folder)[2].clip not in motion.NAMED for folder in (run["dir"] / "trials").iterdir())


def _pictures(runs: list[dict], out: Path) -> list[str]:
    """The pictures `docs/render_dashboard.py RUN_DIR --name tracking-<run name>` made, where there are some."""
    lines = []
    for run in runs:
        name = run["sweep"]["name"]
        for view in ("motion", "curves"):
            picture = out / f"tracking-{name}-{view}.png"
            if picture.exists():
                lines += [f"![{name}: the {view} recording]({picture.name})", ""]
    if not lines:
        return []
    return [
        "## Pictures",
        "",
        "The character (orange) and its ghost (the clip's reference, blue) at the end of the runs, and",
        "their curves, rendered headless by `python docs/render_dashboard.py RUN_DIR --name tracking-NAME`:",
        "",
        *lines,
    ]


def _trial(run: dict, folder: Path | None = None) -> tuple[Path, TrialConfig, ImitateSpec]:
    folder = folder or run["dir"] / "trials" / "c0-s0"
    config = trial_config(folder)
    task = motion.resolve(config.task)
    assert isinstance(task, ImitateSpec)
    return folder, config, task


def _clip(task: ImitateSpec) -> str:
    """A named clip's name, a clip file's name without its folder."""
    return Path(task.clip).stem


def _run(job: wire.Job) -> list:
    return list(JobRunner("docs").run(job).results)


def _samcon(runs: list[dict]) -> list[str]:
    return [
        "## samcon: open-loop control reconstructed from the clip's start",
        "",
        "Tracking errors are means over the sequence's control steps (30 per second), after each step:",
        "the root's position error, the mean body position error relative to the root, the mean",
        "body rotation error, the mean joint angle error (each joint's local rotation against the",
        "clip's) and the mean end-effector error (hands and feet, each relative to its",
        "character's root in its heading frame, as DeepMimic's reward takes them: `root_error`,",
        "`body_error`, `body_rotation_error`, `joint_angle_error`, `end_effector_error`). Zero offsets is PD control",
        "towards the reference alone, from the same start (its errors until it fell). The",
        "tracking cost is the sum over steps of 1 - DeepMimic's reward, and a full step's cost for each",
        "step a fall took from a window. Wall time on this machine's 2 cores, coordinator and 2 local",
        "workers.",
        "",
        *_samcon_table(runs),
    ]


def _samcon_table(runs: list[dict]) -> list[str]:
    lines = [
        "| clip | sweep file | steps (s) | samples x windows | root (m) | body (m) | body rotation (rad) "
        "| joint angle (rad) | end effector (m) | cost "
        "| zero offsets: root, body, body rotation, joint angle, end effector, cost | wall time |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    trials = [(run, folder) for run in runs for folder in sorted((run["dir"] / "trials").iterdir())]
    for run, trial in trials:
        folder, config, task = _trial(run, trial)
        with np.load(folder / "best_policy.npz") as saved:
            offsets, tracking = saved["offsets"], saved["tracking"]
        steps, dt = len(offsets), task_info(task).frame_dt
        zero = Simulate(start=np.zeros(0), offsets=np.zeros_like(offsets), sigma=0.0, noise_seed=0)
        [base] = _run(wire.Job(job_id="docs/zero", task=task, policy=config.policy, requests=(zero,)))
        assert isinstance(base, Simulated)
        rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
        params = run["sweep"]["params"]
        mean, zero_mean = tracking[:, SHOWN].mean(axis=0), base.tracking[:, SHOWN].mean(axis=0)
        fell = f" (fell at step {len(base.tracking)})" if base.ended else ""
        lines.append(
            f"| {_clip(task)} | `experiments/{run['sweep']['name']}.yaml` | {steps} ({steps * dt:.2f}) "
            f"| {params['samples']} x {len(rows)} | {' | '.join(f'{e:.3f}' for e in mean)} "
            f"| {rows[-1]['best_cost']:.2f} | {', '.join(f'{e:.3f}' for e in zero_mean)}, "
            f"{base.cost:.2f}{fell} | {rows[-1]['elapsed_s']:.0f} s |"
        )
    return [*lines, ""]


def _mpc(runs: list[dict]) -> list[str]:
    return [
        "## mpc: model-predictive control from the clip's start",
        "",
        "The executed steps' tracking errors, means over the steps (30 per second) as in samcon's table;",
        "success is the share of steps within ProtoMotions' rule (mean distance of the bodies from",
        "the reference's at most 0.5 m), and compute is the run's wall time per simulated second",
        "times this machine's 2 cores (coordinator and 2 local workers), for a run of one trial (the",
        "trials of a sweep share the workers); with the mean cost per step (1 - reward), the two",
        "figures MJPC's testspeed reports. Samples: a sampling planner's per control step (its noise:",
        "sigma (rad) at each step, or at knots over the horizon), or the ilqr planner's line search",
        "step sizes (besides 0) after one linearization per step of the horizon.",
        "",
        *_mpc_table(runs),
    ]


def _mpc_table(runs: list[dict]) -> list[str]:
    lines = [
        "| clip | sweep file | planner | samples x horizon | noise | steps (s) | ended | root (m) | body (m) "
        "| body rotation (rad) | joint angle (rad) | end effector (m) | success | cost per step | wall time "
        "| core-s per simulated s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        folders = sorted((run["dir"] / "trials").iterdir())
        for folder in folders:
            config = trial_config(folder)
            task = motion.resolve(config.task)
            assert isinstance(task, ImitateSpec)
            params = config.algorithm_params()
            assert isinstance(params, MpcParams)
            with np.load(folder / "best_policy.npz") as saved:
                tracking, fell = saved["tracking"], bool(saved["fell"])
            last = json.loads((folder / "metrics.jsonl").read_text().splitlines()[-1])
            wall, cost = last["elapsed_s"], 1.0 - last["best_return"] / len(tracking)
            mean = tracking[:, SHOWN].mean(axis=0)
            seconds = len(tracking) * task_info(task).frame_dt
            ilqr = params.planner == "ilqr"
            noise = "-" if ilqr else f"{params.sigma:g}" + (f", {params.knots} knots" if params.knots else "")
            samples = f"{params.line_search} steps" if ilqr else str(params.samples)
            compute = f"{2 * wall / seconds:.1f}" if len(folders) == 1 else f"({len(folders)} trials at once)"
            lines.append(
                f"| {_clip(task)} | `experiments/{run['sweep']['name']}.yaml` | {params.planner} "
                f"| {samples} x {params.horizon:g} s | {noise} | {len(tracking)} ({seconds:.1f}) "
                f"| {'fell' if fell else 'no fall'} | {' | '.join(f'{e:.3f}' for e in mean)} "
                f"| {1.0 - tracking[:, -1].mean():.0%} | {cost:.3f} | {wall:.0f} s | {compute} |"
            )
    return [*lines, ""]


def _imported_clips(runs: list[dict]) -> list[str]:
    lines = [
        "## Clips imported from BVH",
        "",
        "Clips that `choreograph clip import` made from BVH files (docs/import.md; each sweep file's comment",
        "gives the commands), tracked over their length with the columns of samcon's and mpc's tables above.",
        "",
    ]
    for algorithm, table in (("samcon", _samcon_table), ("mpc", _mpc_table)):
        chosen = [run for run in runs if run["algorithm"] == algorithm]
        if chosen:
            lines += [f"### {algorithm}", "", *table(chosen)]
    return lines


def _survival(task: ImitateSpec, policy, params: np.ndarray) -> str:
    """Of held-out pushed starts: the share that reach the episode's end, the share that walk one
    cycle, and their mean length."""
    info = task_info(task)
    request = Evaluate(
        params=params, obs_mean=np.zeros(info.obs_dim), obs_std=np.ones(info.obs_dim), seeds=HELD_OUT_SEEDS
    )
    [done] = _run(wire.Job(job_id="docs/feedback", task=task, policy=policy, requests=(request,)))
    assert isinstance(done, Evaluated)
    return _shares(task, done.lengths)


def _shares(task: ImitateSpec, lengths: np.ndarray) -> str:
    """The share of the episodes that reach the end, the share that walk one cycle, their mean length."""
    info = task_info(task)
    cycle = round(clip_duration(task) / info.frame_dt)
    whole, one = np.mean(lengths == info.max_episode_steps), np.mean(lengths >= cycle)
    return f"{whole:.0%}, {one:.0%}, {lengths.mean():.0f} steps"


def clip_duration(task: ImitateSpec) -> float:
    return parse(task.clip_text, task.clip).duration


def _feedback(runs: list[dict]) -> list[str]:
    lines = [
        "## A feedback policy around an open-loop walk (samcon's or mpc's)",
        "",
        f"Episodes start at the clip's start with the root pushed (`perturb_start`, m/s, seeded) and last "
        f"`episode_seconds`; a start survives when no body but the feet touches the ground until then. "
        f"{len(HELD_OUT_SEEDS)} pushed starts the training never saw, for the best policy found and for "
        f"the open-loop sequence alone (M = 0):",
        "",
        "| sweep file | a_hat: steps (from) | push (m/s) | episode: clip cycles | M "
        "| feedback: survived, walked a cycle, mean length | open loop alone: the same | env steps of training "
        "| wall time |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        folder, config, task = _trial(run)
        policy = motion.resolve_policy(config.policy, task)
        info = task_info(task)
        with np.load(folder / "best_policy.npz") as saved:
            params = np.concatenate([saved[name].ravel() for name, _ in layout(policy, info.obs_dim, info.act_dim)])
        closed, opened = _survival(task, policy, params), _survival(task, policy, np.zeros_like(params))
        rows = run["trials"][0]
        seconds = info.max_episode_steps * info.frame_dt
        cycles = seconds / clip_duration(task)
        shape = "full" if getattr(policy, "rank", None) is None else f"rank {policy.rank}"
        assert isinstance(policy, FeedbackPolicy)
        source = trial_config(Path(policy.a_hat)).algorithm
        lines.append(
            f"| `experiments/{run['sweep']['name']}.yaml` | {len(policy.offsets)} ({source}) "
            f"| {task.perturb_start:g} | {cycles:.1f} ({seconds:.1f} s) | {shape} "
            f"| {closed} | {opened} | {rows[-1]['env_steps']:,} "
            f"| {rows[-1]['elapsed_s']:.0f} s |"
        )
    return [*lines, ""]


def _pushed(runs: list[dict]) -> list[str]:
    lines = [
        "## mpc from the pushed starts",
        "",
        "The planner itself from pushed starts, one trial per held-out push (the trial's seed draws it, as",
        "an evaluation's episode seed does, so these are the first of the feedback table's pushes): the share",
        "of trials that reach the episode's end without a fall, the share that walk one cycle, the mean",
        "length, and the executed steps' mean root error.",
        "",
        "| sweep file | planner | push (m/s) | episode: clip cycles | trials | survived, walked a cycle, mean length "
        "| root (m) | wall time |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        lengths, fell, root = [], [], []
        for folder in sorted((run["dir"] / "trials").iterdir()):
            _, config, task = _trial(run, folder)
            with np.load(folder / "best_policy.npz") as saved:
                lengths.append(len(saved["tracking"]))
                fell.append(bool(saved["fell"]))
                root.append(saved["tracking"][:, TRACKING_COLUMNS.index("root_error")].mean())
        info, params = task_info(task), config.algorithm_params()
        assert isinstance(params, MpcParams)
        seconds = info.max_episode_steps * info.frame_dt
        cycle = round(clip_duration(task) / info.frame_dt)
        whole = np.mean([n == info.max_episode_steps and not f for n, f in zip(lengths, fell)])
        wall = max(rows[-1]["elapsed_s"] for rows in run["trials"].values())  # the trials share the workers
        lines.append(
            f"| `experiments/{run['sweep']['name']}.yaml` | {params.planner}, {params.horizon:g} s "
            f"| {task.perturb_start:g} | {seconds / clip_duration(task):.1f} ({seconds:.1f} s) | {len(lengths)} "
            f"| {whole:.0%}, {np.mean(np.array(lengths) >= cycle):.0%}, {np.mean(lengths):.0f} steps "
            f"| {np.mean(root):.3f} | {wall:.0f} s |"
        )
    return [*lines, ""]


def _tvlqr(runs: list[dict]) -> list[str]:
    lines = [
        "## A time-varying LQR around the mpc walk, by push size",
        "",
        "ilqr's gains around a sequence it is given (`a_hat`): a_t = a_hat_t + K_t (x - x_t) on the full physics",
        "state, from one linearization of the sequence's steps. From the feedback table's starts, their pushes",
        "scaled to each size (the largest are that table's), beside the sequence alone: the share that reach",
        "the episode's end without a fall, the share that walk one cycle, and the mean length.",
        "",
        "Why so few: a step's linearization holds only while the feet touch the floor at the same points, and",
        "the trajectory's own contact points (pairs of geoms, with their multiplicity: a box foot touches the",
        "plane at up to four corners) change from one step to the next at most of its steps (the last column but",
        "one). Under the LQR, the share of the starts whose contact points come to differ from the trajectory's",
        "after the same step, the median of that step, and the medians of the deviation's norm (x - x_t, as the",
        "gains see it) the step before and at it: where they first differ, the deviation jumps in that one",
        "step, at the smaller pushes from thousandths or less to tenths, and not every start recovers. That is",
        "not all of it: PPO's walk changes its contact points about as often, and a linear feedback around it,",
        "its policy's own first-order expansion, keeps most of the largest pushes up (the section on PPO's and",
        "DAgger's policies from these starts).",
        "",
        "| sweep file | a_hat: steps | costs: position, velocity, action, drift | push (m/s) "
        "| time-varying LQR: survived, walked a cycle, mean length | open loop alone: the same "
        "| contacts differ: share, step, deviation before and at it | the trajectory's contact changes | wall time |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        folder, config, task = _trial(run)
        policy = resolved_policy(config.policy, task)
        assert isinstance(policy, TimeVaryingPolicy)
        info, params = task_info(task), config.algorithm_params()
        assert isinstance(params, IlqrParams)
        saved = read_policy(folder / "best_policy.npz", policy, info.obs_dim, info.act_dim)
        arrays = unflatten(policy, info.obs_dim, info.act_dim, saved.params)
        opened = pack(policy, info.obs_dim, info.act_dim, {**arrays, "gains": np.zeros_like(arrays["gains"])})
        drift = "as position" if params.drift_cost is None else f"{params.drift_cost:g}"
        costs = f"{params.position_cost:g}, {params.velocity_cost:g}, {params.action_cost:g}, {drift}"
        wall = run["trials"][0][-1]["elapsed_s"]
        own = [points for points, _ in _contacts_per_step(task, policy, saved.params, arrays["states"], [0])[0]]
        changes = f"{sum(a != b for a, b in zip(own, own[1:]))} of {len(own) - 1}"
        for push in PUSHES:
            pushed = task.model_copy(update={"perturb_start": push})
            lines.append(
                f"| `experiments/{run['sweep']['name']}.yaml` | {policy.steps} | {costs} | {push:g} "
                f"| {_survival(pushed, policy, saved.params)} | {_survival(pushed, policy, opened)} "
                f"| {_contacts_differ(pushed, policy, saved.params, arrays['states'], own)} | {changes} "
                f"| {wall:.0f} s |"
            )
    return [*lines, ""]


def _contacts_per_step(
    spec: ImitateSpec, policy: TimeVaryingPolicy, params: np.ndarray, states: np.ndarray, seeds
) -> list[list[tuple[tuple, float]]]:
    """Each start's episode under the policy: after its reset and after each step i while there is a
    states[i], its contact points (pairs of geoms, with their multiplicity) and the norm of its
    deviation from states[i]."""
    task = Task(spec)
    info, data = task.info, task.env.data
    policy_actor = actor(task, policy, params, np.zeros(info.obs_dim), np.ones(info.obs_dim), 0.0)
    episodes: list[list[tuple[tuple, float]]] = []

    def seen(i: int) -> None:
        if i < len(states):
            episodes[-1].append((_contact_points(data), float(np.linalg.norm(task.deviation_from(states[i])))))

    for seed in seeds:
        episodes.append([])
        run_episode(task, policy_actor, int(seed), np.empty((info.max_episode_steps, info.obs_dim)), seen)
    return episodes


def _contact_points(data: mujoco.MjData) -> tuple:
    """The pairs of geoms in contact, sorted, each as often as it touches (a box on a plane: up to 4)."""
    return tuple(sorted(map(tuple, np.sort(data.contact.geom[: data.ncon], axis=1).tolist())))


def _contacts_differ(
    spec: ImitateSpec, policy: TimeVaryingPolicy, params: np.ndarray, states: np.ndarray, own: list[tuple]
) -> str:
    """Of the held-out starts: the share whose contact points after a step first differ from the
    trajectory's own (`own`) after the same step, the median of that step, and the medians of the
    deviation's norm the step before and at it."""
    first, before, at = [], [], []
    for episode in _contacts_per_step(spec, policy, params, states, HELD_OUT_SEEDS):
        step = next((i for i in range(1, min(len(episode), len(own))) if episode[i][0] != own[i]), None)
        if step is not None:
            first.append(step)
            before.append(episode[step - 1][1])
            at.append(episode[step][1])
    if not first:
        return "none"
    share = len(first) / len(HELD_OUT_SEEDS)
    return f"{share:.0%}, step {np.median(first):.0f}, {np.median(before):.2g} and {np.median(at):.2g}"


def _dagger(runs: list[dict]) -> list[str]:
    lines = [
        "## DAgger: an MLP distilled from iLQR",
        "",
        f"The best student (the highest mean return of a visit) on {len(HELD_OUT_SEEDS)} starts the training never",
        "saw, at seeded times of the clip (reference state initialization), for the task's `episode_seconds`: the",
        "share that reach the episode's end without a fall, the mean length, and the mean joint angle and",
        "end-effector errors (each episode's mean over its steps, until its end or its fall). The student starts",
        "from zero, or as another trial's best policy (`policy.init`: PPO's walker), shown with the same numbers",
        "on the same starts; beside the DAgger iterations, the one whose visit gave the best student. The expert",
        "leaves the character's drift over the floor alone (`drift_cost` 0), which the student, seeing the",
        "character from its root, could not learn to correct. Labels count the perturbed copies of each labelled",
        "state (`augment`) with it. The student's mean squared error on the dataset",
        "after its last training (its fit), and on the states of each labelling before it trained on them",
        "(how far what it learnt carries to the states it visits next), at the first labelling (a student from",
        "zero outputs near zero: about the labels' own mean square) and the last. The expert itself,",
        "planning every step from the first of these starts, is `benchmarks/dagger_expert.py`; with `--student`",
        "it mixes a run's student into the expert's actions, which says how much nearer the expert the student",
        "has to act before it walks (benchmarks/README.md). With a `student_cost` the expert labels, of its",
        "near-optimal plans, one near what the student would do along it (guided policy search's agreement",
        "term), so the student's errors on those labels are not comparable with the others'. Beside the last",
        "error, that of a predictor that knows only the clip's phase: each of those states' label guessed as the",
        f"mean of the {NEIGHBOURS} earlier labels nearest it in phase (from the run's last checkpoint's dataset). A",
        "student no better than that has learnt nothing of how the labels depend on where the character is.",
        "",
        "| sweep file | starts as | DAgger iterations (the best student's) | copies per state | student cost "
        "| labels | episode (s) "
        "| student: reached the end, mean length; joint angle, end effector | fit "
        "| error on the next states: first, last | the phase alone's error on the last | env steps of training "
        "| wall time |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        folder, config, task = _trial(run)
        info, settings = task_info(task), config.algorithm_params()
        assert isinstance(settings, DaggerParams)
        start = run["sweep"]["policy"].get("init")  # the trial folder the student started as (absolute)
        initial = (
            "zero" if start is None else f"{Path(start).parents[1].name}'s best: {_held_out(Path(start), config, task)}"
        )
        rows = run["trials"][0]
        visits = [r for r in rows if r.get("mean_return") is not None]
        best = 1 + int(np.argmax([r["mean_return"] for r in visits]))  # the first of equals, as the trial keeps it
        fits = [r["train_loss"] for r in rows if r.get("train_loss") is not None]  # a labelling's last row
        errors = [r["label_error"] for r in rows if r.get("label_error") is not None]
        lines.append(
            f"| `experiments/{run['sweep']['name']}.yaml` | {initial} | {len(visits)} (best: {best}) "
            f"| {settings.augment} | {settings.student_cost:g} | {rows[-1]['dataset']:,} "
            f"| {info.max_episode_steps * info.frame_dt:.1f} | {_held_out(folder, config, task)} | {fits[-1]:.4f} "
            f"| {errors[0]:.4f}, {errors[-1]:.4f} | {_phase_alone(folder, visits[-1], settings):.4f} "
            f"| {rows[-1]['env_steps']:,} "
            f"| {rows[-1]['elapsed_s']:.0f} s |"
        )
    return [*lines, ""]


def _mlp_pushed(runs: list[dict]) -> list[str]:
    lines = [
        "## PPO's and DAgger's policies from the feedback table's pushed starts",
        "",
        "The best MLP policy of each run, trained on episodes from reference-state starts, none pushed, from the",
        f"feedback table's {len(HELD_OUT_SEEDS)} held-out starts: the clip's start with the root pushed "
        f"({PUSHES[-1]:g} m/s), for {FEEDBACK_CYCLES} of the clip's",
        "cycles, as that table and the time-varying LQR's last rows measure the linear feedbacks: the share",
        "that reach the end without a fall, the share that walk one cycle, the mean length, and the mean root",
        "error over the steps. Beside it, a linear feedback around the policy's own walk: its walk from the",
        "unpushed start (o_t, a_t: the observations and the actions), then from the pushed starts its",
        "first-order expansion along that walk, a = a_t + J_t (o - o_t), J_t the policy's Jacobian at o_t",
        "(centred differences), and the walk's actions alone; and how often the walk's contact points change, as",
        "the time-varying LQR's table counts its trajectory's. Where the walk itself falls, there is none.",
        "",
        "| sweep file | algorithm | starts as | survived, walked a cycle, mean length | root (m) "
        "| its walk's contact changes | a_t + J_t (o - o_t): the same | a_t alone: the same |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        folder, config, task = _trial(run)
        pushed = task.model_copy(
            update={
                "reference_init": False,
                "perturb_start": PUSHES[-1],
                "episode_seconds": FEEDBACK_CYCLES * clip_duration(task),
            }
        )
        done, saved = _held_out_episodes(folder, config, pushed)
        start = run["sweep"]["policy"].get("init")  # the trial folder it started as (absolute)
        initial = (
            f"{Path(start).parents[1].name}'s best" if start else "zero" if run["algorithm"] == "dagger" else "random"
        )
        root = done.tracking[:, TRACKING_COLUMNS.index("root_error")].mean()
        lines.append(
            f"| `experiments/{run['sweep']['name']}.yaml` | {run['algorithm']} | {initial} "
            f"| {_shares(pushed, done.lengths)} | {root:.3f} | {_expanded(pushed, config.policy, saved)} |"
        )
    return [*lines, ""]


class _Expansion:
    """A policy's first-order expansion along a walk, a = a_t + J_t (o - o_t), for one episode."""

    reset_options = None  # the policy's own: the task's reset
    horizon = None

    def __init__(self, walk: tuple[np.ndarray, np.ndarray, np.ndarray], low: np.ndarray, high: np.ndarray):
        (self.observations, self.actions, self.gains), self.low, self.high = walk, low, high
        self.step = 0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        t, self.step = self.step, self.step + 1
        return np.clip(self.actions[t] + self.gains[t] @ (obs - self.observations[t]), self.low, self.high)


def _expanded(pushed: ImitateSpec, policy: PolicySpec, saved: Policy) -> str:
    """The policy's walk from the unpushed start: its contact changes; then from the pushed starts, the
    policy's expansion along it and its actions alone (J_t = 0), each as _shares. Or where it falls."""
    task = Task(pushed.model_copy(update={"perturb_start": 0.0}))
    info = task.info
    mean = actor(task, policy, saved.params, saved.obs_mean, saved.obs_std, saved.obs_clip, bounded=False)
    acting = actor(task, policy, saved.params, saved.obs_mean, saved.obs_std, saved.obs_clip)
    observations, own = np.empty((info.max_episode_steps, info.obs_dim)), []

    def seen(i: int) -> None:  # as the time-varying LQR's table counts its trajectory's
        if i < info.max_episode_steps:
            own.append(_contact_points(task.env.data))

    _, length, _ = run_episode(task, acting, 0, observations, seen)
    if length < info.max_episode_steps:
        return f"- | its walk falls at step {length} | -"
    changes = f"{sum(a != b for a, b in zip(own, own[1:]))} of {len(own) - 1}"
    eps = 1e-5  # on the raw observation; the policy is smooth (tanh units)
    steps = np.eye(info.obs_dim) * eps
    gains = np.array([np.array([mean(o + d) - mean(o - d) for d in steps]).T / (2 * eps) for o in observations])
    actions = np.array([mean(o) for o in observations])
    pushed_task, cells = Task(pushed), []
    for walk_gains in (gains, np.zeros_like(gains)):
        lengths = []
        for seed in HELD_OUT_SEEDS:
            expansion = _Expansion((observations, actions, walk_gains), info.act_low, info.act_high)
            lengths.append(run_episode(pushed_task, expansion, int(seed), np.empty_like(observations))[1])
        cells.append(_shares(pushed, np.array(lengths)))
    return " | ".join([changes, *cells])


def _held_out(folder: Path, config: TrialConfig, task: ImitateSpec) -> str:
    """A trial folder's best policy from the held-out starts: the share that reach the episode's end,
    the mean length, and the mean joint angle and end-effector errors (means over each episode's steps)."""
    done, _ = _held_out_episodes(folder, config, task)
    whole = np.mean(done.lengths == task_info(task).max_episode_steps)
    joint, effector = (done.tracking[:, TRACKING_COLUMNS.index(name)].mean() for name in SHOWN_ERRORS[3:])
    return f"{whole:.0%}, {done.lengths.mean():.0f} steps; {joint:.3f} rad, {effector:.3f} m"


def _held_out_episodes(folder: Path, config: TrialConfig, task: ImitateSpec) -> tuple[Evaluated, Policy]:
    """A trial folder's best policy, with its normalizer, and its episodes on `task` from the held-out starts."""
    info = task_info(task)
    saved = read_policy(folder / "best_policy.npz", config.policy, info.obs_dim, info.act_dim)
    request = Evaluate(
        params=saved.params,
        seeds=HELD_OUT_SEEDS,
        obs_mean=saved.obs_mean,
        obs_std=saved.obs_std,
        obs_clip=saved.obs_clip,
    )
    [done] = _run(wire.Job(job_id="docs/held-out", task=task, policy=config.policy, requests=(request,)))
    assert isinstance(done, Evaluated)
    return done, saved


def _phase_alone(folder: Path, visit: dict, settings: DaggerParams) -> float:
    """The phase alone's error on the states the last labelling labelled, from the run's last
    checkpoint (written at its end)."""
    earlier = visit["dataset"]  # the dataset before the last labelling
    obs, labels, labelled = last_labelling(folder, earlier, settings.augment)
    return phase_alone_error(obs, labels, earlier, labelled)


def _ppo(run: dict, out: Path) -> list[str]:
    rows = run["trials"][0]
    name = run["sweep"]["name"]
    clip = run["task"]["imitate"]
    with_length = [r for r in rows if r.get("mean_length")]
    steps = np.array([r["env_steps"] for r in with_length])
    lengths = np.array([r["mean_length"] for r in with_length])
    rewards = np.array([r["mean_return"] / r["mean_length"] for r in with_length])
    lines = [
        f"## PPO tracking {clip} (DeepMimic's setting)",
        "",
        f"`experiments/{name}.yaml`: {rows[-1]['env_steps']:,} env steps in {rows[-1]['elapsed_s'] / 60:.0f} minutes. "
        "Per batch, the mean length (control steps at 30 Hz; the limit is 300) and the mean reward per step of "
        "the episodes that ended in it, and the deterministic evaluation's mean return; "
        "the values at the first batch past each milestone:",
        "",
        "| env steps | mean episode length | mean reward per step | evaluation return |",
        "|---|---|---|---|",
    ]
    for milestone in MILESTONES:
        at = next((r for r in rows if r["env_steps"] >= milestone and r.get("mean_length")), None)
        if at is None:
            break
        upto = rows[: rows.index(at) + 1]
        evaluated = [r["eval_return"] for r in upto if r.get("eval_return") is not None]
        evaluation = f"{evaluated[-1]:.1f}" if evaluated else "-"
        reward = at["mean_return"] / at["mean_length"]
        lines.append(f"| {at['env_steps']:,} | {at['mean_length']:.1f} | {reward:.3f} | {evaluation} |")
    figure, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6))
    left.plot(steps, lengths, color="tab:blue")
    left.set_xlabel("env steps")
    left.set_ylabel("mean episode length (steps)")
    right.plot(steps, rewards, color="tab:orange")
    right.set_xlabel("env steps")
    right.set_ylabel("mean reward per step")
    figure.suptitle(f"PPO tracking {clip}")
    figure.tight_layout()
    picture = out / f"results-ppo-{clip}.png"
    figure.savefig(picture, dpi=100)
    plt.close(figure)
    return [*lines, "", f"![PPO's episode length and reward per step against env steps on {clip}]({picture.name})", ""]


if __name__ == "__main__":
    main()
