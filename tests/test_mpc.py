"""mpc: receding-horizon planners tracking a clip or on a gymnasium task, each control step's samples
or linearizations jobs for the workers; the executed actions an open-loop policy that replays, and
a feedback policy's a_hat."""

from __future__ import annotations

import numpy as np
import pytest

from algorithms.common.interface import TrialShape
from algorithms.mpc import IlqrMpc, Mpc, MpcParams, _Plan
from orchestrator import sweep
from orchestrator.motion import ImitateConfig, resolve
from tests.conftest import ROOT, read_metrics, run_cli
from tests.test_resume import write
from tests.test_tracking_methods import WALK, _same_after_kill_9_on_two_workers_as_on_one, feedback, run_job
from workers.contract.kinds import WIDTH
from workers.contract.motion import TRACKING_COLUMNS
from workers.contract.planning import Simulate, Simulated
from workers.contract.policies.base import StateSize
from workers.contract.policies.feedback import FeedbackPolicy
from workers.contract.policies.open_loop import OpenLoopPolicy

PENDULUM = "InvertedPendulum-v5"
MPC = {
    "name": "mpc",
    "algorithm": "mpc",
    "task": WALK,
    "policy": {"type": "open_loop", "steps": 12},
    "seeds": [0],
    "budget": {"iterations": 100},
    "params": {"horizon": 0.2, "samples": 6, "elites": 3},  # 6 control steps
    "checkpoint": {"every": 3},
}


@pytest.mark.parametrize(
    "planner, task",
    [(p, WALK) for p in ("predictive_sampling", "mppi", "cem", "ilqr")] + [("predictive_sampling", PENDULUM)],
)
def test_every_planner_gives_the_same_numbers_on_one_worker_and_on_two_killed_and_resumed(tmp_path, planner, task):
    config = {**MPC, "task": task, "params": {**MPC["params"], "planner": planner}}
    _same_after_kill_9_on_two_workers_as_on_one(tmp_path, config)
    rows = read_metrics(tmp_path / "one")["c0-s0"]
    if planner == "ilqr":  # the zero plan's rollout, then a linearization and a line search a step
        assert [row["steps_done"] for row in rows] == [0, *(k + j for k in range(12) for j in (0, 1))]
    else:  # a control step an iteration
        assert [row["steps_done"] for row in rows] == list(range(1, 13))


