"""ARS beside its authors' own code (github.com/modestyachts/ARS), on the same seeds, hyper-parameters
and episode budget, both evaluated as the paper evaluates: every 10 iterations, the unperturbed
policy's mean return over evaluation rollouts that train nothing.

    .venv/bin/python benchmarks/ars_reference.py [--json FILE]            # make bench: Swimmer, 2 seeds, 200 episodes
    .venv/bin/python benchmarks/ars_reference.py --task swimmer --seeds 10 --episodes 1000 --eval-episodes 10 \
        --curves benchmarks/results/curves/ars_reference_swimmer.json    # docs/results.md's table, plot
    .venv/bin/python benchmarks/ars_reference.py --task hopper --seeds 10 --episodes 10000 --eval-episodes 100
    .venv/bin/python benchmarks/ars_reference.py --task hopper --seeds 2,8,9 --episodes 10000 --only choreograph

`--seeds` takes a count (seeds 0 .. N-1) or a list: a seed's numbers depend on nothing but its
own config and seed on our side, so a longer run of some seeds extends a shorter run of all of
them (the reference's do not repeat run to run: benchmarks/README.md). `--only` runs one side.
`--set KEY=VALUE` gives both sides another value than the paper's (`--set directions=2 --set
top=2 --set noise=0.03`).

Prints, for each side, the training episodes until the evaluated return first reaches the paper's
threshold (Swimmer 325, Hopper 3120), per seed and as median and quartiles over the seeds that reach
it, the seeds that never do, the final evaluated returns, and the wall time.

Ours: `choreograph run --workers 2` of the code beside this script, with `eval_every: 10` and the
paper's policy, `{type: linear, bias: false}` (`--bias`: with one). The episodes an evaluated policy
was learnt from are the rows' cumulative episodes before its row.

The reference: `git clone --depth 1` of `--reference` (a URL or a local clone; default the
authors' repository) into a temporary folder, never into this project, and its `code/` imported
from there. What it runs unchanged: `ARSLearner` and `Worker` (`code/ars.py`), its policy, filter,
noise table, optimizer and logger. What this script puts around it, in the reference's process:
- `gym`: gymnasium's v5 task behind the gym 0.9 API the code calls (`seed()` seeds the next
  reset, later resets continue that stream; `reset()` returns the observation; `step()` returns
  4 values, done = terminated or truncated; `spec.timestep_limit`, the evaluation rollouts' length,
  is the task's 1000 steps).
- `ray`: its remote actors and functions run in the calling process, one call after another in
  the order the code makes them (the same numbers as Ray with the same worker count, without
  the parallelism); `ray.put` and `ray.get` pass values through. One ARS worker (`n_workers` 1):
  its numbers depend on the worker count, through each worker's seed.
- `parser`: an empty module (the code imports Python 2's `parser`, removed in Python 3.10, and
  never uses it).
- `LinearPolicy.get_weights_plus_stats` packs its ragged (weights, mean, std) as an object array,
  which NumPy >= 1.24 requires; it only feeds the saved policy file.
- `RunningStat(shape=None)` (what its `copy()` makes before overwriting the statistics) is made
  with shape `()`: NumPy 2 refuses `np.zeros(None)`, which older NumPy read as `()`.
- `aggregate_rollouts(num_rollouts=100, evaluate=True)` runs `--eval-episodes` rollouts (the
  paper's 100 by default; fewer makes a run here affordable, the same number on both sides).
The 250M-entry noise table (2 GB, the code's seed 12345) is made once, and each seed's
`ARSLearner.train` runs in its own forked process, two at a time. Where the repository cannot be
cloned (no network), the script says so and reports ours alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import statistics
import subprocess
import sys
import tempfile
import time
import types
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from report import Figures, arguments, describe  # benchmarks/report.py, beside this script

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = "https://github.com/modestyachts/ARS"
EVAL_EVERY = 10  # the reference's train() evaluates every 10 iterations


@dataclass(frozen=True)
class Preset:
    task: str
    threshold: float  # the paper's (Mania et al. 2018, after Rajeswaran et al.)
    params: dict  # the paper's values (Swimmer: V1; Hopper: V2-t), as experiments/*-ars.yaml carry them


TASKS = {
    "swimmer": Preset(
        "Swimmer-v5", 325.0, {"step_size": 0.02, "noise": 0.01, "directions": 1, "top": 1, "normalize_obs": False}
    ),
    "hopper": Preset(
        "Hopper-v5", 3120.0, {"step_size": 0.01, "noise": 0.025, "directions": 8, "top": 4, "alive_bonus": 1.0}
    ),
}


SETTABLE = {"step_size": float, "noise": float, "directions": int, "top": int}


def setting(text: str) -> tuple[str, float | int]:
    key, _, value = text.partition("=")
    if key not in SETTABLE:
        raise argparse.ArgumentTypeError(f"expected one of {', '.join(SETTABLE)} before '=', got {text!r}")
    try:
        number = SETTABLE[key](value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{key} takes a {SETTABLE[key].__name__}, got {value!r}") from None
    if number <= 0:
        raise argparse.ArgumentTypeError(f"{key} must be positive, got {value!r}")
    return key, number


def seed_list(text: str) -> list[int]:
    """`N` (seeds 0 .. N-1) or comma-separated seeds: one seed's numbers do not depend on the others'."""
    try:
        seeds = list(range(int(text))) if "," not in text else [int(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a count or a list of integers such as 2,8,9, got {text!r}"
        ) from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected at least one seed, none negative or repeated, got {text!r}")
    return seeds


def options(parser) -> None:
    parser.add_argument("--task", choices=sorted(TASKS), default="swimmer")
    parser.add_argument(
        "--seeds", type=seed_list, default=[0, 1], help="N for seeds 0 .. N-1, or a list such as 2,8,9 (default 2)"
    )
    parser.add_argument("--only", choices=["choreograph", "reference"], help="run one side alone (default both)")
    parser.add_argument(
        "--set",
        type=setting,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"another value for both sides, in place of the paper's ({', '.join(SETTABLE)}; repeatable)",
    )
    parser.add_argument("--episodes", type=int, default=200, help="training episodes per seed (default 200)")
    parser.add_argument("--eval-episodes", type=int, default=5, help="rollouts per evaluation (the paper: 100)")
    parser.add_argument("--reference", default=REFERENCE, help="the ARS repository: a URL or a local clone")
    parser.add_argument(
        "--bias", action="store_true", help="ours with a bias in its linear policy (the paper's and default: none)"
    )
    parser.add_argument(
        "--curves", type=Path, metavar="FILE", help="also write both sides' evaluations (docs/results.py reads them)"
    )


def episodes_to(threshold: float, evaluations: list[tuple[int, float]]) -> int | None:
    """Training episodes before the first evaluation at or above the threshold (None: never)."""
    return next((episodes for episodes, value in evaluations if value >= threshold), None)


def ours(args, spec: Preset, seeds: list[int], scratch: Path) -> dict[int, list[tuple[int, float]]]:
    sweep = {
        "name": "ars-reference",
        "algorithm": "ars",
        "task": spec.task,
        "policy": {"type": "linear", "bias": args.bias},
        "seeds": seeds,
        "budget": {"episodes": args.episodes},
        "params": {**spec.params, "eval_every": EVAL_EVERY, "eval_episodes": args.eval_episodes},
        "dashboard": {"motion_every": 0},
    }
    path, run_dir = scratch / "ours.yaml", scratch / "ours"
    path.write_text(yaml.safe_dump(sweep))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    command = [sys.executable, "-m", "orchestrator.cli", "run", str(path), "--workers", "2", "--run-dir", str(run_dir)]
    result = subprocess.run(command, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"choreograph run failed ({result.returncode}):\n{result.stdout[-3000:]}{result.stderr[-3000:]}")
    evaluations = {}
    for trial in json.loads((run_dir / "summary.json").read_text())["trials"]:
        rows = [json.loads(line) for line in (run_dir / "trials" / trial["id"] / "metrics.jsonl").open()]
        before = [0] + [r["episodes"] for r in rows[:-1]]
        evaluations[trial["seed"]] = [
            (e, r["eval_return"]) for e, r in zip(before, rows) if r["eval_return"] is not None
        ]
    return evaluations


def _shims(eval_episodes: int) -> None:
    """What the reference code imports that this environment lacks, or has in another version."""
    import gymnasium

    class Env:
        def __init__(self, name: str):
            self.env = gymnasium.make(name)
            self.action_space, self.observation_space = self.env.action_space, self.env.observation_space
            self.spec = types.SimpleNamespace(timestep_limit=self.env.spec.max_episode_steps)
            self.next_seed: int | None = None

        def seed(self, seed: int) -> None:
            self.next_seed = seed

        def reset(self) -> np.ndarray:
            obs, _ = self.env.reset(seed=self.next_seed)
            self.next_seed = None
            return obs

        def step(self, action: np.ndarray) -> tuple:
            obs, reward, terminated, truncated, info = self.env.step(action)
            return obs, reward, terminated or truncated, info

    class Remote:
        """A Ray remote class or function, called in this process."""

        def __init__(self, target):
            self.target = target

        def remote(self, *args, **kwargs):
            made = self.target(*args, **kwargs)
            return Actor(made) if isinstance(self.target, type) else made

    class Actor:
        def __init__(self, instance):
            self.instance = instance

        def __getattr__(self, name: str):
            return types.SimpleNamespace(remote=getattr(self.instance, name))

    sys.modules["gym"] = types.SimpleNamespace(make=Env)
    sys.modules["ray"] = types.SimpleNamespace(remote=Remote, put=lambda x: x, get=lambda x: x)
    sys.modules["parser"] = types.ModuleType("parser")

    import ars  # the reference's code/ars.py
    import filter as observation_filter  # the reference's code/filter.py
    import policies

    running_stat = observation_filter.RunningStat.__init__

    def shaped(self, shape=()):
        running_stat(self, () if shape is None else shape)

    observation_filter.RunningStat.__init__ = shaped

    def weights_plus_stats(self):
        mu, std = self.observation_filter.get_stats()
        return np.asarray([self.weights, mu, std], dtype=object)

    policies.LinearPolicy.get_weights_plus_stats = weights_plus_stats
    aggregate = ars.ARSLearner.aggregate_rollouts

    def aggregate_rollouts(self, num_rollouts=None, evaluate=False):
        return aggregate(self, num_rollouts=eval_episodes if evaluate else num_rollouts, evaluate=evaluate)

    ars.ARSLearner.aggregate_rollouts = aggregate_rollouts
    table = ars.create_shared_noise.remote()  # made once, before the seeds' processes fork
    ars.create_shared_noise = types.SimpleNamespace(remote=lambda: table)


def _reference_seed(params: dict) -> None:
    import ars
    import logz

    with open(os.devnull, "w") as quiet:  # it prints several lines per iteration
        sys.stdout = quiet
        warnings.simplefilter("ignore")
        ars.run_ars(params)
        logz.G.output_file.close()


def reference(args, spec: Preset, seeds: list[int], scratch: Path) -> dict[int, list[tuple[int, float]]] | None:
    checkout = scratch / "ARS"
    cloned = subprocess.run(["git", "clone", "-q", "--depth", "1", args.reference, str(checkout)], capture_output=True)
    if cloned.returncode != 0:
        print(f"the reference code could not be cloned from {args.reference}: {cloned.stderr.decode().strip()}")
        return None
    sys.path.insert(0, str(checkout / "code"))
    _shims(args.eval_episodes)
    p = spec.params
    directions = p["directions"]
    common = {
        "env_name": spec.task,
        "n_iter": args.episodes // (2 * directions),
        "n_directions": directions,
        "deltas_used": p["top"],
        "step_size": p["step_size"],
        "delta_std": p["noise"],
        "n_workers": 1,
        "rollout_length": 1000,
        "shift": p.get("alive_bonus", 0.0),
        "policy_type": "linear",
        "filter": "MeanStdFilter" if p.get("normalize_obs", True) else "NoFilter",
    }
    context = multiprocessing.get_context("fork")
    pending = [
        context.Process(target=_reference_seed, args=({**common, "seed": s, "dir_path": str(scratch / f"ref-{s}")},))
        for s in seeds
    ]
    running: list = []
    while pending or running:
        while pending and len(running) < 2:
            running.append(pending.pop(0))
            running[-1].start()
        running[0].join()
        if running[0].exitcode != 0:
            sys.exit(f"the reference failed on a seed (exit {running[0].exitcode})")
        running.pop(0)
    evaluations = {}
    for s in seeds:
        lines = (scratch / f"ref-{s}" / "log.txt").read_text().splitlines()
        header = lines[0].split("\t")
        rows = [dict(zip(header, line.split("\t"))) for line in lines[1:]]
        evaluations[s] = [(int(r["Iteration"]) * 2 * directions, float(r["AverageReward"])) for r in rows]
    return evaluations


def summarize(name: str, evaluations: dict[int, list[tuple[int, float]]], threshold: float, seconds: float) -> dict:
    reached = {s: episodes_to(threshold, e) for s, e in evaluations.items()}
    finals = {s: e[-1][1] if e else float("nan") for s, e in evaluations.items()}  # none: under 10 iterations ran
    hits = sorted(n for n in reached.values() if n is not None)
    quartiles = statistics.quantiles(hits, n=4, method="inclusive") if len(hits) > 1 else hits * 3
    print(f"{name}: {seconds:.0f} s")
    for s in sorted(evaluations):
        when = "never" if reached[s] is None else f"after {reached[s]} episodes"
        print(f"  seed {s}: reached {threshold:g} {when}; final evaluated return {finals[s]:.1f}")
    median = statistics.median(hits) if hits else float("nan")
    summary = {
        "median": median,
        "quartiles": quartiles,
        "never": len(reached) - len(hits),
        "final_median": statistics.median(finals.values()),
        "seconds": seconds,
    }
    q = ", ".join(f"{x:.0f}" for x in quartiles) if hits else "none"
    print(
        f"  episodes to {threshold:g}: median {median:.0f} (quartiles {q}) over {len(hits)} seeds that reach it; "
        f"{summary['never']} never; median final evaluated return {summary['final_median']:.1f}"
    )
    return summary


def main() -> None:
    args = arguments(__doc__, options)
    spec = TASKS[args.task]
    spec = dataclasses.replace(spec, params={**spec.params, **dict(args.set)})
    if spec.params["top"] > spec.params["directions"]:
        sys.exit(f"top ({spec.params['top']}) must not exceed directions ({spec.params['directions']})")
    import gymnasium
    import mujoco

    figures = Figures(describe({"mujoco": mujoco.__version__, "gymnasium": gymnasium.__version__}))
    seeds = args.seeds
    print(
        f"{spec.task}, ARS {spec.params}, seeds {seeds}, {args.episodes} training episodes, "
        f"{args.eval_episodes} evaluation rollouts every {EVAL_EVERY} iterations"
    )
    with tempfile.TemporaryDirectory(prefix="ars-reference-") as scratch:
        evaluations, mine = {}, None
        if args.only != "reference":
            started = time.perf_counter()
            evaluations = ours(args, spec, seeds, Path(scratch))
            mine = summarize("choreograph", evaluations, spec.threshold, time.perf_counter() - started)
        theirs_evaluations, theirs = None, None
        if args.only != "choreograph":
            started = time.perf_counter()
            theirs_evaluations = reference(args, spec, seeds, Path(scratch))
        if theirs_evaluations is not None:
            theirs = summarize("reference", theirs_evaluations, spec.threshold, time.perf_counter() - started)
    if mine is None and theirs is None:
        sys.exit("nothing measured: --only reference, and the reference could not be cloned")
    task = args.task
    for key, unit, figure in (
        ("median", "episodes", "median_episodes_to_threshold"),
        ("never", "seeds", "seeds_never_reaching"),
        ("final_median", "return", "median_final_eval_return"),
    ):
        if mine is None:
            figures.add(f"{task}_reference_{figure}", theirs[key], unit)
        else:
            figures.add(f"{task}_{figure}", mine[key], unit, peers={} if theirs is None else {"reference": theirs[key]})
    measured = mine is not None and theirs is not None
    if measured and theirs["median"] == theirs["median"] and mine["median"] == mine["median"]:  # neither NaN
        ratio = mine["median"] / theirs["median"]
        print(f"median episodes to threshold, ours / reference: {ratio:.2f} (below 1: ours reaches it sooner)")
        figures.add(f"{task}_median_episodes_ours_over_reference", ratio, "ratio", target=1.0)
    figures.write(args.json)
    if args.curves is not None:
        sides = ({} if mine is None else {"choreograph": evaluations}) | (
            {} if theirs_evaluations is None else {"reference": theirs_evaluations}
        )
        settings = {"eval_every": EVAL_EVERY, "eval_episodes": args.eval_episodes, "episodes": args.episodes}
        curves = {"task": spec.task, "threshold": spec.threshold, "params": spec.params, **settings, "sides": sides}
        args.curves.write_text(json.dumps(curves) + "\n")
        print(f"evaluations written to {args.curves}")


if __name__ == "__main__":
    main()
