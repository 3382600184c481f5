"""PPO through the same sweeps, workers and run directories as CMA-ES."""

from __future__ import annotations

import numpy as np
import yaml
import zenoh

from orchestrator import sweep
from orchestrator.coordinator import free_loopback_endpoint
from orchestrator.loop import RunLoop
from orchestrator.rundir import RunDir
from orchestrator.scheduler import Scheduler
from orchestrator.sweep_schema import CheckpointSpec
from orchestrator.trials import Trial
from tests.conftest import pose_as_worker, read_metrics, read_summary, run_cli
from tests.test_collect import collect_job
from workers.contract import keys, wire
from workers.simulation.handlers import JobRunner

PPO_SWEEP = {
    "name": "ppo",
    "algorithm": "ppo",
    "task": "InvertedPendulum-v5",
    "policy": {"type": "mlp", "hidden": [32, 32]},
    "seeds": [0],
    "budget": {"env_steps": 30_000},
}


def write(tmp_path, **changes):
    path = tmp_path / "ppo.yaml"
    path.write_text(yaml.safe_dump({**PPO_SWEEP, **changes}))
    return path


def test_ppo_learns_to_balance_the_pendulum(tmp_path):
    # CleanRL-style PPO solves InvertedPendulum (1000 per episode) within ~25k steps on these seeds.
    path = write(tmp_path, seeds=[0, 1])
    result = run_cli("run", str(path), "--workers", "2", "--run-dir", str(tmp_path / "run"))
    assert result.returncode == 0, result.stdout + result.stderr
    metrics = read_metrics(tmp_path / "run", drop_clock=False)
    for rows in metrics.values():
        assert rows[0]["mean_return"] < 50
        assert max(r["mean_return"] or 0 for r in rows[-5:]) >= 500, [r["mean_return"] for r in rows]
        assert rows[-1]["env_steps"] == 15 * 2048
        assert {
            "policy_loss",
            "value_loss",
            "entropy_loss",
            "approx_kl",
            "clip_fraction",
            "explained_variance",
            "mean_length",
            "update_fps",
        } <= set(rows[-1])
    for row in read_summary(tmp_path / "run"):
        assert row["status"] == "finished" and row["best_return"] >= 500
        policy = np.load(tmp_path / "run" / "trials" / row["id"] / "best_policy.npz", allow_pickle=False)
        assert policy["weights0"].shape == (32, 4) and policy["weights2"].shape == (1, 32)


def test_a_forged_trajectory_reply_is_rejected_and_nothing_is_learned(tmp_path):
    """A peer posing as a worker returns trajectories whose episode ends do not add up."""
    good = JobRunner("here").run(collect_job("x", [0], 64, task="InvertedPendulum-v5"))
    [slot] = good.results
    lying = slot.model_copy(update={"final_steps": slot.final_steps[:0], "final_obs": slot.final_obs[:0]})
    forged = wire.encode(good.model_copy(update={"results": (lying,)}))
    endpoint = free_loopback_endpoint()
    coordinator = zenoh.open(keys.config("peer", listen=[endpoint]))
    impostor = zenoh.open(keys.config("client", connect=[endpoint]))

    def answer(query: zenoh.Query) -> None:
        query.reply(query.key_expr, forged)

    queryable, token = pose_as_worker(impostor, "impostor", answer)
    path = write(tmp_path, budget={"iterations": 2}, params={"frames_per_batch": 128, "num_envs": 2})
    trial = Trial(sweep.load(path).trials[0], 0)
    rundir = RunDir.create(tmp_path / "run", {})
    try:
        RunLoop([trial]).run(Scheduler(coordinator, max_attempts=2), rundir, CheckpointSpec())
    finally:
        rundir.close()
        token.undeclare()
        queryable.undeclare()
        impostor.close()
        coordinator.close()
    [row] = read_summary(tmp_path / "run")
    assert row["status"] == "failed" and "rejected reply" in row["reason"] and "final_steps" in row["reason"]
    assert row["iterations"] == 0 and trial.algorithm.iteration == 0
    assert (tmp_path / "run" / "trials" / row["id"] / "metrics.jsonl").read_text() == ""


def test_evaluation_iterations_mix_kinds_report_eval_return_and_change_nothing_else(tmp_path):
    base = {"budget": {"iterations": 3}, "params": {"frames_per_batch": 256, "num_envs": 2, "epochs": 2}}
    evaluated = {**base, "params": {**base["params"], "eval_every": 2, "eval_episodes": 3}}
    runs = {
        "plain": (["--in-process"], base),
        "eval-1": (["--workers", "1"], evaluated),
        "eval-2": (["--workers", "2"], evaluated),
    }
    for name, (flags, changes) in runs.items():
        path = write(tmp_path, **changes)
        result = run_cli("run", str(path), *flags, "--run-dir", str(tmp_path / name))
        assert result.returncode == 0, result.stdout + result.stderr
    drop = ("update_fps",)
    rows = {
        name: [{k: v for k, v in r.items() if k not in drop} for r in read_metrics(tmp_path / name)["c0-s0"]]
        for name in runs
    }
    assert rows["eval-1"] == rows["eval-2"]  # mixed iterations, the same with 1 and 2 workers
    assert [r["eval_return"] is not None for r in rows["eval-1"]] == [False, True, False]
    assert rows["eval-1"][1]["eval_return"] > 0
    assert [r["eval_return"] for r in rows["plain"]] == [None] * 3
    # Evaluation episodes are extra: the learning itself is the same with and without them.
    assert [{**r, "eval_return": None} for r in rows["eval-1"]] == rows["plain"]
