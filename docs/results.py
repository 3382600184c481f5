"""docs/results.md, made from run directories and benchmark curves: episodes each trial took to reach
a return threshold, algorithms side by side on the same seeds, and the reference implementations
beside ours (tracking tasks' runs go to docs/tracking.md, by docs/tracking_results.py).

    python docs/results.py [RUN_DIR...] [--searches OUT_DIR] [--ars-reference CURVES.json...]
                           [--ppo-reference CURVES.json] [--out docs/results.md]

Each RUN_DIR is a finished `choreograph run`; runs of the same gymnasium task are compared at the
threshold given for it in THRESHOLDS. `--ars-reference` adds ARS beside its authors' code from the
evaluations `benchmarks/ars_reference.py --curves` wrote, `--ppo-reference` PPO beside CleanRL's
from `benchmarks/ppo_reference.py --curves`. Each section says what made it, and a run replaces
the sections its inputs make and keeps the others (docs/sections.py). Needs matplotlib
(`pip install 'choreograph[docs]'`).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib
import yaml

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from docs import search_results, sections  # noqa: E402

# Thresholds of Mania et al. (2018), Table 1, for the tasks we compare on.
THRESHOLDS = {"Swimmer-v5": 325.0, "Hopper-v5": 3120.0}


def read_run(run_dir: Path) -> dict:
    sweep = yaml.safe_load((run_dir / "sweep.yaml").read_text())
    statuses = {row["id"]: row["status"] for row in json.loads((run_dir / "summary.json").read_text())["trials"]}
    trials = {}
    for folder in sorted((run_dir / "trials").iterdir()):
        rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
        seed = yaml.safe_load((folder / "config.yaml").read_text())["seed"]
        trials[seed] = rows
    return {
        "dir": run_dir,
        "algorithm": sweep["algorithm"],
        "task": sweep["task"],
        "sweep": sweep,
        "trials": trials,
        "unfinished": sorted(trial for trial, status in statuses.items() if status not in ("finished", "stopped")),
    }


def evaluations(rows: list[dict]) -> list[tuple[int, float]]:
    """(episodes learnt from, evaluated return) of each evaluation: the episodes of the rows before
    the evaluation's."""
    before = [0] + [row["episodes"] for row in rows[:-1]]
    return [(n, row["eval_return"]) for n, row in zip(before, rows) if row.get("eval_return") is not None]


def reached(points: list[tuple[int, float | None]], threshold: float) -> int | None:
    """The episodes of the first (episodes, return) at or above the threshold (None: never)."""
    return next((n for n, value in points if value is not None and value >= threshold), None)


def episodes_to(rows: list[dict], threshold: float, metric: str) -> int | None:
    """Episodes when `metric` first reached the threshold (None: never); for `eval_return`, the
    episodes the evaluated policy was learnt from."""
    points = evaluations(rows) if metric == "eval_return" else [(row["episodes"], row[metric]) for row in rows]
    return reached(points, threshold)


def _cell(value: int | None, ran: int) -> str:
    return f"{value:,}" if value is not None else f"not within {ran:,}"


def _saved(figure, axes, picture: Path) -> Path:
    """The plot, with its legend, written to `picture`."""
    axes.legend()
    figure.tight_layout()
    figure.savefig(picture, dpi=100)
    plt.close(figure)
    return picture


def reference_section(curves: dict, path: Path, out: Path) -> list[str]:
    """ARS and its authors' code on the same seeds: episodes until the evaluation reached the
    threshold, and the evaluated return against training episodes."""
    task, threshold, sides = curves["task"], curves["threshold"], curves["sides"]
    seeds = sorted(sides["choreograph"], key=int)
    lines = [
        f"## ARS beside its authors' code: {task}, episodes to reach {threshold:g}",
        "",
        f"Made by `python docs/results.py --ars-reference {path}` from the curves `benchmarks/ars_reference.py`",
        "wrote (its docstring says what it runs of github.com/modestyachts/ARS",
        f"and how): ARS with {', '.join(f'{k} {v}' for k, v in curves['params'].items())}; {curves['episodes']:,}",
        f"training episodes per seed, both sides evaluated every {curves['eval_every']} iterations on",
        f"{curves['eval_episodes']} rollouts that train nothing.",
        "A cell counts the training episodes the evaluated policy was learnt from; the median over seeds counts",
        "a seed that never got there as infinite.",
        "",
        "| | " + " | ".join(f"seed {s}" for s in seeds) + " | median | median final evaluated return |",
        "|---|" + "---|" * (len(seeds) + 2),
    ]
    figure, axes = plt.subplots(figsize=(7, 4))
    for (side, by_seed), color in zip(sides.items(), ("tab:blue", "tab:orange")):
        hits = [reached(by_seed[s], threshold) for s in seeds]
        middle = statistics.median(float("inf") if r is None else r for r in hits)
        median = f"{middle:,.0f}" if middle != float("inf") else "-"
        final = statistics.median(by_seed[s][-1][1] for s in seeds)
        cells = " | ".join(_cell(r, curves["episodes"]) for r in hits)
        lines.append(f"| {side} | {cells} | {median} | {final:.1f} |")
        for s in seeds:
            episodes, values = zip(*by_seed[s])
            axes.plot(episodes, values, color=color, alpha=0.7, label=side if s == seeds[0] else None)
    axes.axhline(threshold, color="grey", linestyle="--", linewidth=1, label=f"threshold {threshold:g}")
    axes.set_xlabel("training episodes")
    axes.set_ylabel("evaluated return")
    axes.set_title(f"ARS on {task}: choreograph and the authors' code, seeds {seeds[0]}-{seeds[-1]}")
    picture = _saved(figure, axes, out.with_name(f"results-ars-reference-{task.lower()}.png"))
    return [*lines, "", f"![ARS and its authors' code on {task}]({picture.name})", ""]


