"""ARS, the proof of the algorithm seam: one algorithm module, one request kind and its handler."""

from __future__ import annotations

import numpy as np

from algorithms.ars import Ars, ArsParams
from algorithms.common.interface import TrialShape
from tests.conftest import popen_cli, read_summary, run_cli
from tests.test_protocol import assert_same
from tests.test_resume import assert_same_results, checkpoint_written, metrics_rows, wait_for, write
from workers.contract import wire
from workers.contract.kinds import Antithetic, Evaluate, Evaluated
from workers.contract.policies.base import StateSize
from workers.contract.policies.linear import LinearPolicy
from workers.contract.policies.mlp import MlpPolicy
from workers.simulation.handlers import JobRunner

ARS = {
    "name": "ars",
    "algorithm": "ars",
    "task": "InvertedPendulum-v5",
    "policy": {"type": "linear"},
    "seeds": [0, 1],
    "budget": {"iterations": 12},
    "params": {"directions": 4, "top": 2, "noise": 0.05},
    "checkpoint": {"every": 3},
    "dashboard": {"motion_every": 0},
}


def shape(obs_dim: int = 4, n_params: int = 5) -> TrialShape:
    return TrialShape(obs_dim, 1, LinearPolicy(), n_params, 0, None, None, None, 0.04, StateSize(2, 2, 0))


def test_a_job_carries_seeds_not_vectors():
    """Its size grows by a seed per direction, whatever the policy's size."""

    def size(directions: int, spec, n_params: int) -> int:
        ars = Ars(ArsParams(directions=directions), shape(11, n_params))
        return len(wire.encode(wire.Job(job_id="j", task="Hopper-v5", policy=spec, requests=tuple(ars.ask()))))

    small, large = (LinearPolicy(), 36), (MlpPolicy(hidden=[64, 64]), 5123)
    per_direction = {size(17, *policy) - size(1, *policy) for policy in (small, large)}
    assert len(per_direction) == 1 and per_direction.pop() / 16 < 64  # bytes per direction: a seed in the header


def test_the_step_follows_the_paper_and_the_worker_draws_the_same_directions():
    params = ArsParams(directions=3, top=2, step_size=0.1, noise=0.5, normalize_obs=False)
    ars = Ars(params, shape())
    requests = ars.ask()
    returns = {0: (1.0, 0.0), 1: (5.0, 2.0), 2: (0.0, 3.0)}  # top 2 by max(r+, r-): directions 1 and 2

    def episode(value: float) -> Evaluated:
        return Evaluated(
            returns=np.array([value]), lengths=np.array([3]), obs_count=3, obs_mean=np.zeros(4), obs_m2=np.zeros(4)
        )

    metrics = ars.tell([Antithetic(plus=episode(p), minus=episode(m)) for p, m in returns.values()]).metrics
    used = np.array([5.0, 2.0, 0.0, 3.0])
    expected = 0.1 / (2 * used.std()) * (3.0 * requests[1].direction() - 3.0 * requests[2].direction())
    np.testing.assert_allclose(ars.theta, expected, rtol=1e-12)
    assert metrics.sigma_r == used.std() and metrics.best_return == 5.0 and metrics.episodes == 6
    best = ars.policies()["best"]
    assert np.array_equal(best.params, 0.5 * requests[1].direction())  # theta was 0: the best was theta + nu delta

    # The worker evaluates exactly theta +- nu delta, delta drawn from the request's seed.
    def run(request) -> list:
        job = wire.Job(job_id="j", task="InvertedPendulum-v5", policy=LinearPolicy(), requests=(request,))
        return list(JobRunner("here").run(job).results)

    asked = requests[1]
    [pair] = run(asked)
    for sign, side in ((1.0, pair.plus), (-1.0, pair.minus)):
        params = asked.params + sign * (0.5 * asked.direction())
        same = Evaluate(params=params, obs_mean=asked.obs_mean, obs_std=asked.obs_std, seeds=asked.seeds)
        assert_same(side, run(same)[0])


def test_ars_learns_and_has_the_same_numbers_with_one_and_with_three_workers(tmp_path):
    path = write(tmp_path, ARS)
    for workers in ("1", "3"):
        result = run_cli("run", str(path), "--workers", workers, "--run-dir", str(tmp_path / workers))
        assert result.returncode == 0, result.stdout + result.stderr
        joined = result.stderr  # "worker ... joined (N connected)", once per worker
        assert f"joined ({workers} connected)" in joined and f"({int(workers) + 1} connected)" not in joined
    assert_same_results(tmp_path / "1", tmp_path / "3")
    rows = read_summary(tmp_path / "1")
    assert all(row["status"] == "finished" and row["episodes"] == 12 * 8 for row in rows)
    assert max(row["best_return"] for row in rows) >= 200  # random linear policies balance for ~5-30 steps


def test_ars_after_kill_9_and_resume_and_when_extended_equals_a_run_that_never_stopped(tmp_path):
    reference = tmp_path / "reference"
    long = write(tmp_path, ARS, "long.yaml", budget={"iterations": 12})
    assert run_cli("run", str(long), "--in-process", "--run-dir", str(reference)).returncode == 0

    run_dir = tmp_path / "killed"
    proc = popen_cli(
        "run", str(write(tmp_path, ARS, budget={"iterations": 9})), "--workers", "2", "--run-dir", str(run_dir)
    )
    wait_for(lambda: checkpoint_written(run_dir, 3) and metrics_rows(run_dir) >= 5, proc)
    proc.kill()
    proc.wait()
    resumed = run_cli("resume", str(run_dir), "--workers", "2")
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    extended = run_cli("resume", str(run_dir), "-o", "budget.iterations=12", "--in-process")
    assert extended.returncode == 0, extended.stdout + extended.stderr
    assert_same_results(run_dir, reference)
