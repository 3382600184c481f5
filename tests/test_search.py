"""Adaptive searches: configurations drawn by Optuna's samplers and trials stopped at milestones by
successive halving or Hyperband, the same whatever the worker count, kill -9 and resume; and
precise refusals of malformed `search` and `schedule` blocks."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import torch
import yaml

from orchestrator import sweep
from orchestrator.errors import UserError
from orchestrator.search import Search, SearchSpec
from orchestrator.trials import Trial
from tests.conftest import FAST_SWEEP, ROOT, read_metrics, read_summary, run_cli
from tests.test_dashboard import Recording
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


def test_tpe_draws_at_random_for_its_startup_then_models_and_learns_of_pruned_configurations():
    spec = {
        **SPEC,
        "trials": 9,
        "parallel": 3,
        "space": {**SPEC["space"], "policy.hidden": {"choice": [[8], [16, 16]]}},
    }
    random, tpe = (Search(SearchSpec.model_validate(spec | {"sampler": s, "startup": 6})) for s in ("random", "tpe"))
    drawn = {"random": [], "tpe": []}
    for _ in range(3):
        for name, search in (("random", random), ("tpe", tpe)):
            batch = search.ask()
            drawn[name].append(batch)
            for position, config in enumerate(batch):
                search.report(position, _score(config), step=200)
            search.tell([_score(c) for c in batch], [position == 0 for position in range(len(batch))])
    assert drawn["tpe"][:2] == drawn["random"][:2]  # the startup: the same seeded random draws
    assert drawn["tpe"][2] != drawn["random"][2]
    assert all(c["policy.hidden"] in ([8], [16, 16]) for batch in drawn["tpe"] for c in batch)
    pruned = [t for t in tpe._study.trials if t.state.name == "PRUNED"]
    assert len(pruned) == 3 and all(t.intermediate_values.keys() == {200} for t in pruned)


def _write(tmp_path, keys: dict, name: str = "sweep.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(keys, sort_keys=False))
    return path


def _search_block(run_dir) -> dict:
    return json.loads((run_dir / "summary.json").read_text())["search"]


def _on_one_worker(tmp_path, keys: dict):
    """The sweep file, and the run directory of its run on one worker."""
    path, one = _write(tmp_path, keys), tmp_path / "one"
    result = run_cli("run", str(path), "--workers", "1", "--run-dir", str(one))
    assert result.returncode == 0, result.stdout + result.stderr
    return path, one


def test_a_sampled_search_with_halving_is_the_same_on_1_and_3_workers_and_after_kill_9(tmp_path):
    path, one = _on_one_worker(tmp_path, SEARCH)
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

    # A resume whose sampler draws otherwise than the run did (another Optuna) is refused.
    summary = json.loads((one / "summary.json").read_text())
    summary["search"]["drawn"][4]["params.sigma0"] *= 1.5
    (one / "summary.json").write_text(json.dumps(summary))
    refused = run_cli("resume", str(one), "--in-process")
    assert refused.returncode == 2 and "configuration 4: the search drew" in refused.stdout, refused.stdout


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
    order = [(-entry["best_return"], entry["configuration"]) for entry in decision["ranking"]]
    assert order == sorted(order)  # ties to the lower configuration number
    rows = read_summary(run_dir)
    for row in rows:
        config = int(row["id"].split("-")[0][1:])
        assert (row["status"] == "finished") == (config in decision["kept"]), row
        if row["status"] == "stopped":
            assert row["episodes"] >= 16 and row["iterations"] < 6
    status = run_cli("status", str(run_dir))
    assert "configurations: 2 done, 0 running, 4 stopped early" in status.stdout
    best = max(
        decision["kept"], key=lambda c: (sum(r["best_return"] for r in rows if r["id"].startswith(f"c{c}-")), -c)
    )
    assert f"best so far: c{best} " in status.stdout, status.stdout

    # A stopped trial continues like a finished one: to a larger budget, the others as decided.
    before = read_metrics(run_dir)
    go_on = next(row["id"] for row in rows if row["status"] == "stopped")
    refused = run_cli("resume", str(run_dir), "--in-process", "--continue", "c9-s0")
    assert refused.returncode == 2 and "--continue c9-s0: expected a trial the schedule stopped" in refused.stdout
    result = run_cli("resume", str(run_dir), "--in-process", "--continue", go_on, "-o", "budget.iterations=8")
    assert result.returncode == 0, result.stdout + result.stderr
    after, rows_after = read_metrics(run_dir), {row["id"]: row for row in read_summary(run_dir)}
    assert rows_after[go_on]["status"] == "finished" and len(after[go_on]) == 8
    assert after[go_on][: len(before[go_on])] == before[go_on]
    for row in rows:
        if row["id"] != go_on:
            grown = 8 if row["status"] == "finished" else row["iterations"]
            assert (rows_after[row["id"]]["status"], len(after[row["id"]])) == (row["status"], grown), row
    assert yaml.safe_load((run_dir / "sweep.yaml").read_text())["schedule"]["continued"] == [go_on]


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


def test_the_cli_refuses_a_malformed_search_with_exit_2_naming_the_line(tmp_path):
    text = yaml.safe_dump(SEARCH, sort_keys=False).replace("log_uniform", "lognormal")
    path = tmp_path / "sweep.yaml"
    path.write_text(text)
    line = next(n for n, part in enumerate(text.splitlines(), 1) if "lognormal" in part) - 1  # its key's
    result = run_cli("run", str(path), "--in-process", "--run-dir", str(tmp_path / "run"))
    assert result.returncode == 2
    assert f"sweep.yaml:{line}: search.space.params.sigma0: expected one distribution" in result.stdout, result.stdout
    assert "Traceback" not in result.stdout + result.stderr and not (tmp_path / "run").exists()


PBT = {
    "name": "pbt",
    "algorithm": "ppo",
    "task": "InvertedPendulum-v5",
    "policy": {"type": "mlp", "hidden": [16]},
    "seeds": [0, 1, 2, 3],
    "budget": {"iterations": 7},
    "params": {"frames_per_batch": 256, "num_envs": 2, "epochs": 2, "entropy_coef": 0.01, "anneal_lr": False},
    "checkpoint": {"every": 5},
    "schedule": {
        "type": "pbt",
        "metric": "mean_return",
        "every": {"iterations": 2},
        "quantile": 0.25,
        "perturb": {"params.lr": [0.8, 1.25], "params.entropy_coef": [0.5, 2.0]},
    },
}


def _lineage(run_dir) -> dict[str, list[dict]]:
    return {
        folder.name: [json.loads(line) for line in (folder / "lineage.jsonl").read_text().splitlines()]
        for folder in sorted((run_dir / "trials").iterdir())
        if (folder / "lineage.jsonl").exists()
    }


def test_pbt_gives_the_same_lineage_and_numbers_on_1_and_2_workers_and_after_kill_9(tmp_path):
    path, one = _on_one_worker(tmp_path, PBT)
    lineage = _lineage(one)
    decisions = _search_block(one)["decisions"]
    # generations at iterations 2, 4 and 6, each the worst of four copying one of the best
    assert [d["generation"] for d in decisions] == [1, 2, 3]
    assert all(len(d["copied"]) == 1 for d in decisions)
    entries = [entry for trial in lineage.values() for entry in trial]
    assert sorted(e["iteration"] for e in entries) == [2, 4, 6]
    for decision in decisions:
        [copy] = decision["copied"]
        assert copy["trial"] == decision["ranking"][-1]["trial"] and copy["copied"] == decision["ranking"][0]["trial"]
    for trial, entries in lineage.items():
        for entry in entries:
            assert entry["copied"] != trial and set(entry["params"]) == {"params.lr", "params.entropy_coef"}
            assert {"mean_return", "copied_mean_return"} <= set(entry)
            ratio = entry["params"]["params.entropy_coef"] / 0.01
            assert any(abs(ratio - r) < 1e-9 for r in (0.5, 2.0, 0.25, 1.0, 4.0)), entry
        summary_row = next(row for row in read_summary(one) if row["id"] == trial)
        assert summary_row["params"] == entries[-1]["params"]
    curves = Recording(one / "dashboard" / "curves-0.rrd")
    for trial, entries in lineage.items():
        texts = [text[0] for text in curves.columns[f"/trials/lineage/{trial}:TextLog:text"]]
        assert len(texts) == len(entries), texts
        for text, e in zip(texts, entries):
            assert text.startswith(f"{trial} copied {e['copied']} (generation {e['generation']}): params.lr="), text
        assert curves.columns[f"/trials/lineage/{trial}:iteration"] == [e["iteration"] for e in entries]

    killed = tmp_path / "killed"
    first_copy = f"{decisions[0]['copied'][0]['trial']}"
    kill_points = [
        lambda: (killed / "trials" / first_copy / "lineage.jsonl").exists(),  # just after the first copy
        lambda: metrics_rows(killed, "c0-s3") >= 5,
    ]
    returncode, output = killed_and_resumed(path, killed, kill_points, workers=2)
    assert returncode == 0, output
    assert_same_results(killed, one)
    assert _lineage(killed) == lineage
    assert _search_block(killed)["decisions"] == decisions


PBT_MALFORMED = [
    (
        {"perturb": {"params.epochs": [0.8, 1.25]}},
        ["schedule.perturb.params.epochs", "only params.lr, params.entropy_coef"],
    ),
    ({"perturb": {"lr": [0.8]}}, ["schedule.perturb", "expected params.KEY"]),
    ({"perturb": {"params.lr": [0.0]}}, ["schedule.perturb.params.lr", "greater than 0"]),
    ({"every": {"iterations": 2, "env_steps": 100}}, ["schedule.every", "exactly one"]),
    ({"quantile": 0.7}, ["schedule.quantile", "less than or equal to 0.5"]),
    ({"metric": "reward"}, ["schedule.metric", "reports no 'reward'"]),
    ({"metric": "update_fps"}, ["schedule.metric", "reports no 'update_fps'", "mean_return"]),  # a timing
]


# Each: the whole sweep file, what was changed (the test's id), the fragments of the one message.
BAD = [({**SEARCH, **change}, change, fragments) for change, fragments in MALFORMED] + [
    ({**PBT, "schedule": {**PBT["schedule"], **change}}, change, fragments) for change, fragments in PBT_MALFORMED
]


@pytest.mark.parametrize("keys,change,fragments", BAD, ids=[json.dumps(change)[:60] for _, change, _ in BAD])
def test_malformed_search_and_schedule_blocks_are_one_precise_message(tmp_path, keys, change, fragments):
    path = _write(tmp_path, keys)
    with pytest.raises(UserError) as caught:
        sweep.load(path)
    message = str(caught.value)
    assert f"{path}:" in message, message
    for fragment in fragments:
        assert fragment in message, message


def test_pbt_is_refused_for_an_algorithm_that_cannot_change_params_mid_trial_and_with_a_search(tmp_path):
    cma = {**SEARCH, "schedule": {**PBT["schedule"], "perturb": {"params.sigma0": [0.8, 1.25]}}}
    with pytest.raises(UserError) as caught:
        sweep.load(_write(tmp_path, cma))
    assert "pbt evolves the sweep's own trials" in str(caught.value)
    assert "schedule.perturb.params.sigma0: cma_es can change none of its params while a trial runs" in str(
        caught.value
    )


def test_a_trial_that_copies_another_goes_on_with_its_own_perturbed_params(tmp_path):
    first, second = sweep.load(_write(tmp_path, {**PBT, "seeds": [0, 1]})).trials
    donor, trial = Trial(first, 0), Trial(second, 1)
    params = trial.params.model_copy(update={"lr": 1e-3, "entropy_coef": 0.05})
    trial.adopt(donor.algorithm.state_dict(), params, generation=1, entry={"generation": 1, "copied": donor.spec.id})
    assert trial.algorithm.optimizer.param_groups[0]["lr"] == 1e-3
    assert float(trial.algorithm.loss.entropy_coeff) == pytest.approx(0.05)
    weights = [p.detach().clone() for p in donor.algorithm.loss.parameters()]
    assert all(torch.equal(a, b) for a, b in zip(weights, trial.algorithm.loss.parameters()))
    restored = Trial(second, 1)
    restored.restore(trial.state())
    assert restored.params == params and restored.generation == 1 and restored.lineage == trial.lineage
    assert restored.algorithm.optimizer.param_groups[0]["lr"] == 1e-3
