"""docs/results.md's comparison of search methods: the grid, random search and TPE on one question
(experiments/hopper-search.yaml: CMA-ES's sigma0 x popsize on Hopper), each with and without
successive halving, on the same seeds, budget and number of configurations.

    python docs/search_results.py run OUT_DIR [--workers N]   # six runs of `choreograph run`
    python docs/search_results.py report OUT_DIR [--pictures docs]

`report` prints docs/results.md's section (docs/results.py --searches OUT_DIR puts it there): per
method, the env steps all its trials took, the best configuration (the objective: its seeds' mean
best return at the end of their trials) and the env steps spent until the search had it, and
plots the best objective so far against env steps (results-search.png).
Configurations count in the order the run made them (a search's batches one after another; a
grid's all at once, in grid order).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

import matplotlib
import yaml

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "experiments" / "hopper-search.yaml"
GRID = {"params.sigma0": [0.03, 0.1, 0.3, 1.0], "params.popsize": [8, 16, 32]}  # 12, as the searches


def variants() -> dict[str, dict]:
    base = yaml.safe_load(BASE.read_text())
    search, schedule = base.pop("search"), base.pop("schedule")
    out = {}
    for method in ("grid", "random", "tpe"):
        keys = dict(base)
        if method == "grid":
            keys["sweep"] = {"grid": GRID}
        else:
            keys["search"] = {**search, "sampler": method}
        out[method] = keys
        out[f"{method}+halving"] = {**keys, "schedule": schedule}
    return out


def run(out: Path, workers: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name, keys in variants().items():
        path = out / f"{name}.yaml"
        path.write_text(yaml.safe_dump({**keys, "name": name.replace("+", "-")}, sort_keys=False))
        command = [sys.executable, "-m", "orchestrator.cli", "run", str(path), "--workers", str(workers)]
        print(f"{name}: {' '.join(command[1:])}", flush=True)
        done = subprocess.run([*command, "--run-dir", str(out / name)], cwd=ROOT, capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f"{name} failed:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}")


def read(run_dir: Path) -> dict:
    """Per configuration in the order made: env steps of its trials, and its objective if all its
    trials ran to the budget (None if the schedule stopped it)."""
    summary = json.loads((run_dir / "summary.json").read_text())
    by_config: dict[int, list[dict]] = {}
    for row in summary["trials"]:
        by_config.setdefault(int(row["id"].split("-")[0][1:]), []).append(row)
    configs = []
    for index in sorted(by_config):
        rows = by_config[index]
        finished = all(row["status"] == "finished" for row in rows)
        objective = statistics.fmean(row["best_return"] for row in rows) if finished else None
        configs.append(
            {
                "index": index,
                "config": rows[0]["config"],
                "env_steps": sum(r["env_steps"] for r in rows),
                "objective": objective,
            }
        )
    return {"configs": configs, "stopped": sum(row["status"] == "stopped" for row in summary["trials"])}


def section(out: Path, pictures: Path) -> list[str]:
    """docs/results.md's section: the table, and the plot written to `pictures`."""
    base = yaml.safe_load(BASE.read_text())
    lines = [
        "# Search methods",
        "",
        f"Made by `python docs/search_results.py run {out}` and `python docs/search_results.py report {out}`.",
        "`experiments/hopper-search.yaml` asks which sigma0 and popsize suit CMA-ES on Hopper-v5 (linear policy,",
        f"{base['budget']['episodes']} episodes for each of seeds {base['seeds']}), with 12 configurations: as the",
        "grid sigma0 in {0.03, 0.1, 0.3, 1.0} x popsize in {8, 16, 32}, or drawn by random search or TPE in batches of",
        f"{base['search']['parallel']} (TPE models the results after the first {base['search']['startup']}), each",
        "with and without successive halving at 200 and 400 episodes, keeping half. A configuration's objective is",
        "its seeds' mean `best_return` at the end of their trials (configurations stopped early have none). Env",
        "steps count every trial's, stopped ones' too; \"until found\": the env steps of the configurations up to",
        "the best one, in the order the run made them (a grid runs all of its configurations at once: grid order).",
        "TPE's first batch is random search's: its startup draws come from the same seeded generator.",
        "",
        "| method | configurations (stopped early) | env steps, all trials | best configuration | its objective "
        "| env steps until found |",
        "|---|---|---|---|---|---|",
    ]
    curves = {}
    for name in variants():
        data = read(out / name)
        steps, best, best_at, curve = 0, None, 0, []
        for config in data["configs"]:
            steps += config["env_steps"]
            if config["objective"] is not None and (best is None or config["objective"] > best["objective"]):
                best, best_at = config, steps
            curve.append((steps, best["objective"] if best else None))
        curves[name] = curve
        stopped = sum(c["objective"] is None for c in data["configs"])
        shown = " ".join(f"{k.removeprefix('params.')}={v:.3g}" for k, v in best["config"].items()) if best else "-"
        objective = f"{best['objective']:,.0f}" if best else "-"
        lines.append(
            f"| {name} | {len(data['configs'])} ({stopped}) | {steps:,} | {shown} | {objective} | {best_at:,} |"
        )

    fig, ax = plt.subplots(figsize=(7, 4))
    colors = {"grid": "tab:blue", "random": "tab:orange", "tpe": "tab:green"}
    for name, curve in curves.items():
        points = [(s, b) for s, b in curve if b is not None]
        method, halving = name.split("+")[0], "halving" in name
        ax.step(
            [s / 1e6 for s, _ in points],
            [b for _, b in points],
            where="post",
            label=name,
            color=colors[method],
            linestyle="--" if halving else "-",
            linewidth=2.5 if halving else 1.5,
        )
    ax.set_xlabel("env steps of all trials so far (millions)")
    ax.set_ylabel("best objective so far")
    ax.set_title("Hopper-v5, CMA-ES sigma0 x popsize: 12 configurations x 2 seeds")
    ax.legend()
    fig.tight_layout()
    picture = pictures / "results-search.png"
    fig.savefig(picture, dpi=100)
    plt.close(fig)
    return [*lines, "", f"![best objective against env steps, per search method]({picture.name})", ""]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    running = commands.add_parser("run")
    running.add_argument("out", type=Path)
    running.add_argument("--workers", type=int, default=2)
    reporting = commands.add_parser("report")
    reporting.add_argument("out", type=Path)
    reporting.add_argument("--pictures", type=Path, default=Path(__file__).parent)
    args = parser.parse_args()
    if args.command == "run":
        run(args.out, args.workers)
    else:
        print("\n".join(section(args.out, args.pictures)))


if __name__ == "__main__":
    main()
