"""docs/results.md, made from run directories: episodes each trial took to reach a return threshold,
algorithms side by side on the same seeds, and a plot of best return against episodes.

    python docs/results.py RUN_DIR... [--out docs/results.md]

Each RUN_DIR is a finished `choreograph run`; runs of the same task are compared at the threshold
given for it in THRESHOLDS. Needs matplotlib (`pip install 'choreograph[docs]'`).
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections import defaultdict
from pathlib import Path

import matplotlib
import yaml

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# Thresholds of Mania et al. (2018), Table 1, for the tasks we compare on.
THRESHOLDS = {"Swimmer-v5": 325.0, "Hopper-v5": 3000.0}


def read_run(run_dir: Path) -> dict:
    sweep = yaml.safe_load((run_dir / "sweep.yaml").read_text())
    trials = {}
    for folder in sorted((run_dir / "trials").iterdir()):
        rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
        seed = yaml.safe_load((folder / "config.yaml").read_text())["seed"]
        trials[seed] = rows
    return {"dir": run_dir, "algorithm": sweep["algorithm"], "task": sweep["task"], "sweep": sweep, "trials": trials}


def episodes_to(rows: list[dict], threshold: float) -> int | None:
    """Episodes run when the best return first reached the threshold (None: never)."""
    return next((row["episodes"] for row in rows if (row["best_return"] or -1e18) >= threshold), None)


def _cell(value: int | None, budget: int) -> str:
    return f"{value:,}" if value is not None else f"not within {budget:,}"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("results.md"))
    args = parser.parse_args()
    by_task: dict[str, list[dict]] = defaultdict(list)
    for run_dir in args.runs:
        run = read_run(run_dir)
        by_task[run["task"]].append(run)

    lines = [
        "# Learning results",
        "",
        "Made by `python docs/results.py " + " ".join(str(p) for p in args.runs) + "` from these run directories",
        "(do not edit by hand). Each trial's `best_return` is its best policy's mean return so far, as the",
        "algorithm measured it during training (CMA-ES: the best candidate; ARS: the best perturbed policy),",
        "the figure Mania et al. (2018) count episodes to. Episodes are those run until the threshold was",
        "first reached.",
        "",
    ]
    for task, runs in by_task.items():
        threshold = THRESHOLDS[task]
        seeds = sorted(set.intersection(*(set(run["trials"]) for run in runs)))
        lines += [f"## {task}: episodes to reach {threshold:g}", ""]
        lines += ["| algorithm | sweep file params | " + " | ".join(f"seed {s}" for s in seeds) + " | median |"]
        lines += ["|---|---|" + "---|" * (len(seeds) + 1)]
        figure, axes = plt.subplots(figsize=(7, 4))
        for run, color in zip(runs, ("tab:blue", "tab:orange", "tab:green", "tab:red")):
            budget = run["sweep"]["budget"].get("episodes", 0)
            reached = [episodes_to(run["trials"][s], threshold) for s in seeds]
            done = [r for r in reached if r is not None]
            median = f"{statistics.median(done):,.0f}" if len(done) == len(reached) else "-"
            params = ", ".join(f"{k}={v}" for k, v in (run["sweep"].get("params") or {}).items())
            cells = " | ".join(_cell(r, budget) for r in reached)
            lines.append(f"| {run['algorithm']} | {params} | {cells} | {median} |")
            for s in seeds:
                rows = run["trials"][s]
                axes.plot(
                    [r["episodes"] for r in rows],
                    [r["best_return"] for r in rows],
                    color=color,
                    alpha=0.8,
                    label=f"{run['algorithm']}" if s == seeds[0] else None,
                )
        axes.axhline(threshold, color="grey", linestyle="--", linewidth=1, label=f"threshold {threshold:g}")
        axes.set_xlabel("episodes")
        axes.set_ylabel("best return so far")
        axes.set_title(f"{task}, linear policies, seeds {', '.join(map(str, seeds))}")
        axes.legend()
        picture = args.out.with_name(f"results-{task.lower()}.png")
        figure.tight_layout()
        figure.savefig(picture, dpi=100)
        plt.close(figure)
        lines += ["", f"![best return against episodes on {task}]({picture.name})", ""]
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
