"""LQR: the Riccati gain of a task linearized at rest, as a state-feedback policy that balances
gymnasium's pendulums from their seeded resets."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import yaml

from algorithms.common.lq import riccati
from tests.conftest import ROOT, read_metrics, run_cli
from tests.test_resume import assert_same_results
from workers.contract.planning import Linearize
from workers.simulation.linearize import linearize
from workers.simulation.tasks import Task

SWEEP = yaml.safe_load((ROOT / "experiments" / "pendulum-lqr.yaml").read_text())


def write(tmp_path, **changes):
    path = tmp_path / "lqr.yaml"
    path.write_text(yaml.safe_dump({**SWEEP, "seeds": [0, 1], "params": {"eval_episodes": 2}, **changes}))
    return path


def test_the_gain_solves_the_riccati_equation():
    """A scalar system against the quadratic's root, and a random stabilizable one's residual."""
    a, b, q, r = 1.2, 0.5, 2.0, 0.3
    # P = q + a^2 P - (a b P)^2 / (r + b^2 P)  <=>  b^2 P^2 + (r - a^2 r - q b^2) P - q r = 0
    c1, c0 = r - a * a * r - q * b * b, -q * r
    expected = (-c1 + math.sqrt(c1 * c1 - 4 * b * b * c0)) / (2 * b * b)
    K, P, residual = riccati(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]))
    assert P[0, 0] == pytest.approx(expected, rel=1e-12) and residual < 1e-10
    assert K[0, 0] == pytest.approx(-a * b * expected / (r + b * b * expected), rel=1e-12)
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(4, 4)), rng.normal(size=(4, 2))
    K, P, residual = riccati(A, B, np.eye(4), 0.1 * np.eye(2))
    assert residual < 1e-8 * np.abs(P).max() and np.abs(np.linalg.eigvals(A + B @ K)).max() < 1.0
    assert np.allclose(P, P.T) and np.linalg.eigvalsh(P).min() > 0


@pytest.mark.parametrize("task", ["InvertedPendulum-v5", "InvertedDoublePendulum-v5"])
def test_the_gain_equals_scipys_on_the_pendulums_linearized_at_rest(task):
    """scipy.linalg.solve_discrete_are on the same A, B, Q, R as the sweep's defaults, to 1e-8."""
    linear = linearize(Task(task), Linearize(start=np.zeros(0), action=np.zeros(1)))
    A, B, n = linear.A, linear.B, linear.A.shape[0]
    Q, R = np.diag(np.r_[np.full(n // 2, 1.0), np.full(n - n // 2, 0.1)]), np.diag([0.01])
    K, P, _ = riccati(A, B, Q, R)
    P_scipy = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K_scipy = -np.linalg.solve(R + B.T @ P_scipy @ B, B.T @ P_scipy @ A)
    assert np.abs(K - K_scipy).max() <= 1e-8 * np.abs(K_scipy).max()
    assert np.abs(P - P_scipy).max() <= 1e-8 * np.abs(P_scipy).max()


def test_the_finite_horizon_gain_is_the_recursions_first_and_tends_to_the_infinite_one():
    rng = np.random.default_rng(1)
    A, B, Q, R = rng.normal(size=(4, 4)), rng.normal(size=(4, 2)), np.eye(4), 0.1 * np.eye(2)
    one, _, _ = riccati(A, B, Q, R, steps=1)  # the last step of any horizon: P = Q after it
    assert np.allclose(one, -np.linalg.solve(R + B.T @ Q @ B, B.T @ Q @ A), rtol=1e-12, atol=0)
    two, P, _ = riccati(A, B, Q, R, steps=2)
    P1 = Q + A.T @ Q @ (A + B @ one)
    assert np.allclose(P, P1, rtol=1e-12) and np.allclose(two, -np.linalg.solve(R + B.T @ P1 @ B, B.T @ P1 @ A))
    infinite, _, _ = riccati(A, B, Q, R)
    assert np.abs(riccati(A, B, Q, R, steps=500)[0] - infinite).max() < 1e-9 * np.abs(infinite).max()


@pytest.mark.parametrize("task, full", [("InvertedPendulum-v5", 1000.0), ("InvertedDoublePendulum-v5", 9300.0)])
def test_lqr_balances_the_pendulums_for_the_whole_episode_on_10_seeds(tmp_path, task, full):
    run_dir = tmp_path / "run"
    sweep = write(tmp_path, task=task, seeds=list(range(10)), budget={"iterations": 2}, params={"eval_episodes": 1})
    result = run_cli("run", str(sweep), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0, result.stdout + result.stderr
    assert len(read_metrics(run_dir)) == 10
    for rows in read_metrics(run_dir).values():
        linearized, evaluated = rows
        assert linearized["episodes"] == 0 and linearized["riccati_residual"] < 1e-8
        assert linearized["spectral_radius"] < 1.0
        assert evaluated["mean_return"] >= full and evaluated["env_steps"] == 1000, evaluated
    replay = run_cli("replay", str(run_dir), "--trial", "c0-s1", "--save", str(tmp_path / "replay.rrd"))
    assert replay.returncode == 0 and "1000 steps" in replay.stdout, replay.stdout + replay.stderr


def test_lqr_has_the_same_numbers_on_two_workers_as_in_process(tmp_path):
    path = write(tmp_path)
    assert run_cli("run", str(path), "--in-process", "--run-dir", str(tmp_path / "here")).returncode == 0
    zenoh_run = run_cli("run", str(path), "--workers", "2", "--run-dir", str(tmp_path / "zenoh"))
    assert zenoh_run.returncode == 0, zenoh_run.stdout + zenoh_run.stderr
    assert_same_results(tmp_path / "here", tmp_path / "zenoh")


def test_lqr_takes_state_feedback_policies_only(tmp_path):
    result = run_cli("run", str(write(tmp_path, policy={"type": "linear"})), "--in-process")
    assert result.returncode == 2 and "lqr takes state_feedback policies, not linear" in result.stdout
