"""iLQR: equal to LQR on a linear system, a cost that never rises on gymnasium's pendulums, Tassa's
regularization, and the same numbers on any number of workers and across kill -9."""

from __future__ import annotations

import numpy as np
import yaml

from algorithms.common.lq import backward_pass, riccati, trajectory_cost
from tests.conftest import ROOT, read_metrics, run_cli
from tests.test_resume import write
from tests.test_tracking_methods import WALK, _same_after_kill_9_on_two_workers_as_on_one, run_job
from workers.contract.kinds import WIDTH
from workers.contract.planning import Follow, Followed
from workers.contract.policies.time_varying import TimeVaryingPolicy

SWEEP = yaml.safe_load((ROOT / "experiments" / "pendulum-ilqr.yaml").read_text())


def _linear_rollout(A, B, x0, actions, gains=None, states=None):
    """The trajectory of x' = A x + B u (its target 0: the residual is the state)."""
    xs = [x0]
    applied = []
    for t, u in enumerate(actions):
        if gains is not None:
            u = u + gains[t] @ (xs[-1] - states[t])
        applied.append(u)
        xs.append(A @ xs[-1] + B @ u)
    return np.array(xs), np.array(applied)


def test_on_a_linear_system_ilqr_is_lqr_after_one_iteration():
    """Its gains are the finite-horizon Riccati recursion's at every step, its first step achieves
    exactly the reduction it expects, and a second finds nothing left to improve."""
    rng = np.random.default_rng(0)
    n, nu, steps = 4, 2, 30
    A, B = np.eye(n) + 0.1 * rng.normal(size=(n, n)), 0.1 * rng.normal(size=(n, nu))
    q, r = np.array([1.0, 2.0, 0.1, 0.3]), np.array([0.01, 0.05])
    As, Bs = np.repeat(A[None], steps, 0), np.repeat(B[None], steps, 0)
    xs, us = _linear_rollout(A, B, rng.normal(size=n), np.zeros((steps, nu)))
    first = backward_pass(As, Bs, xs, us, q, r, q, mu=0.0)
    assert first is not None
    for t in range(steps):
        expected, _, _ = riccati(A, B, np.diag(q), np.diag(r), steps=steps - t)
        np.testing.assert_allclose(first.K[t], expected, rtol=1e-9, atol=1e-12)
    new_xs, new_us = _linear_rollout(A, B, xs[0], us + first.k, first.K, xs[:-1])
    before, after = trajectory_cost(xs, us, q, r, q), trajectory_cost(new_xs, new_us, q, r, q)
    assert before - after > 0 and np.isclose(before - after, -sum(first.dV), rtol=1e-9)
    # the optimum: LQR's own closed loop from x0
    lqr_xs, lqr_us = [xs[0]], []
    for t in range(steps):
        lqr_us.append(riccati(A, B, np.diag(q), np.diag(r), steps=steps - t)[0] @ lqr_xs[-1])
        lqr_xs.append(A @ lqr_xs[-1] + B @ lqr_us[-1])
    np.testing.assert_allclose(new_us, lqr_us, rtol=1e-8, atol=1e-12)
    second = backward_pass(As, Bs, new_xs, new_us, q, r, q, mu=0.0)
    assert second is not None and np.abs(second.k).max() < 1e-9 and abs(sum(second.dV)) < 1e-12


