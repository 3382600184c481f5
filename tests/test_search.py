"""Adaptive searches: configurations drawn by Optuna's samplers and trials stopped at milestones by
successive halving or Hyperband, the same whatever the worker count, kill -9 and resume; and
precise refusals of malformed `search` and `schedule` blocks."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from orchestrator import sweep
from orchestrator.errors import UserError
from orchestrator.search import Search, SearchSpec
from tests.conftest import FAST_SWEEP, ROOT, read_summary, run_cli
from tests.test_resume import assert_same_results, killed_and_resumed, metrics_rows

SPEC = {
    "sampler": "tpe",
    "trials": 14,
    "parallel": 3,
    "seed": 0,
    "space": {
        "params.sigma0": {"log_uniform": [0.01, 1.0]},
        "params.popsize": {"choice": [8, 16, 32]},
        "params.lr": {"uniform": [1.0e-4, 1.0e-3]},
    },
    "objective": {"metric": "best_return", "mode": "max"},
}
# Two batches of three configurations x two seeds; halving at iterations 3 and 6 of 9.
SEARCH = {
    **FAST_SWEEP,
    "name": "search",
    "budget": {"iterations": 9},
    "checkpoint": {"every": 2},
    "search": {
        "sampler": "tpe",
        "trials": 6,
        "parallel": 3,
        "seed": 3,
        "space": {"params.sigma0": {"log_uniform": [0.02, 1.0]}, "params.popsize": {"choice": [4, 8, 16]}},
        "objective": {"metric": "best_return"},
    },
    "schedule": {
        "type": "successive_halving",
        "metric": "best_return",
        "milestones": {"iterations": [3, 6]},
        "keep": 0.5,
    },
}


def _score(config: dict) -> float:
    return -(abs(config["params.sigma0"] - 0.3) + config["params.popsize"] / 100 + config["params.lr"] * 100)


def _search(spec: dict) -> list[tuple[list[dict], list[float]]]:
    search, batches = Search(SearchSpec.model_validate(spec)), []
    while not search.done:
        configurations = search.ask()
        objectives = [_score(c) for c in configurations]
        search.tell(objectives, [False] * len(objectives))
        batches.append((configurations, objectives))
    return batches


@pytest.mark.parametrize("sampler", ["random", "tpe"])
def test_a_search_draws_the_same_configurations_in_another_process(sampler):
    spec = SPEC | {"sampler": sampler}
    batches = _search(spec)
    assert [len(c) for c, _ in batches] == [3, 3, 3, 3, 2]
    code = f"from tests.test_search import _search; print(repr(_search({spec!r})))"
    other = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert other.returncode == 0, other.stderr
    assert other.stdout.strip() == repr(batches)


def _write(tmp_path, keys: dict, name: str = "sweep.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(keys, sort_keys=False))
    return path


def _search_block(run_dir) -> dict:
    return json.loads((run_dir / "summary.json").read_text())["search"]


def test_a_sampled_search_with_halving_is_the_same_on_1_and_3_workers_and_after_kill_9(tmp_path):
    path = _write(tmp_path, SEARCH)
    one = tmp_path / "one"
    result = run_cli("run", str(path), "--workers", "1", "--run-dir", str(one))
    assert result.returncode == 0, result.stdout + result.stderr
    search = _search_block(one)
    assert (search["configurations"], search["done"], search["stopped"], search["running"]) == (6, 2, 4, 0)
    # keep 0.5 of 3 is 1, then 1 of 1, in each of the two batches
    assert [len(d["ranking"]) for d in search["decisions"]] == [3, 1, 3, 1]
    stopped = [row for row in read_summary(one) if row["status"] == "stopped"]
    assert len(stopped) == 8 and all(row["iterations"] == 3 for row in stopped)
    assert all(row["reason"].startswith("successive_halving at iterations 3: best_return") for row in stopped)

    killed = tmp_path / "killed"
    kill_points = [
        lambda: (killed / "trials" / "c0-s0" / "checkpoints" / "00000003.ckpt").exists(),  # waiting at a milestone
        lambda: metrics_rows(killed, "c3-s0") >= 1,  # the second batch started
        lambda: any(metrics_rows(killed, f"c{c}-s1") >= 5 for c in (3, 4, 5)),  # past the second batch's first
    ]
    returncode, output = killed_and_resumed(path, killed, kill_points, workers=3)
    assert returncode == 0, output
    assert_same_results(killed, one)
    assert _search_block(killed) == search

    status = run_cli("status", str(killed))
    assert "configurations: 2 done, 0 running, 4 stopped early, 0 failed, of 6" in status.stdout, status.stdout
    assert f"best so far: c{search['best']['configuration']}" in status.stdout


def test_hyperband_brackets_decide_from_their_own_milestone_on(tmp_path):
    keys = {
        **SEARCH,
        "search": {**SEARCH["search"], "trials": 4, "parallel": 4, "sampler": "random"},
        "schedule": {**SEARCH["schedule"], "type": "hyperband"},
    }
    run_dir = tmp_path / "run"
    result = run_cli("run", str(_write(tmp_path, keys)), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0, result.stdout + result.stderr
    decisions = [
        (d["group"], d["iterations"], [r["configuration"] for r in d["ranking"]])
        for d in _search_block(run_dir)["decisions"]
    ]
    # bracket 0 holds configurations 0 and 2, judged at 3 then 6; bracket 1 holds 1 and 3, judged at 6 only
    assert [(g, it, sorted(c)) for g, it, c in decisions][:1] == [(0, 3, [0, 2])]
    assert (1, 6, [1, 3]) in [(g, it, sorted(c)) for g, it, c in decisions]
    assert not any(g == 1 and it == 3 for g, it, _ in decisions)


def test_a_grid_with_halving_stops_the_same_configurations_and_status_shows_them(tmp_path):
    keys = {
        **FAST_SWEEP,
        "budget": {"iterations": 6},
        "sweep": {"grid": {"params.sigma0": [0.02, 0.5, 1.0], "params.popsize": [4, 8]}},
        "schedule": {
            "type": "successive_halving",
            "metric": "best_return",
            "milestones": {"episodes": [16]},
            "keep": 0.34,
        },
    }
    run_dir = tmp_path / "run"
    result = run_cli("run", str(_write(tmp_path, keys)), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0, result.stdout + result.stderr
    [decision] = _search_block(run_dir)["decisions"]
    assert len(decision["ranking"]) == 6 and len(decision["kept"]) == 2
    values = [entry["best_return"] for entry in decision["ranking"]]
    assert values == sorted(values, reverse=True)
    rows = read_summary(run_dir)
    for row in rows:
        config = int(row["id"].split("-")[0][1:])
        assert (row["status"] == "finished") == (config in decision["kept"]), row
        if row["status"] == "stopped":
            assert row["episodes"] >= 16 and row["iterations"] < 6
    status = run_cli("status", str(run_dir))
    assert "configurations: 2 done, 0 running, 4 stopped early" in status.stdout


MALFORMED = [
    (
        {"search": {**SEARCH["search"], "space": {"params.sigam0": {"uniform": [0.1, 1]}}}},
        ["(search.space.params.sigam0)", "did you mean 'sigma0'"],
    ),
    (
        {"search": {**SEARCH["search"], "space": {"params.sigma0": {"uniform": [1, 0.1]}}}},
        ["search.space.params.sigma0", "empty"],
    ),
    (
        {"search": {**SEARCH["search"], "space": {"params.sigma0": {"normal": [0, 1]}}}},
        ["search.space.params.sigma0", "expected one distribution", "normal"],
    ),
    (
        {"search": {**SEARCH["search"], "space": {"params.popsize": {"choice": [1, 8]}}}},
        ["(search.space.params.popsize)", "greater than or equal to 2 (got 1)"],
    ),
    (
        {"search": {**SEARCH["search"], "space": {"params.popsize": {"uniform": [4, 8]}}}},
        ["params.popsize", "valid integer"],
    ),
    (
        {"search": {**SEARCH["search"], "space": {"task": {"choice": ["Hopper-v5"]}}}},
        ["search.space.task", "cannot be searched"],
    ),
    ({"search": {**SEARCH["search"], "sampler": "cmaes"}}, ["search.sampler", "'random' or 'tpe'"]),
    (
        {"search": {**SEARCH["search"], "objective": {"metric": "best"}}},
        ["search.objective.metric", "reports no 'best'", "best_return"],
    ),
    (
        {"search": {**SEARCH["search"], "objective": {"metric": "elapsed_s"}}},
        ["search.objective.metric", "reports no 'elapsed_s'"],
    ),
    ({"sweep": {"grid": {"params.sigma0": [0.1, 0.2]}}}, ["search:", "takes no sweep.grid"]),
    ({"schedule": {**SEARCH["schedule"], "type": "asha"}}, ["schedule", "successive_halving", "hyperband"]),
    ({"schedule": {**SEARCH["schedule"], "milestones": {"iterations": [6, 3]}}}, ["schedule.milestones", "increasing"]),
    (
        {"schedule": {**SEARCH["schedule"], "milestones": {"iterations": [3], "episodes": [9]}}},
        ["schedule.milestones", "exactly one"],
    ),
    (
        {"schedule": {**SEARCH["schedule"], "milestones": {"iterations": [3, 9]}}},
        ["schedule.milestones.iterations", "before the budget's iterations: 9"],
    ),
    ({"schedule": {**SEARCH["schedule"], "keep": 1.5}}, ["schedule.keep", "less than 1"]),
    ({"schedule": {**SEARCH["schedule"], "metric": "sigma0"}}, ["schedule.metric", "reports no 'sigma0'"]),
]


@pytest.mark.parametrize("change,fragments", MALFORMED, ids=[json.dumps(c)[:60] for c, _ in MALFORMED])
def test_malformed_search_and_schedule_blocks_are_one_precise_message(tmp_path, change, fragments):
    path = _write(tmp_path, {**SEARCH, **change})
    with pytest.raises(UserError) as caught:
        sweep.load(path)
    message = str(caught.value)
    assert f"{path}:" in message, message
    for fragment in fragments:
        assert fragment in message, message


def test_the_cli_refuses_a_malformed_search_with_exit_2_naming_the_line(tmp_path):
    text = yaml.safe_dump(SEARCH, sort_keys=False).replace("log_uniform", "lognormal")
    path = tmp_path / "sweep.yaml"
    path.write_text(text)
    line = next(n for n, part in enumerate(text.splitlines(), 1) if "lognormal" in part) - 1  # its key's
    result = run_cli("run", str(path), "--in-process", "--run-dir", str(tmp_path / "run"))
    assert result.returncode == 2
    assert f"sweep.yaml:{line}: search.space.params.sigma0: expected one distribution" in result.stdout, result.stdout
    assert "Traceback" not in result.stdout + result.stderr and not (tmp_path / "run").exists()
