"""DAgger: an MLP student distilled from the iLQR expert on the states it visits, with the same
numbers on any number of workers and across kill -9; the visit job's states are the ones the
student acted from, and the observe job's observations the ones the task gives at moved states."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
import torch
import yaml

from algorithms.common.interface import TrialShape
from algorithms.dagger import Dagger, DaggerParams, _Labelling
from orchestrator import sweep
from orchestrator.errors import UserError
from orchestrator.motion import ImitateConfig, resolve
from orchestrator.trials import trial_shape
from tests.conftest import ROOT, read_metrics, run_cli
from tests.test_resume import write
from tests.test_tracking_methods import WALK, _same_after_kill_9_on_two_workers_as_on_one, run_job
from workers.contract.kinds import Evaluate, Visit, Visited
from workers.contract.planning import Follow, Followed, Observe, Observed
from workers.contract.policies import num_params
from workers.contract.policies.base import StateSize
from workers.contract.policies.linear import LinearPolicy
from workers.contract.policies.mlp import MlpPolicy
from workers.simulation.tasks import STATE_SPEC, Task, state_size, task_info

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
    errors = [rows[first + 7]["label_error"] for first in range(0, 24, 8)]  # before each training
    assert errors[-1] < 0.1 * errors[0], errors  # what it learnt carries to the states it visits next
    replay = run_cli("replay", str(run_dir), "--trial", "c0-s0", "--seed", "7", "--save", str(tmp_path / "r.rrd"))
    assert replay.returncode == 0 and "1000 steps, return 1000.0" in replay.stdout, replay.stdout + replay.stderr


def test_perturbed_copies_of_each_labelled_state_join_the_dataset_and_the_student_still_balances(tmp_path):
    run_dir = tmp_path / "run"
    sweep = write(tmp_path, {**SWEEP, "params": {**SWEEP["params"], "augment": 4}, "budget": {"iterations": 27}})
    result = run_cli("run", str(sweep), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0, result.stdout + result.stderr
    rows = read_metrics(run_dir)["c0-s0"]
    visits = rows[::9]  # a DAgger iteration is 9 trial iterations: the visit, the expert's 7, the copies'
    assert [row["iteration"] for row in visits] == [1, 10, 19]
    labelled = [b["dataset"] - a["dataset"] for a, b in zip(rows[7::9], rows[8::9])]
    assert all(n > 0 and n % 5 == 0 for n in labelled) and labelled[-1] == 5 * 32, labelled  # each state and 4 copies
    assert visits[-1]["mean_return"] == 1000.0


def test_dagger_gives_the_same_numbers_on_one_worker_and_on_two_killed_and_resumed(tmp_path):
    # the second kill after iteration 8, the expert's last: the copies' observations are pending; the
    # expert's plans weigh the student's actions along them
    sweep = {**SWEEP, "params": {**SWEEP["params"], "augment": 2, "student_cost": 0.1}, "budget": {"iterations": 12}}
    _same_after_kill_9_on_two_workers_as_on_one(tmp_path, {**sweep, "checkpoint": {"every": 1}}, second_kill=8)


def test_an_observe_job_gives_the_observation_the_task_gives_at_the_moved_state():
    pendulum = Task("InvertedPendulum-v5")  # its observation is (qpos, qvel), so a move adds to it
    obs, _ = pendulum.env.reset(seed=3)
    start = np.empty(state_size(pendulum))
    mujoco.mj_getState(pendulum.env.model, pendulum.env.data, start, STATE_SPEC)
    moves = np.array([[0.0, 0.0, 0.0, 0.0], [0.1, -0.05, 0.5, -0.25]])
    [observed] = run_job("InvertedPendulum-v5", LinearPolicy(), Observe(start=start, moves=moves))
    assert isinstance(observed, Observed)
    np.testing.assert_array_equal(observed.obs[0], obs)
    np.testing.assert_allclose(observed.obs[1], obs + moves[1], atol=1e-12)
    walk = resolve(ImitateConfig(**WALK))
    humanoid = Task(walk)
    obs, _ = humanoid.reference.reset(seed=0)
    start = np.empty(state_size(humanoid))
    mujoco.mj_getState(humanoid.env.model, humanoid.env.data, start, STATE_SPEC)
    tangent = 2 * humanoid.info.state.nv + humanoid.info.state.na
    moves = np.zeros((2, tangent))
    moves[1, 2] = 0.1  # the root 10 cm higher
    [observed] = run_job(walk, MlpPolicy(hidden=[4]), Observe(start=start, moves=moves))
    np.testing.assert_array_equal(observed.obs[0], obs)
    np.testing.assert_allclose(observed.obs[1][0], obs[0] + 0.1)  # the root's height comes first
    np.testing.assert_allclose(observed.obs[1][1:], obs[1:], atol=1e-9)  # the rest is relative to the root


def test_a_follow_asked_to_observe_gives_the_observation_at_each_state_it_passed():
    """The student's view of each state of a plan, for student_cost: what an observe job at the
    state gives; unasked, none."""
    walk = resolve(ImitateConfig(**WALK))
    humanoid, policy = Task(walk), MlpPolicy(hidden=[4])
    humanoid.reference.reset(seed=0)
    start = np.empty(state_size(humanoid))
    mujoco.mj_getState(humanoid.env.model, humanoid.env.data, start, STATE_SPEC)
    actions = 0.1 * np.random.default_rng(0).standard_normal((5, humanoid.info.act_dim))
    [plain] = run_job(walk, policy, Follow(start=start, actions=actions))
    [followed] = run_job(walk, policy, Follow(start=start, actions=actions, observe=True))
    assert isinstance(plain, Followed) and isinstance(followed, Followed)
    assert plain.obs.shape == (0, 0) and followed.obs.shape == (6, humanoid.info.obs_dim)
    np.testing.assert_array_equal(followed.states, plain.states)
    zero = np.zeros((1, 2 * humanoid.info.state.nv + humanoid.info.state.na))
    for state, obs in zip(followed.states, followed.obs):
        [observed] = run_job(walk, policy, Observe(start=state, moves=zero))
        np.testing.assert_allclose(observed.obs[0], obs, atol=1e-9)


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


def test_a_copy_s_label_is_what_the_expert_plans_from_the_copy_to_first_order():
    """u_0 + K_0 dx predicts the expert's own label at a moved state: a plan made from the copy
    itself gives nearly the same action (the pendulum near upright is nearly linear), and a feedback
    of the wrong sign or from the wrong state would not."""
    policy = MlpPolicy(hidden=[32, 32])
    shape = TrialShape(4, 1, policy, num_params(policy, 4, 1), 0, None, None, None, 0.04, StateSize(2, 2, 0))
    params = DaggerParams(**{**SWEEP["params"], "states": 4, "augment": 3, "augment_position": 0.01})
    dagger = Dagger(params, shape)

    def answers(requests) -> list:  # a job each: their shared fields differ
        return [result for request in requests for result in run_job("InvertedPendulum-v5", policy, request)]

    while dagger.labelling is None or dagger.labelling.moves is None:  # the visit, then the expert's plans
        dagger.tell(answers(dagger.ask()))
    copies = dagger.labelling
    dagger.tell(answers(dagger.ask()))
    labels = dagger.data_labels
    planned, predicted = labels[:4], labels[4:].reshape(4, 3, 1)

    task = Task("InvertedPendulum-v5")
    moved = np.empty((4 * 3, state_size(task)))
    for i, (start, dx) in enumerate((s, dx) for s, moves in zip(copies.starts, copies.moves) for dx in moves):
        task.move_to(start, dx)
        mujoco.mj_getState(task.env.model, task.env.data, moved[i], STATE_SPEC)
    expert = Dagger(params.model_copy(update={"augment": 0}), shape)
    expert.labelling = _Labelling(starts=moved, obs=np.zeros((len(moved), 4)))
    while expert.labelling is not None:
        expert.tell(answers(expert.ask()))
    replanned = expert.data_labels.reshape(4, 3, 1)
    step = np.abs(predicted - planned[:, None]).max()
    assert step > 0.05, step  # the copies' labels move
    assert np.abs(replanned - predicted).max() < 0.1 * step, (replanned - predicted, step)


def test_a_copy_s_label_is_clipped_to_the_task_s_action_bounds_as_the_expert_s_workers_clip():
    """Copies far from their state ask the feedback for more than the pendulum's motor gives (+-3):
    unclipped, those labels would teach the student actions no rollout can apply."""
    policy = MlpPolicy(hidden=[32, 32])
    params = DaggerParams(**{**SWEEP["params"], "states": 4, "augment": 8, "augment_velocity": 3.0})

    def labels(bounds: dict) -> np.ndarray:
        shape = TrialShape(4, 1, policy, num_params(policy, 4, 1), 0, None, None, None, 0.04, StateSize(2, 2, 0))
        dagger = Dagger(params, dataclasses.replace(shape, **bounds))
        while not len(dagger.data_labels):
            requests = dagger.ask()
            dagger.tell([result for request in requests for result in run_job("InvertedPendulum-v5", policy, request)])
        return dagger.data_labels

    unbounded = labels({})
    assert np.abs(unbounded).max() > 3, unbounded
    bounded = labels({"act_low": np.array([-3.0]), "act_high": np.array([3.0])})
    assert np.array_equal(bounded, np.clip(unbounded, -3, 3)), (bounded, unbounded)


def test_the_expert_labels_a_character_moved_over_the_floor_as_where_it_was_unless_drift_costs(tmp_path):
    """The student sees the character from its own root (DeepMimic's observation), so it cannot tell a
    character moved over the floor from where it was: with `drift_cost` 0 (the default) the expert
    labels both alike, as the physics treats them; with a cost on the drift it steers back to the
    clip's root, a label the student could not learn."""
    walk = {
        **SWEEP,
        "task": {"imitate": "walk", "reference_init": True},
        "policy": {"type": "mlp", "hidden": [8]},
        "params": {"horizon": 0.1, "expert_iterations": 1},
    }

    def labels(params: dict) -> np.ndarray:  # the expert's at a start and at the start moved by (0.3, -0.2) m
        [trial] = sweep.load(write(tmp_path, {**walk, "params": {**walk["params"], **params}})).trials
        shape, task = trial_shape(trial), Task(trial.task)
        task.env.reset(seed=3)
        starts = np.empty((2, state_size(task)))
        mujoco.mj_getState(task.env.model, task.env.data, starts[0], STATE_SPEC)
        dx = np.zeros(2 * shape.state.nv + shape.state.na)
        dx[:2] = 0.3, -0.2
        task.move_to(starts[0], dx)
        mujoco.mj_getState(task.env.model, task.env.data, starts[1], STATE_SPEC)
        expert = Dagger(trial.params, shape)
        expert.labelling = _Labelling(starts=starts, obs=np.zeros((2, task.info.obs_dim)))
        while expert.labelling is not None:
            requests = expert.ask()
            expert.tell([result for request in requests for result in run_job(trial.task, trial.policy, request)])
        return expert.data_labels

    free = labels({})
    assert np.abs(free[1] - free[0]).max() < 1e-6, free
    steered = labels({"drift_cost": 1.0})  # as position_cost
    assert np.abs(steered[1] - steered[0]).max() > 5e-3, steered


def test_student_cost_pulls_the_expert_s_plans_toward_the_student_s_actions_the_more_it_costs():
    """Guided policy search's agreement term: a cost on each planned action's distance from what the
    student would do at that step's state. Of near-optimal plans the expert then labels one nearer the
    student, one it can follow; at 0 the plans are the expert's alone. This student acts 0.5
    everywhere."""
    policy = MlpPolicy(hidden=[32, 32])
    shape = TrialShape(4, 1, policy, num_params(policy, 4, 1), 0, None, None, None, 0.04, StateSize(2, 2, 0))
    task = Task("InvertedPendulum-v5")
    starts = np.empty((4, state_size(task)))
    for seed, start in enumerate(starts):
        task.env.reset(seed=seed)
        mujoco.mj_getState(task.env.model, task.env.data, start, STATE_SPEC)

    def plans(cost: float) -> np.ndarray:
        expert = Dagger(DaggerParams(**{**SWEEP["params"], "student_cost": cost}), shape)
        last = expert.student[-1]
        assert isinstance(last, torch.nn.Linear)
        with torch.no_grad():
            last.weight.zero_()
            last.bias.fill_(0.5)
        expert.labelling = job = _Labelling(starts=starts, obs=np.zeros((4, 4)))
        while expert.labelling is not None:
            requests = expert.ask()
            expert.tell([result for request in requests for result in run_job("InvertedPendulum-v5", policy, request)])
        assert job.actions is not None and np.array_equal(expert.data_labels, job.actions[:, 0])
        return job.actions

    distances = [float(np.abs(plans(cost) - 0.5).mean()) for cost in (0.0, 0.1, 10.0)]
    assert distances[0] > distances[1] > distances[2], distances
    assert distances[2] < 0.6 * distances[0], distances


def test_a_checkpoint_from_before_student_cost_resumes_mid_labelling_with_the_same_labels():
    """Such a checkpoint's labelling has no student actions; student_cost was then 0, so they do not
    count, and the run goes on as it would have."""
    policy = MlpPolicy(hidden=[32, 32])
    shape = TrialShape(4, 1, policy, num_params(policy, 4, 1), 0, None, None, None, 0.04, StateSize(2, 2, 0))
    params = DaggerParams(**{**SWEEP["params"], "states": 4})

    def labelled(dagger: Dagger) -> np.ndarray:
        while not len(dagger.data_labels):
            requests = dagger.ask()
            dagger.tell([result for request in requests for result in run_job("InvertedPendulum-v5", policy, request)])
        return dagger.data_labels

    dagger = Dagger(params, shape)
    while dagger.labelling is None or dagger.labelling.actions is None:  # the visit, the zero plans
        dagger.tell([result for request in dagger.ask() for result in run_job("InvertedPendulum-v5", policy, request)])
    old = dagger.state_dict()
    del old["labelling"]["student"]
    resumed = Dagger(params, shape)
    resumed.load_state_dict(old)
    assert np.array_equal(labelled(resumed), labelled(dagger))


def _trained(folder, hidden: list[int], obs_clip: float, obs_dim: int = 4, act_dim: int = 1) -> dict[str, np.ndarray]:
    """A trial folder holding a best policy of these layers (on the pendulum), as a trained one would."""
    rng = np.random.default_rng(3)
    sizes = [obs_dim, *hidden, act_dim]
    arrays: dict[str, np.ndarray] = {}
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        arrays[f"weights{i}"], arrays[f"bias{i}"] = rng.normal(0, 0.3, (fan_out, fan_in)), rng.normal(0, 0.1, fan_out)
    normalizer = {"obs_mean": rng.normal(0, 0.1, obs_dim), "obs_std": rng.uniform(0.5, 2, obs_dim)}
    arrays |= {**normalizer, "obs_clip": np.float64(obs_clip)}
    folder.mkdir(parents=True)
    np.savez(folder / "best_policy.npz", **arrays)
    return arrays


def test_a_student_from_policy_init_starts_as_that_policy_and_keeps_its_normalizer(tmp_path):
    init = _trained(tmp_path / "ppo" / "trials" / "c0-s0", [32, 32], obs_clip=5.0)
    run_dir = tmp_path / "run"
    policy = {**SWEEP["policy"], "init": "ppo/trials/c0-s0"}  # relative to the sweep file
    sweep = write(tmp_path, {**SWEEP, "policy": policy, "budget": {"iterations": 8}, "checkpoint": {"every": 4}})
    result = run_cli("run", str(sweep), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0, result.stdout + result.stderr
    trial = run_dir / "trials" / "c0-s0"
    with np.load(trial / "best_policy.npz") as best:  # the one visit's student: the policy it started as
        for name, array in init.items():
            np.testing.assert_array_equal(best[name], array, err_msg=name)
    with np.load(trial / "latest_policy.npz") as latest:  # trained on its labels, with the same normalizer
        for name in ("obs_mean", "obs_std", "obs_clip"):
            np.testing.assert_array_equal(latest[name], init[name], err_msg=name)
        assert not np.allclose(latest["weights2"], init["weights2"])
    np.savez(tmp_path / "ppo" / "trials" / "c0-s0" / "best_policy.npz", **{**init, "bias2": init["bias2"] + 1})
    resumed = run_cli("resume", str(run_dir), "-o", "budget.iterations=16")
    assert resumed.returncode == 2 and "policy.init files of trial c0-s0 changed" in resumed.stdout, resumed.stdout


def test_a_policy_init_that_does_not_fit_exits_2_naming_it(tmp_path):
    _trained(tmp_path / "small", [16, 16], obs_clip=0.0)
    small = {"type": "mlp", "hidden": [16, 16], "init": "small"}
    config = {**SWEEP, "algorithm": "cma_es", "params": {}, "policy": small}
    result = run_cli("run", str(write(tmp_path, config)), "--in-process", "--run-dir", str(tmp_path / "x"))
    out = " ".join(result.stdout.split())
    assert result.returncode == 2 and "policy.init: cma_es does not start from a given policy" in out, out
    assert not (tmp_path / "x").exists()
    for policy, expected in (
        ({**small, "hidden": [32, 32]}, "policy.hidden must be the layers"),
        ({**small, "init": "none"}, "is not a trial's folder"),
    ):  # the same UserError, which the command line says with exit 2
        with pytest.raises(UserError, match=f"policy.init: .*{expected}"):
            sweep.load(write(tmp_path, {**SWEEP, "policy": policy}))
    walk = ROOT / "experiments" / "walk-dagger-ppo.yaml"  # it names a PPO trial of walk's own
    info = task_info(resolve(ImitateConfig(imitate="walk")))
    ppo = _trained(tmp_path / "walk-ppo", [256, 256], 10.0, info.obs_dim, info.act_dim)
    [trial] = sweep.load(walk, [f"policy.init={tmp_path / 'walk-ppo'}"]).trials
    assert trial.initial is not None and trial.initial.obs_clip == 10.0
    assert "init" not in trial.policy.model_dump_json()  # the coordinator read it: jobs carry no path
    np.testing.assert_array_equal(trial.initial.obs_std, ppo["obs_std"])


def test_a_visit_with_obs_clip_acts_on_clipped_observations_as_evaluate_does():
    spec, seeds = MlpPolicy(hidden=[8]), np.array([1, 2])
    params = np.random.default_rng(0).normal(0, 1, num_params(spec, 4, 1))
    normalizer = {"obs_mean": np.zeros(4), "obs_std": np.full(4, 0.01)}  # observations far past a clip of 1
    returns = []
    for clip in (0.0, 1.0):
        [visited] = run_job(
            "InvertedPendulum-v5", spec, Visit(params=params, seeds=seeds, every=1, obs_clip=clip, **normalizer)
        )
        [evaluated] = run_job(
            "InvertedPendulum-v5", spec, Evaluate(params=params, seeds=seeds, obs_clip=clip, **normalizer)
        )
        np.testing.assert_array_equal(visited.episodes.returns, evaluated.returns)
        returns.append(visited.episodes.returns)
    assert not np.array_equal(*returns)
