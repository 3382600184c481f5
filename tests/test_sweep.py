"""Sweep files: expansion into trials, overrides, and every validation error (exit code 2)."""

from __future__ import annotations

import pytest
import yaml

from orchestrator import sweep
from orchestrator.errors import UserError
from tests.conftest import FAST_SWEEP, ROOT, run_cli


def test_grid_times_zip_times_seeds(sweep_file):
    path = sweep_file(
        seeds=[0, 1, 2],
        sweep={
            "grid": {"params.sigma0": [0.1, 0.5], "policy.type": ["linear", "mlp"]},
            "zip": {"params.popsize": [8, 16], "params.episodes_per_candidate": [1, 2]},
        },
    )
    trials = sweep.load(path).trials
    assert len(trials) == 2 * 2 * 2 * 3
    assert len({t.id for t in trials}) == len(trials)
    first = trials[0]
    assert first.id == "c0-s0" and first.seed == 0
    assert first.varied == {
        "params.sigma0": 0.1,
        "policy.type": "linear",
        "params.popsize": 8,
        "params.episodes_per_candidate": 1,
    }
    assert (first.params.sigma0, first.params.popsize, first.params.episodes_per_candidate) == (0.1, 8, 1)
    zipped = {(t.params.popsize, t.params.episodes_per_candidate) for t in trials}
    assert zipped == {(8, 1), (16, 2)}  # zip varies together, never crossed
    assert {t.config.policy.type for t in trials} == {"linear", "mlp"}


def test_overrides_are_typed_yaml_values(sweep_file):
    trials = sweep.load(sweep_file(), ["params.popsize=32", "task=Hopper-v5", "policy={type: mlp, hidden: [8]}"]).trials
    assert all(t.params.popsize == 32 and t.config.task == "Hopper-v5" for t in trials)
    assert trials[0].config.policy.hidden == [8]


def test_seed_ids_are_stable_when_seeds_are_added(sweep_file):
    few = {t.id for t in sweep.load(sweep_file(seeds=[0, 1])).trials}
    more = {t.id for t in sweep.load(sweep_file(seeds=[0, 1, 5])).trials}
    assert few < more and more - few == {"c0-s5"}


BAD = [
    # (what to change, expected fragments of the one message)
    ({"params": {"sigam0": 0.5}}, ["sweep.yaml:", "params.sigam0", "unknown key", "did you mean 'sigma0'"]),
    ({"budget": {"episods": 10}}, ["budget.episods", "did you mean 'episodes'"]),
    ({"polcy": {"type": "linear"}}, ["polcy", "did you mean 'policy'"]),
    ({"task": "Hoper-v5"}, ["task", "unknown gymnasium MuJoCo v5 env id 'Hoper-v5'", "did you mean 'Hopper-v5'"]),
    ({"task": "CartPole-v1"}, ["task", "expected one of", "Hopper-v5"]),
    ({"algorithm": "cmaes"}, ["algorithm", "did you mean 'cma_es'"]),
    ({"params": {"popsize": "many"}}, ["params.popsize", "valid integer", "many"]),
    ({"params": {"sigma0": -1}}, ["params.sigma0", "greater than 0"]),
    ({"seeds": [0, 0]}, ["seeds", "distinct"]),
    ({"seeds": "zero"}, ["seeds", "valid list"]),
    ({"budget": {}}, ["budget", "at least one of episodes, env_steps, iterations"]),
    ({"policy": {"type": "mlp", "hiden": [4]}}, ["policy.hiden", "did you mean 'hidden'"]),
    ({"policy": {"type": "transformer"}}, ["policy", "linear", "mlp"]),
    (
        {"sweep": {"zip": {"params.popsize": [8, 16], "params.sigma0": [0.1]}}},
        ["sweep.zip", "equal lengths", "params.popsize has 2", "params.sigma0 has 1"],
    ),
    (
        {"sweep": {"grid": {"params.sigam0": [0.1, 0.2]}}},
        ["sweep.grid.params.sigam0", "params.sigam0", "did you mean 'sigma0'"],
    ),
    ({"sweep": {"grid": {"params.sigma0": [0.1, -2]}}}, ["sweep.grid.params.sigma0", "greater than 0"]),
]


