"""DAgger: an MLP student distilled from the iLQR expert on the states it visits, with the same
numbers on any number of workers and across kill -9; the visit job's states are the ones the
student acted from."""

from __future__ import annotations

import mujoco
import numpy as np
import yaml

from tests.conftest import ROOT, read_metrics, run_cli
from tests.test_resume import write
from tests.test_tracking_methods import _same_after_kill_9_on_two_workers_as_on_one, run_job
from workers.contract.kinds import Visit, Visited
from workers.contract.policies.linear import LinearPolicy
from workers.simulation.collect import STATE_SPEC, state_size
from workers.simulation.tasks import Task

SWEEP = yaml.safe_load((ROOT / "experiments" / "pendulum-dagger.yaml").read_text())


def test_the_student_learns_from_the_expert_s_labels_to_balance_the_pendulum_for_the_whole_episode(tmp_path):
    run_dir = tmp_path / "run"
    sweep = write(tmp_path, {**SWEEP, "budget": {"iterations": 24}})  # three DAgger iterations
    result = run_cli("run", str(sweep), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0, result.stdout + result.stderr
    rows = read_metrics(run_dir)["c0-s0"]
    visits = rows[::8]
    assert [row["iteration"] for row in visits] == [1, 9, 17]
    assert visits[0]["mean_return"] < 100 and visits[-1]["mean_return"] == 1000.0  # 4 episodes of 1,000 steps
    datasets = [row["dataset"] for row in visits] + [rows[-1]["dataset"]]
    assert datasets[0] == 0 and all(b > a for a, b in zip(datasets[1:], datasets[2:])), datasets
    for first in range(0, 24, 8):  # within a labelling, the expert's plans only improve
        costs = [row["label_cost"] for row in rows[first + 1 : first + 8]]
        assert all(b <= a + 1e-12 for a, b in zip(costs, costs[1:])) and costs[-1] < costs[0], costs
        assert rows[first + 7]["train_loss"] is not None
    replay = run_cli("replay", str(run_dir), "--trial", "c0-s0", "--seed", "7", "--save", str(tmp_path / "r.rrd"))
    assert replay.returncode == 0 and "1000 steps, return 1000.0" in replay.stdout, replay.stdout + replay.stderr


def test_dagger_gives_the_same_numbers_on_one_worker_and_on_two_killed_and_resumed(tmp_path):
    _same_after_kill_9_on_two_workers_as_on_one(
        tmp_path, {**SWEEP, "budget": {"iterations": 12}, "checkpoint": {"every": 1}}
    )


def test_a_visit_keeps_every_kth_state_the_policy_acted_from_with_its_observation():
    task, every = Task("InvertedPendulum-v5"), 4
    spec = LinearPolicy()
    params = np.r_[np.array([0.0, 0.0, 0.5, 0.0]), 0.0]  # pushes the pole over: short episodes
    seeds = np.array([3, 5])
    [visited] = run_job(
        "InvertedPendulum-v5",
        spec,
        Visit(params=params, obs_mean=np.zeros(4), obs_std=np.ones(4), seeds=seeds, every=every),
    )
    assert isinstance(visited, Visited)
    lengths = visited.episodes.lengths
    assert len(visited.states) == sum(-(-int(n) // every) for n in lengths)  # steps 0, k, 2k, ... before the end
    model, data = task.env.model, task.env.data
    for i, seed in zip((0, -(-int(lengths[0]) // every)), seeds):  # each episode's first kept state: its reset
        obs, _ = task.env.reset(seed=int(seed))
        reset = np.empty(state_size(task))
        mujoco.mj_getState(model, data, reset, STATE_SPEC)
        np.testing.assert_array_equal(visited.states[i], reset)
        np.testing.assert_array_equal(visited.obs[i], obs)


def test_bad_dagger_params_exit_2_naming_the_key(tmp_path):
    for params, expected in (
        ({"horizon": 0}, "params.horizon"),
        ({"expert_iterations": 0}, "params.expert_iterations"),
    ):
        result = run_cli(
            "run", str(write(tmp_path, {**SWEEP, "params": params})), "--in-process", "--run-dir", str(tmp_path / "x")
        )
        assert result.returncode == 2 and expected in result.stdout, result.stdout
        assert not (tmp_path / "x").exists()
    result = run_cli("run", str(write(tmp_path, {**SWEEP, "policy": {"type": "linear"}})), "--in-process")
    assert result.returncode == 2 and "dagger takes mlp policies, not linear" in " ".join(result.stdout.split())
