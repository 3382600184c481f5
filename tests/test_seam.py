"""The algorithm seam: what each algorithm module declares, and what the orchestrator derives from it."""

from __future__ import annotations

import ast
import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

import algorithms
from algorithms.common.interface import AlgorithmSpec, Metrics
from docs.params_tables import README, render, sections
from tests.conftest import ROOT, run_cli
from workers.contract import wire


def test_every_algorithm_module_declares_its_params_and_metrics():
    assert set(algorithms.names()) == {"ars", "cma_es", "dagger", "ilqr", "lqr", "mpc", "ppo", "samcon"}
    for name in algorithms.names():
        spec = algorithms.get(name)
        assert isinstance(spec, AlgorithmSpec) and issubclass(spec.metrics, Metrics)
        assert all(field.description for field in spec.params.model_fields.values()), name
        extra = [
            f for f in dataclasses.fields(spec.metrics) if f.name not in {f.name for f in dataclasses.fields(Metrics)}
        ]
        assert extra and all(f.metadata.get("description") for f in extra), name


def test_the_readme_params_tables_equal_the_params_models():
    text = README.read_text()
    assert sorted(sections(text)) == sorted(algorithms.names())
    assert text == render(text), "README.md's params tables are stale: run python docs/params_tables.py"
    for name in algorithms.names():  # every key, its default and its description are in the table
        for key, field in algorithms.get(name).params.model_fields.items():
            assert f"| `{key}` |" in text and str(field.description) in text, (name, key)


@pytest.mark.parametrize(
    "algorithm, typo, listed, not_listed",
    [
        (
            "cma_es",
            "sigam0",
            "alive_bonus, episodes_per_candidate, eval_episodes, eval_every, normalize_obs, popsize, sigma0; "
            "did you mean 'sigma0'",
            "clip_epsilon",
        ),
        ("ppo", "clip_epsilom", "did you mean 'clip_epsilon'", "sigma0"),
        (
            "ars",
            "step",
            "alive_bonus, directions, episodes_per_candidate, eval_episodes, eval_every, noise, normalize_obs, "
            "step_size, top",
            "popsize",
        ),
    ],
)
def test_an_unknown_key_lists_only_the_keys_of_the_trial_s_algorithm(sweep_file, algorithm, typo, listed, not_listed):
    path = sweep_file(algorithm=algorithm, params={typo: 1})
    result = run_cli("run", str(path), "--in-process")
    message = " ".join(result.stdout.split())
    assert result.returncode == 2 and f"params.{typo}: unknown key; expected one of:" in message, message
    assert listed in message and not_listed not in message, message


def test_a_request_kind_is_its_definition_on_the_wire():
    """Every kind declares a result, and travels by its declaration alone (no code per kind)."""
    from workers.simulation.handlers import HANDLERS

    for kind in wire.REQUESTS.values():
        assert issubclass(kind.RESULT, wire.Result) and set(kind.SHARED) <= set(kind.model_fields)
        assert kind in HANDLERS, f"no worker handler for {kind.KIND}"


ALGORITHM_MODULE = """
from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel

from algorithms.common.interface import AlgorithmSpec, Metrics, Policy, Told
from workers.contract.wire import Request, Result


class Params(BaseModel):
    pass


class Made:
    def ask(self) -> ASKED:
        return []

    def tell(self, results: Sequence[Result]) -> Told:
        return Told(Metrics(episodes=0, env_steps=0, best_return=None, mean_return=None), ())

    def stop(self) -> str | None:
        return None

    def policies(self) -> dict[str, Policy]:
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


ALGORITHM = AlgorithmSpec(summary="made", params=Params, metrics=Metrics, build=lambda params, shape: Made())
"""


@pytest.mark.parametrize("asked, accepted", [("list[Request]", True), ("list[dict[str, float]]", False)])
def test_the_type_checker_refuses_an_algorithm_whose_ask_returns_no_requests(tmp_path: Path, asked, accepted):
    module = tmp_path / "made.py"
    module.write_text(ALGORITHM_MODULE.replace("ASKED", asked))
    checked = subprocess.run(
        [sys.executable, "-m", "mypy", str(module)],
        cwd=ROOT,
        env={"MYPYPATH": str(ROOT)},
        capture_output=True,
        text=True,
    )
    if accepted:
        assert checked.returncode == 0, checked.stdout
    else:
        assert checked.returncode == 1 and 'got "Made", expected "Algorithm"' in checked.stdout, checked.stdout


def test_an_algorithm_is_imported_only_when_a_sweep_names_it(sweep_file):
    """Validating and building a CMA-ES sweep imports neither PPO's module nor torch, and pycma waits
    for the trial: a refused sweep file does not wait for it."""
    probe = (
        "import sys; from orchestrator import sweep; from orchestrator.trials import Trial; "
        f"spec = sweep.load({str(sweep_file())!r}).trials[0]; checked = 'cma' in sys.modules; "
        "Trial(spec, 0); "
        "print([checked, 'cma' in sys.modules, "
        "[m for m in sys.modules if m.split('.')[0] == 'torch' or m.startswith('algorithms.')]])"
    )
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    pycma_when_checked, pycma_when_built, modules = ast.literal_eval(done.stdout)
    assert not pycma_when_checked and pycma_when_built
    loaded = set(modules)
    assert "algorithms.cma_es" in loaded and not loaded & {"algorithms.ppo", "algorithms.ars", "torch"}, loaded