def _run(tmp_path, name, **changes):
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({**SWEEP, "seeds": [0], **changes}))
    run_dir = tmp_path / name
    result = run_cli("run", str(path), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0, result.stdout + result.stderr
    return run_dir, read_metrics(run_dir)["c0-s0"]


def test_on_the_pendulum_the_cost_never_rises_and_the_trajectory_balances_to_its_end(tmp_path):
    run_dir, rows = _run(tmp_path, "pendulum", seeds=[0])
    searched = [row for row in rows if row["step"] is not None]
    accepted = [row["cost"] for row in [rows[0], *(row for row in searched if row["step"] > 0)]]
    assert len(accepted) > 3 and all(b <= a for a, b in zip(accepted, accepted[1:])), accepted
    assert accepted[-1] < 0.01 * accepted[0]
    assert rows[-1]["step"] is None and rows[-1]["best_return"] == 50.0  # 50 steps, none terminated
    summary = yaml.safe_load((run_dir / "summary.json").read_text())
    assert summary["trials"][0]["reason"].startswith("converged after")
    replay = run_cli("replay", str(run_dir), "--trial", "c0-s0", "--save", str(tmp_path / "replay.rrd"))
    assert replay.returncode == 0 and "50 steps, return 50.0" in replay.stdout, replay.stdout + replay.stderr


def test_the_regularization_rises_after_every_rejected_step_and_the_cost_never_does(tmp_path):
    """The double pendulum from a fall, a step accepted only when it achieves half the reduction the
    backward pass predicts: its line searches fail where the dynamics bend (whether they fail at the
    default, any reduction, depends on the machine's floating point), and each failure raises mu by
    Tassa's schedule (the linearization stands, so the next row searches again)."""
    params = {**SWEEP["params"], "min_reduction_ratio": 0.5}
    policy = {"type": "time_varying", "steps": 40}
    _, rows = _run(tmp_path, "double", task="InvertedDoublePendulum-v5", policy=policy, params=params)
    rejected = [i for i, row in enumerate(rows) if row["step"] == 0.0]
    assert rejected, [row["step"] for row in rows]
    for i in rejected:
        assert rows[i]["regularization"] > rows[i - 1]["regularization"] and rows[i]["cost"] == rows[i - 1]["cost"]
        if i + 1 < len(rows):
            assert rows[i + 1]["step"] is not None  # searched again, not linearized again
    costs = [row["cost"] for row in rows]
    assert all(b <= a for a, b in zip(costs, costs[1:]))


def test_ilqr_gives_the_same_numbers_on_one_worker_and_on_two_killed_and_resumed(tmp_path):
    _same_after_kill_9_on_two_workers_as_on_one(
        tmp_path, {**SWEEP, "seeds": [0, 1], "budget": {"iterations": 8}, "checkpoint": {"every": 1}}
    )
    with np.load(tmp_path / "one" / "trials" / "c0-s0" / "best_policy.npz") as saved:
        assert saved["gains"].shape == (50, 1, 4) and saved["states"].shape == (50, 4)


def test_a_follow_job_holds_its_feedback_to_the_trajectory_it_was_given():
    """Following a trajectory with its own actions and any gain retraces it exactly, past the
    episode's termination."""
    spec = TimeVaryingPolicy(steps=20, nq=2, nv=2, na=0)
    zero = (np.zeros((0, 0, 0)), np.zeros((0, 0)))
    actions = 0.3 * np.sin(np.arange(20))[:, None]
    [free] = run_job(
        "InvertedPendulum-v5", spec, Follow(start=np.zeros(0), seed=4, actions=actions, gains=zero[0], states=zero[1])
    )
    gains = np.random.default_rng(0).normal(size=(20, 1, 4))
    [held] = run_job(
        "InvertedPendulum-v5",
        spec,
        Follow(start=np.zeros(0), seed=4, actions=actions, gains=gains, states=free.points[:-1]),
    )
    assert isinstance(free, Followed) and isinstance(held, Followed)
    np.testing.assert_allclose(held.points, free.points, atol=1e-12)
    np.testing.assert_allclose(free.residuals[:, :2], free.points[:, :2], atol=1e-12)  # the target: qpos0 = 0 at rest
    # it fell, terminating the episode's return, and the trajectory went on to its end
    assert free.length < 20 and free.terminated and free.episode_return == free.length - 1
    assert len(free.points) == 21 and not free.diverged


def test_bad_ilqr_params_exit_2_naming_the_key(tmp_path):
    cases = {
        "position_cost": ({"position_cost": -1.0}, "params.position_cost"),  # Q not positive semidefinite
        "action_cost": ({"action_cost": 0.0}, "params.action_cost"),  # R not positive definite
        "line_search": ({"line_search": 0}, "params.line_search"),
    }
    for name, (params, expected) in cases.items():
        result = run_cli(
            "run", str(write(tmp_path, {**SWEEP, "params": params})), "--in-process", "--run-dir", str(tmp_path / name)
        )
        assert result.returncode == 2 and expected in result.stdout, (name, result.stdout)
        assert "Traceback" not in result.stdout + result.stderr and not (tmp_path / name).exists()
    result = run_cli("run", str(write(tmp_path, {**SWEEP, "policy": {"type": "linear"}})), "--in-process")
    assert result.returncode == 2 and "ilqr takes time_varying policies, not linear" in " ".join(result.stdout.split())


def test_on_a_tracking_task_it_optimizes_from_the_clip_s_start_towards_the_reference_and_replays(tmp_path):
    """Walk's first 10 control steps: the cost of the state's deviation from the reference state
    falls, the rows carry the tracking metrics, and replay plays the time-varying policy from the
    clip's start."""
    config = {"task": WALK, "policy": {"type": "time_varying", "steps": 10}, "budget": {"iterations": 9}}
    run_dir, rows = _run(tmp_path, "walk", **config)
    accepted = [rows[0]["cost"], *(row["cost"] for row in rows if row["step"])]
    assert len(accepted) >= 3 and all(b < a for a, b in zip(accepted, accepted[1:])), accepted
    assert rows[-1]["end_effector_error"] < rows[0]["end_effector_error"] and rows[-1]["success"] == 1.0
    with np.load(run_dir / "trials" / "c0-s0" / "best_policy.npz") as saved:
        assert saved["gains"].shape[:2] == (10, 28) and saved["tracking"].shape == (10, WIDTH)
    replay = run_cli("replay", str(run_dir), "--trial", "c0-s0", "--save", str(tmp_path / "walk.rrd"))
    assert replay.returncode == 0 and "10 steps" in replay.stdout, replay.stdout + replay.stderr