def ppo_reference_section(curves: dict, path: Path, out: Path) -> list[str]:
    """PPO and CleanRL's on the same seeds: the final evaluated return per seed, mean and standard
    deviation, and the training episodes' return against env steps."""
    task, sides, batch = curves["task"], curves["sides"], curves["frames_per_batch"]
    seeds = sorted(sides["choreograph"], key=int)
    lines = [
        f"## PPO beside CleanRL's ppo_continuous_action.py: {task}, {curves['steps']:,} env steps",
        "",
        f"Made by `python docs/results.py --ppo-reference {path}` from the curves `benchmarks/ppo_reference.py`",
        "wrote (its docstring says what it runs of CleanRL and how): both sides with CleanRL's defaults, on the",
        f"same seeds; at the end each evaluates its policy's mean action on the same {curves['eval_episodes']} seeded",
        "episodes.",
        "",
        "| final evaluated return | " + " | ".join(f"seed {s}" for s in seeds) + " | mean | sd |",
        "|---|" + "---|" * (len(seeds) + 2),
    ]
    figure, axes = plt.subplots(figsize=(7, 4))
    summary = {}
    for (side, by_seed), color in zip(sides.items(), ("tab:blue", "tab:orange")):
        finals = [by_seed[s]["eval_return"] for s in seeds]
        summary[side] = statistics.mean(finals), statistics.stdev(finals) if len(finals) > 1 else 0.0
        cells = " | ".join(f"{v:,.0f}" for v in finals)
        lines.append(f"| {side} | {cells} | {summary[side][0]:,.0f} | {summary[side][1]:,.0f} |")
        for s in seeds:
            # Episodes binned by the batch they ended in: choreograph's rows are already one per batch.
            binned = defaultdict(list)
            for step, value in by_seed[s]["curve"]:
                binned[(step - 1) // batch].append(value)
            steps = [(b + 1) * batch for b in sorted(binned)]
            axes.plot(
                steps,
                [statistics.mean(binned[b]) for b in sorted(binned)],
                color=color,
                alpha=0.6,
                linewidth=0.8,
                label=side if s == seeds[0] else None,
            )
    if "cleanrl" in summary:
        (mean, _), (theirs, sd) = summary["choreograph"], summary["cleanrl"]
        lines += [
            "",
            f"choreograph's mean is {(mean - theirs) / sd:+.2f} of CleanRL's standard deviations from CleanRL's mean.",
        ]
    axes.set_xlabel("env steps")
    axes.set_ylabel("return of the training episodes (mean per batch)")
    axes.set_title(f"PPO on {task}: choreograph and CleanRL, seeds {seeds[0]}-{seeds[-1]}")
    picture = _saved(figure, axes, out.with_name(f"results-ppo-reference-{task.lower()}.png"))
    return [*lines, "", f"![PPO and CleanRL's on {task}]({picture.name})", ""]


HEADER = [
    "# Learning results",
    "",
    "Made by `docs/results.py` (do not edit by hand); each section says the command and the runs or benchmark",
    "curves it was made from. Tracking motion clips (samcon, mpc, feedback, DAgger, PPO on clips) is in",
    "docs/tracking.md, and importing BVH clips (retarget errors, feet, time) in docs/import.md.",
    "",
    "The learning tables count episodes as Mania et al. (2018) do: the training episodes a policy was",
    "learnt from when its evaluation (`eval_every`: ARS's unperturbed policy, CMA-ES's distribution",
    "mean, on `eval_episodes` seeded episodes that train nothing) first reached the threshold. The",
    "second table of a task counts the episodes a trial had run when its `best_return` first reached it: the mean",
    "return of the best policy tried so far during training (CMA-ES: the best candidate; ARS: the best",
    "perturbed policy; each on `episodes_per_candidate` episodes), the best of many noisy tries and",
    "so a laxer figure. The median over seeds counts a trial that never got there as infinite.",
    "",
]


def learning_section(task: str, runs: list[dict], command: str, out: Path) -> list[str]:
    """The task's runs side by side: episodes to the threshold by evaluated and by best return, and
    the evaluated return against training episodes."""
    threshold = THRESHOLDS[task]
    seeds = sorted(set.intersection(*(set(run["trials"]) for run in runs)))
    lines = [
        f"## {task}: episodes to reach {threshold:g}",
        "",
        f"Made by `{command}`, from run directories of `choreograph run experiments/<name>.yaml` with the sweep",
        "files named below.",
        "",
    ]
    for metric, what in (("eval_return", "evaluated return"), ("best_return", "best return so far")):
        lines += [f"| {what} | sweep file | " + " | ".join(f"seed {s}" for s in seeds) + " | median |"]
        lines += ["|---|---|" + "---|" * (len(seeds) + 1)]
        for run in runs:
            ran = [run["trials"][s][-1]["episodes"] for s in seeds]
            hits = [episodes_to(run["trials"][s], threshold, metric) for s in seeds]
            middle = statistics.median(float("inf") if r is None else r for r in hits)
            median = f"{middle:,.0f}" if middle != float("inf") else "-"
            cells = " | ".join(_cell(r, n) for r, n in zip(hits, ran))
            sweep_file = f"`experiments/{run['sweep']['name']}.yaml`"
            lines.append(f"| {run['algorithm']} | {sweep_file} | {cells} | {median} |")
        lines.append("")
    for run in runs:
        if run["unfinished"]:
            ran = sorted({rows[-1]["episodes"] for rows in run["trials"].values()})
            lines.append(
                f"`experiments/{run['sweep']['name']}.yaml`: trials {', '.join(run['unfinished'])} were stopped "
                f"(interrupted) at {ran[0]:,}-{ran[-1]:,} episodes of a budget of "
                f"{run['sweep']['budget'].get('episodes', 0):,}; `choreograph resume` continues them."
            )
            lines.append("")
    figure, axes = plt.subplots(figsize=(7, 4))
    for run, color in zip(runs, ("tab:blue", "tab:orange", "tab:green", "tab:red")):
        for s in seeds:
            episodes, returns = zip(*evaluations(run["trials"][s]))
            label = f"{run['algorithm']}" if s == seeds[0] else None
            axes.plot(episodes, returns, color=color, alpha=0.8, marker=".", label=label)
    axes.axhline(threshold, color="grey", linestyle="--", linewidth=1, label=f"threshold {threshold:g}")
    axes.set_xlabel("training episodes")
    axes.set_ylabel("evaluated return")
    axes.set_title(f"{task}, linear policies, seeds {', '.join(map(str, seeds))}")
    picture = _saved(figure, axes, out.with_name(f"results-{task.lower()}.png"))
    return [*lines, f"![evaluated return against training episodes on {task}]({picture.name})", ""]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("runs", nargs="*", type=Path)
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("results.md"))
    parser.add_argument("--searches", type=Path, help="the OUT_DIR of `docs/search_results.py run`")
    parser.add_argument(
        "--ars-reference", type=Path, nargs="+", default=[], help="--curves FILEs of benchmarks/ars_reference.py"
    )
    parser.add_argument("--ppo-reference", type=Path, help="the --curves FILE of benchmarks/ppo_reference.py")
    args = parser.parse_args()
    by_task: dict[str, list[dict]] = defaultdict(list)
    for run_dir in args.runs:
        run = read_run(run_dir)
        if isinstance(run["task"], dict):
            parser.error(f"{run_dir} is a tracking task's run: docs/tracking_results.py reports those")
        by_task[run["task"]].append(run)

    made: dict[str, list[str]] = {}
    for task, runs in by_task.items():
        command = "python docs/results.py " + " ".join(str(run["dir"]) for run in runs)
        made[f"learning-{task}"] = learning_section(task, runs, command, args.out)
    for path in args.ars_reference:
        curves = json.loads(path.read_text())
        made[f"ars-reference-{curves['task']}"] = reference_section(curves, path, args.out)
    if args.ppo_reference:
        curves = json.loads(args.ppo_reference.read_text())
        made[f"ppo-reference-{curves['task']}"] = ppo_reference_section(curves, args.ppo_reference, args.out)
    if args.searches:
        made["search"] = search_results.section(args.searches, args.out.parent)
    if not made:
        parser.error("nothing to make: give run directories, --searches, --ars-reference or --ppo-reference")
    old = args.out.read_text() if args.out.exists() else ""
    texts = {key: "\n".join(lines) + "\n" for key, lines in made.items()}
    args.out.write_text(sections.merged("\n".join(HEADER) + "\n", old, texts))
    kept = [key for key in sections.read(old) if key not in made]
    print(f"wrote {args.out}: made {', '.join(made)}; kept {', '.join(kept) or 'none'}")


if __name__ == "__main__":
    main()