def test_the_ilqr_planner_tracks_walk_closely_never_takes_a_worse_plan_and_replays_to_its_errors(tmp_path):
    """A second of walk (30 steps) on a 0.2 s horizon: each line search's plan costs no more than
    the plan it started from, no step fails, the end effectors stay within 5 cm on average, and
    the executed actions replayed from the clip's start give the logged tracking rows bit for bit."""
    config = {**MPC, "policy": {"type": "open_loop", "steps": 30}, "params": {"planner": "ilqr", "horizon": 0.2}}
    run_dir = tmp_path / "run"
    result = run_cli("run", str(write(tmp_path, config)), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0 and "the sequence is complete" in result.stdout, result.stdout + result.stderr
    rows = read_metrics(run_dir)["c0-s0"]
    for linearized, searched in zip(rows[1::2], rows[2::2]):
        assert searched["steps_done"] == linearized["steps_done"] + 1
        assert searched["plan_cost"] <= linearized["plan_cost"] + 1e-9 * abs(linearized["plan_cost"])
    with np.load(run_dir / "trials" / "c0-s0" / "best_policy.npz") as saved:
        offsets, tracking = saved["offsets"], saved["tracking"]
    assert tracking[:, -1].max() == 0.0
    assert tracking[:, TRACKING_COLUMNS.index("end_effector_error")].mean() < 0.05
    [replayed] = run_job(
        resolve(ImitateConfig(**WALK)),
        OpenLoopPolicy(steps=30),
        Simulate(start=np.zeros(0), offsets=offsets, sigma=0.0, noise_seed=0),
    )
    assert isinstance(replayed, Simulated) and not replayed.ended
    np.testing.assert_array_equal(replayed.tracking, tracking)


def test_mpc_walks_past_where_pd_control_alone_falls_and_its_actions_replay_to_the_logged_errors(tmp_path):
    """Zero offsets (PD towards the reference alone) fall at step 31 of walk; mpc runs 45 steps on
    16 samples of 0.34 s (10 steps). Replayed from the clip's start in one window, the executed
    actions give the tracking rows logged step by step, bit for bit, and a feedback policy takes
    them as a_hat."""
    config = {**MPC, "policy": {"type": "open_loop", "steps": 45}, "params": {"horizon": 0.34, "samples": 16}}
    run_dir = tmp_path / "run"
    result = run_cli("run", str(write(tmp_path, config)), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0 and "the sequence is complete" in result.stdout, result.stdout + result.stderr
    trial = run_dir / "trials" / "c0-s0"
    with np.load(trial / "best_policy.npz") as saved:
        offsets, tracking, fell = saved["offsets"], saved["tracking"], bool(saved["fell"])
    assert offsets.shape == (45, 28) and tracking.shape == (45, WIDTH) and not fell
    assert tracking[:, -1].max() == 0.0  # no step failed ProtoMotions' rule
    rows = read_metrics(run_dir)["c0-s0"]
    root = TRACKING_COLUMNS.index("root_error")
    np.testing.assert_array_equal([row["root_error"] for row in rows], tracking[:, root])
    task = resolve(ImitateConfig(**WALK))
    replay, zero = (Simulate(start=np.zeros(0), offsets=o, sigma=0.0, noise_seed=0) for o in (offsets, 0 * offsets))
    [replayed, pd_alone] = run_job(task, OpenLoopPolicy(steps=45), replay, zero)
    assert isinstance(replayed, Simulated) and isinstance(pd_alone, Simulated)
    assert not replayed.ended and pd_alone.ended and len(pd_alone.actions) == 31
    np.testing.assert_array_equal(replayed.tracking, tracking)
    assert replayed.reward == pytest.approx(rows[-1]["best_return"], rel=1e-12)
    shown = run_cli("replay", str(run_dir), "--trial", "c0-s0", "--save", str(tmp_path / "replay.rrd"))
    assert shown.returncode == 0, shown.stdout + shown.stderr
    assert f"45 steps, return {rows[-1]['best_return']:.1f}" in shown.stdout, shown.stdout
    shipped = ROOT / "experiments" / "walk-mpc-feedback.yaml"
    for path, overrides in ((write(tmp_path, feedback(trial)), []), (shipped, [f"policy.a_hat={trial}"])):
        [spec] = [t.policy for t in sweep.load(path, overrides).trials]
        assert isinstance(spec, FeedbackPolicy)
        np.testing.assert_array_equal(np.array(spec.offsets), offsets)


def test_mpc_on_a_gymnasium_task_balances_the_pendulum_and_replays_from_the_trials_seed(tmp_path):
    """InvertedPendulum-v5 from seed 1's reset: the ilqr planner (1 s horizon) drives the state to
    the upright at rest, the whole sequence without a fall; `choreograph replay --seed 1` plays the
    executed actions to the logged return, and windows from the task's reset start where their seed
    says (so every sample of a step starts from the same state)."""
    config = {
        **MPC,
        "task": PENDULUM,
        "seeds": [1],
        "policy": {"type": "open_loop", "steps": 60},
        "budget": {"iterations": 200},
        "params": {"planner": "ilqr", "horizon": 1.0, "velocity_cost": 0.1},
    }
    run_dir = tmp_path / "run"
    result = run_cli("run", str(write(tmp_path, config)), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0 and "the sequence is complete" in result.stdout, result.stdout + result.stderr
    rows = read_metrics(run_dir)["c0-s1"]
    assert rows[-1]["best_return"] == 60.0 and "root_error" not in rows[-1]  # no tracking keys on this task
    shown = run_cli("replay", str(run_dir), "--trial", "c0-s1", "--seed", "1", "--save", str(tmp_path / "r.rrd"))
    assert shown.returncode == 0 and "60 steps, return 60.0" in shown.stdout, shown.stdout + shown.stderr
    window = {"start": np.zeros(0), "offsets": np.zeros((1, 1)), "sigma": 0.0, "noise_seed": 0}
    ends = [run_job(PENDULUM, OpenLoopPolicy(steps=1), Simulate(**window, seed=s))[0].end for s in (1, 1, 2)]
    np.testing.assert_array_equal(ends[0], ends[1])
    assert not np.array_equal(ends[0], ends[2])


def test_a_sampling_planner_on_a_gymnasium_task_costs_a_sample_its_negative_reward_and_each_step_it_lost():
    shape = TrialShape(4, 1, OpenLoopPolicy(steps=4), 4, 0, None, None, None, frame_dt=0.04, state=StateSize(2, 2, 0))
    mpc = Mpc(MpcParams(horizon=0.08, samples=2, fall_cost=5.0), shape)
    [_, first, _] = mpc.ask()

    def window(steps: int, reward: float, ended: bool) -> Simulated:
        return Simulated(
            actions=np.zeros((steps, 1)),
            cost=0.0,
            reward=reward,
            tracking=np.zeros((0, WIDTH)),
            ended=ended,
            end=np.ones(5),
        )

    assert mpc._cost(first, window(3, 3.0, False)) == -3.0
    assert mpc._cost(first, window(1, 1.0, True)) == -1.0 + 2 * 5.0


def _planned(planner: str, costs: list[float], **params) -> np.ndarray:
    """The plan `planner` makes of samples whose actions are all equal to their cost."""
    shape = TrialShape(
        225, 2, OpenLoopPolicy(steps=4), 8, 0, None, None, None, frame_dt=0.5, state=StateSize(1, 1, 0), tracked=True
    )
    mpc = Mpc(MpcParams(planner=planner, horizon=1.0, samples=len(costs), root_cost=0.0, **params), shape)
    mpc.ask()

    def window(cost: float) -> Simulated:
        rows = np.full((3, 2), cost)
        return Simulated(
            actions=rows, cost=cost, reward=0.0, tracking=np.zeros((3, WIDTH)), ended=False, end=np.ones(4)
        )

    executed = Simulated(
        actions=np.zeros((1, 2)), cost=0.0, reward=1.0, tracking=np.zeros((1, WIDTH)), ended=False, end=np.ones(4)
    )
    mpc.tell([executed, *map(window, costs)])
    return mpc.plan


def test_the_planners_make_the_next_plan_of_the_best_a_weighted_mean_and_the_elites():
    costs = [0.5, 0.2, 0.3, 0.9]
    np.testing.assert_array_equal(_planned("predictive_sampling", costs)[:2], np.full((2, 2), 0.2))
    np.testing.assert_array_equal(_planned("predictive_sampling", costs)[2], np.zeros(2))  # the shifted end
    np.testing.assert_allclose(_planned("cem", costs, elites=2)[:2], np.full((2, 2), 0.25), rtol=1e-12)
    weights = np.exp(-(np.array(costs) - 0.2) / 0.5)
    mppi = float(weights @ np.array(costs) / weights.sum())
    np.testing.assert_allclose(_planned("mppi", costs, temperature=0.5)[:2], np.full((2, 2), mppi), rtol=1e-12)
    np.testing.assert_allclose(_planned("mppi", costs, temperature=1e-6)[:2], np.full((2, 2), 0.2), rtol=1e-9)


def test_the_horizon_is_in_seconds_whatever_the_control_rate():
    for frame_dt, steps in ((1 / 30, 15), (1 / 60, 30), (0.2, 2), (2.0, 1)):
        shape = TrialShape(
            225, 2, OpenLoopPolicy(steps=4), 8, 0, None, None, None, frame_dt=frame_dt, state=StateSize(1, 1, 0)
        )
        [executed, first, *_] = Mpc(MpcParams(horizon=0.5), shape).ask()
        assert len(executed.offsets) == 1 and len(first.offsets) == steps + 1  # the step under way, then the horizon


def test_the_first_step_of_a_sample_is_the_action_under_way():
    request = Simulate(start=np.zeros(0), offsets=np.ones((4, 3)), sigma=0.5, noise_seed=7, fixed=1)
    drawn = request.sample()
    np.testing.assert_array_equal(drawn[0], np.ones(3))
    free = Simulate(start=np.zeros(0), offsets=np.ones((4, 3)), sigma=0.5, noise_seed=7).sample()
    np.testing.assert_array_equal(drawn[1:], free[1:])  # the same noise after it: samcon's unchanged


def test_knotted_noise_is_linear_between_knots_spread_over_the_steps_after_the_fixed_ones():
    offsets = np.zeros((8, 2))
    drawn = Simulate(start=np.zeros(0), offsets=offsets, sigma=1.0, noise_seed=3, fixed=1, knots=3).sample()
    knots = np.random.default_rng(3).standard_normal((3, 2))
    np.testing.assert_array_equal(drawn[0], np.zeros(2))
    # 7 free steps over knots at 0, 1, 2: steps 1, 4 and 7 are the knots, the others a third of the way
    np.testing.assert_allclose(drawn[[1, 4, 7]], knots, rtol=1e-12)
    np.testing.assert_allclose(drawn[2], knots[0] + (knots[1] - knots[0]) / 3, rtol=1e-12)
    np.testing.assert_allclose(drawn[6], knots[1] + 2 * (knots[2] - knots[1]) / 3, rtol=1e-12)


def test_bad_mpc_params_exit_2_naming_the_key(tmp_path):
    cases = {
        "planner": ({"planner": "ilqg"}, "params.planner"),
        "horizon": ({"horizon": 0}, "params.horizon"),
        "elites": ({"planner": "cem", "samples": 4, "elites": 5}, "elites (5) must not exceed samples (4)"),
        "sigma": ({"sigma": -1.0}, "params.sigma"),
        "knots": ({"knots": 1}, "knots: 0 (noise at each step) or at least 2"),
    }
    for name, (params, expected) in cases.items():
        config = {**MPC, "params": params}
        result = run_cli("run", str(write(tmp_path, config)), "--in-process", "--run-dir", str(tmp_path / name))
        assert result.returncode == 2 and expected in result.stdout, (name, result.stdout)
        assert "Traceback" not in result.stdout + result.stderr and not (tmp_path / name).exists()
    for config, expected in (
        ({**MPC, "policy": {"type": "linear"}}, "mpc takes open_loop policies, not linear"),
        ({**MPC, "algorithm": "samcon", "params": {}, "task": "Hopper-v5"}, "task: samcon needs a tracking task"),
    ):
        result = run_cli("run", str(write(tmp_path, config)), "--in-process", "--run-dir", str(tmp_path / "x"))
        assert result.returncode == 2 and expected in " ".join(result.stdout.split()), result.stdout


def test_the_ilqr_planner_weighs_a_tracked_roots_translation_by_root_position_cost():
    """A plan off its target by 0.1 m in the root's translation alone costs root_position_cost on
    a tracking task (a free joint and a hinge), one off by 0.1 rad in the root's rotation
    position_cost; on another task the translation is a position like the others."""

    def cost(tracked: bool, coordinate: int) -> float:
        shape = TrialShape(
            10,
            1,
            OpenLoopPolicy(steps=4),
            4,
            0,
            None,
            None,
            None,
            frame_dt=0.5,
            state=StateSize(8, 7, 0),
            tracked=tracked,
        )
        mpc = IlqrMpc(MpcParams(planner="ilqr", horizon=1.0, root_position_cost=10.0, position_cost=2.0), shape)
        residuals = np.zeros((4, 14))
        residuals[:, coordinate] = 0.1
        return mpc._cost(_Plan(np.zeros((4, 1)), np.zeros((4, 15)), residuals, np.zeros((3, 1))))

    np.testing.assert_allclose(cost(True, 0), 0.5 * 10.0 * 0.01 * 3, rtol=1e-12)  # 2 running steps and the last state
    np.testing.assert_allclose(cost(True, 3), 0.5 * 2.0 * 0.01 * 3, rtol=1e-12)
    np.testing.assert_allclose(cost(False, 0), cost(True, 3), rtol=1e-12)
