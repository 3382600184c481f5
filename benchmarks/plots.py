"""docs/performance.md's plots and its table of every figure (docs/performance-figures.md), from
the figures the benchmarks wrote with `--json` (`make bench` writes them to benchmarks/results/);
a benchmark whose file is missing is left out.

    .venv/bin/python benchmarks/plots.py benchmarks/results docs
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

SCALE = re.compile(r"^(?P<name>.+), (?P<workers>\d+) workers, (?P<batching>[^:]+): (?P<what>.+)$")
SOAK = re.compile(r"^(?P<who>coordinator|worker) RSS after (?P<jobs>\d+) jobs$")


def _figures(folder: Path, name: str) -> dict | None:
    path = folder / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def scale(figures: dict, out: Path) -> None:
    series: dict[tuple[str, str, str], dict[int, float]] = {}
    for metric, figure in figures.items():
        if match := SCALE.match(metric):
            key = (match["name"], match["batching"], match["what"])
            series.setdefault(key, {})[int(match["workers"])] = figure["value"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    for (name, batching, what), points in sorted(series.items()):
        if what != "utilization":
            continue
        workers = sorted(points)
        style = "-o" if batching == "adaptive" else "--s"
        left.plot(workers, [points[n] for n in workers], style, label=f"{name}, {batching}")
        per_job, rate = series[name, batching, "coordinator CPU per job"], series[name, batching, "jobs/s"]
        right.plot(workers, [per_job[n] * rate[n] / 1e3 for n in workers], style, label=f"{name}, {batching}")
    left.axhline(0.95, color="grey", linewidth=0.8, linestyle=":")
    left.set(xscale="log", xlabel="simulated workers", ylabel="utilization workers would get", ylim=(0, 1.05))
    right.set(xscale="log", xlabel="simulated workers", ylabel="coordinator CPU (cores)", ylim=(0, None))
    left.legend(fontsize=8)
    fig.suptitle(figures["machine"]["value"].split(";")[0], fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "performance-scale.png", dpi=110)
    plt.close(fig)


def dispatch(figures: dict, out: Path) -> None:
    trip = figures["round trip median"]
    names = ["choreograph", *trip["peers"]]
    values = [trip["value"], *trip["peers"].values()]
    fig, axis = plt.subplots(figsize=(7, 3))
    axis.barh(names[::-1], values[::-1], color=["tab:grey"] * (len(names) - 1) + ["tab:blue"])
    axis.axvline(trip["target"], color="tab:red", linewidth=0.8, linestyle=":", label="target")
    axis.set(xlabel="empty job round trip, median (ms)")
    axis.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "performance-dispatch.png", dpi=110)
    plt.close(fig)


def soak(figures: dict, out: Path) -> None:
    series: dict[str, dict[int, float]] = {}
    for metric, figure in figures.items():
        if match := SOAK.match(metric):
            series.setdefault(match["who"], {})[int(match["jobs"])] = figure["value"]
            for peer, value in figure["peers"].items():
                series.setdefault(f"{match['who']}: {peer}", {})[int(match["jobs"])] = value
    fig, axis = plt.subplots(figsize=(7, 3.5))
    for who, points in series.items():
        jobs = sorted(points)
        axis.plot(jobs, [points[n] for n in jobs], label=who)
    axis.set(xlabel="jobs", ylabel="RSS (MB)", ylim=(0, None))
    axis.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "performance-soak.png", dpi=110)
    plt.close(fig)


def _number(value: float) -> str:
    return f"{value:,.0f}" if abs(value) >= 100 else f"{value:.1f}" if abs(value) >= 10 else f"{value:.3f}"


def table(results: Path, out: Path) -> None:
    """Every figure of every benchmark, with its target and its peers, as the benchmarks wrote them."""
    lines = [
        "# Every benchmark figure",
        "",
        f"Written by `benchmarks/plots.py {results} {out}` from the benchmarks' `--json` files (do not edit",
        "by hand); what each figure means is in benchmarks/README.md and docs/performance.md.",
    ]
    for path in sorted(results.glob("*.json")):
        figures = json.loads(path.read_text())
        lines += ["", f"## {path.stem}", "", f"Machine: {figures['machine']['value']}", ""]
        lines += ["| figure | value | target | peers |", "|---|---|---|---|"]
        for metric, figure in figures.items():
            if metric == "machine" or SOAK.match(metric):
                continue  # the soak's samples are its plot
            target = figure.get("target")
            aim = "" if target is None else f"{_number(target)}"
            peers = ", ".join(f"{name} {_number(value)}" for name, value in figure.get("peers", {}).items())
            lines.append(f"| {metric} | {_number(figure['value'])} {figure['unit']} | {aim} | {peers} |")
    (out / "performance-figures.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    results, out = Path(sys.argv[1]), Path(sys.argv[2])
    table(results, out)
    for name, plot in (("scale", scale), ("dispatch_rtt", dispatch), ("soak", soak)):
        figures = _figures(results, name)
        if figures is None:
            print(f"{results / name}.json: not there, so no plot of it")
            continue
        plot(figures, out)
        print(f"plotted {name}")


if __name__ == "__main__":
    main()