@pytest.mark.parametrize("change,fragments", BAD, ids=[str(c) for c, _ in BAD])
def test_invalid_sweep_is_one_precise_message(sweep_file, change, fragments):
    path = sweep_file(**change)
    with pytest.raises(UserError) as caught:
        sweep.load(path)
    message = str(caught.value)
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, message


def test_errors_point_at_the_line(sweep_file):
    text = "name: x\nalgorithm: cma_es\ntask: Swimmer-v5\nseeds: [0]\nbudget:\n  episodes: 10\n  episods: 5\n"
    with pytest.raises(UserError, match=r"sweep.yaml:7: budget.episods: unknown key"):
        sweep.load(sweep_file(text))
    grid = (
        "name: x\nalgorithm: cma_es\ntask: Swimmer-v5\nseeds: [0]\nbudget: {episodes: 3}\nsweep:\n  grid:\n"
        "    params.popsize: [8, 1]\n"
    )
    with pytest.raises(
        UserError,
        match=r"sweep.yaml:8 \(sweep.grid.params.popsize\): params.popsize: .*"
        r"greater than or equal to 2 \(got 1\)",
    ):
        sweep.load(sweep_file(grid))


def test_missing_key_and_yaml_syntax_errors(sweep_file):
    keys = dict(FAST_SWEEP)
    del keys["task"]
    with pytest.raises(UserError, match="task: required key is missing"):
        sweep.load(sweep_file(yaml.safe_dump(keys)))
    with pytest.raises(UserError, match=r"sweep.yaml:3: not valid YAML: expected .,. or .\]."):
        sweep.load(sweep_file("name: x\nalgorithm: [cma_es\n"))
    with pytest.raises(UserError, match="must be a mapping"):
        sweep.load(sweep_file("- just\n- a list\n"))


def test_bad_override_names_the_flag(sweep_file):
    with pytest.raises(UserError, match=r"\(-o params.popsize=-3\): params.popsize"):
        sweep.load(sweep_file(), ["params.popsize=-3"])
    with pytest.raises(UserError, match="expected KEY=VALUE"):
        sweep.load(sweep_file(), ["popsize"])


def test_cli_exits_2_and_leaves_no_run_directory(sweep_file, tmp_path):
    path = sweep_file(params={"sigam0": 0.5})
    result = run_cli("run", str(path), "--workers", "0", cwd=tmp_path)
    assert result.returncode == 2
    assert "did you mean 'sigma0'" in result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    assert not (tmp_path / "runs").exists()

    missing = run_cli("run", str(tmp_path / "nope.yaml"), cwd=tmp_path)
    assert missing.returncode == 2 and "cannot read the sweep file" in missing.stdout
    bad_flag = run_cli("run", str(sweep_file()), "--listen", "nonsense", cwd=tmp_path)
    assert bad_flag.returncode == 2 and "--listen" in bad_flag.stdout
    assert run_cli("run", str(sweep_file()), "--workers", "-1", cwd=tmp_path).returncode == 2
    assert run_cli("status", str(tmp_path)).returncode == 2
    assert not (tmp_path / "runs").exists()


# walk-feedback.yaml and walk-mpc-ilqr-tvlqr.yaml need a samcon or mpc trial, walk-mpc-feedback.yaml an
# mpc one and walk-dagger-ppo.yaml a PPO one: tests/test_tracking_methods.py, tests/test_mpc.py and
# tests/test_dagger.py check them with one.
NEEDS_A_TRIAL = (
    "walk-feedback.yaml",
    "walk-mpc-feedback.yaml",
    "walk-mpc-ilqr-feedback.yaml",
    "walk-mpc-ilqr-tvlqr.yaml",
    "walk-dagger-ppo.yaml",
)
SHIPPED = sorted(p for p in (ROOT / "experiments").glob("*.yaml") if p.name not in NEEDS_A_TRIAL)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_sweep_files_are_valid(path):
    plan = sweep.load(path)
    assert plan.trials or plan.search is not None  # a search draws its trials as it runs
