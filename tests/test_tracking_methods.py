"""The three ways to track a clip: samcon's open-loop reconstruction, a feedback policy around it
(CMA-ES and ARS), and PPO; the ghost and the tracking errors on the dashboard."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from algorithms.common.interface import TrialShape
from algorithms.common.lq import ROOT_DRIFT
from algorithms.samcon import Samcon, SamconParams
from orchestrator import sweep
from orchestrator.errors import UserError
from orchestrator.motion import ImitateConfig, clip_file, resolve
from tests.conftest import ROOT, read_metrics, run_cli
from tests.test_dashboard import Recording
from tests.test_resume import assert_same_results, checkpoint_written, killed_and_resumed, metrics_rows, write
from workers.contract import wire
from workers.contract.kinds import WIDTH, Record, Recorded
from workers.contract.motion import REWARD_TERMS, TRACKING_ERRORS
from workers.contract.planning import Simulate, Simulated
from workers.contract.policies.base import StateSize
from workers.contract.policies.feedback import FeedbackPolicy, a_hat_row
from workers.contract.policies.open_loop import OpenLoopPolicy
from workers.contract.policies.time_varying import TimeVaryingPolicy
from workers.simulation.handlers import JobRunner
from workers.simulation.motion.imitate import Imitation
from workers.simulation.tasks import Task, task_info

WALK = {"imitate": "walk", "reference_init": False}
SAMCON = {
    "name": "samcon",
    "algorithm": "samcon",
    "task": WALK,
    "policy": {"type": "open_loop", "steps": 24},
    "seeds": [0],
    "budget": {"iterations": 100},
    "params": {"window": 3, "samples": 48, "keep": 6, "sigma": 0.1},
    "checkpoint": {"every": 3},
}
PUSHED = {**WALK, "perturb_start": 0.3, "episode_seconds": 2.0}
PPO_WALK = {
    "name": "ppo-walk",
    "algorithm": "ppo",
    "task": {"imitate": "walk"},
    "policy": {"type": "mlp", "hidden": [16]},
    "seeds": [0],
    "budget": {"iterations": 8},
    "params": {"frames_per_batch": 256, "num_envs": 2, "epochs": 2},
    "checkpoint": {"every": 3},
}


@pytest.fixture(scope="module")
def samcon_trial(tmp_path_factory) -> Path:
    """A finished samcon trial on walk: 24 control steps, 0.8 s."""
    folder = tmp_path_factory.mktemp("samcon")
    result = run_cli("run", str(write(folder, SAMCON)), "--in-process", "--run-dir", str(folder / "run"))
    assert result.returncode == 0, result.stdout + result.stderr
    return folder / "run" / "trials" / "c0-s0"


def feedback(samcon_trial: Path, algorithm: str = "cma_es", **policy) -> dict:
    params = {"popsize": 6, "sigma0": 0.05, "episodes_per_candidate": 2, "normalize_obs": False}
    if algorithm == "ars":
        params = {"directions": 3, "noise": 0.05, "episodes_per_candidate": 2, "normalize_obs": False}
    return {
        "name": "feedback",
        "algorithm": algorithm,
        "task": PUSHED,
        "policy": {"type": "feedback", "a_hat": str(samcon_trial), "rank": 2, **policy},
        "seeds": [0],
        "budget": {"iterations": 8},
        "params": params,
        "checkpoint": {"every": 3},
    }


def run_job(task, policy, *requests) -> list:
    job = wire.Job(job_id="t/test", task=task, policy=policy, requests=requests)
    return list(JobRunner("test").run(wire.decode(wire.encode(job), wire.Job)).results)


def test_samcon_on_a_second_of_walk_ends_below_the_tracking_cost_of_zero_offsets(tmp_path):
    sweep_path = write(tmp_path, {**SAMCON, "policy": {"type": "open_loop", "steps": 30}})
    result = run_cli("run", str(sweep_path), "--in-process", "--run-dir", str(tmp_path / "run"))
    assert result.returncode == 0, result.stdout + result.stderr
    trial = tmp_path / "run" / "trials" / "c0-s0"
    rows = read_metrics(tmp_path / "run")["c0-s0"]
    assert [row["steps_done"] for row in rows] == list(range(3, 31, 3))  # 10 windows of 0.1 s
    assert "the sequence is complete" in result.stdout
    with np.load(trial / "best_policy.npz") as saved:
        offsets, tracking = saved["offsets"], saved["tracking"]
    assert offsets.shape == (30, 28) and tracking.shape == (30, WIDTH) and np.abs(offsets).max() > 0
    task = resolve(ImitateConfig(**WALK))
    policy = OpenLoopPolicy(steps=30)
    window = {"start": np.zeros(0), "sigma": 0.0, "noise_seed": 0}
    [zero, replayed] = [run_job(task, policy, Simulate(offsets=o, **window))[0] for o in (np.zeros((30, 28)), offsets)]
    assert isinstance(zero, Simulated) and isinstance(replayed, Simulated)
    best_cost = rows[-1]["best_cost"]
    assert replayed.cost == pytest.approx(best_cost, rel=1e-9)  # the saved sequence is what was found
    assert best_cost < 0.8 * zero.cost, (best_cost, zero.cost)
    assert not replayed.ended


def test_a_window_starts_where_the_last_one_ended_on_any_copy_of_the_task():
    """Kept states travel in jobs: two windows of 3 steps, the second on another task copy from the
    first's end state, equal one window of 6."""
    task = resolve(ImitateConfig(**WALK))
    offsets = 0.1 * np.random.default_rng(0).standard_normal((6, 28))
    runners, policy = (JobRunner("a"), JobRunner("b")), OpenLoopPolicy(steps=6)

    def window(runner: JobRunner, start: np.ndarray, rows: np.ndarray) -> Simulated:
        request = Simulate(start=start, offsets=rows, sigma=0.0, noise_seed=0)
        job = wire.Job(job_id="t/w", task=task, policy=policy, requests=(request,))
        [result] = runner.run(wire.decode(wire.encode(job), wire.Job)).results
        assert isinstance(result, Simulated)
        return result

    whole = window(runners[0], np.zeros(0), offsets)
    head = window(runners[0], np.zeros(0), offsets[:3])
    tail = window(runners[1], head.end, offsets[3:])
    np.testing.assert_array_equal(whole.tracking, np.vstack([head.tracking, tail.tracking]))
    np.testing.assert_array_equal(whole.end, tail.end)
    assert whole.cost == pytest.approx(head.cost + tail.cost, rel=1e-12)


def _same_after_kill_9_on_two_workers_as_on_one(tmp_path: Path, base: dict, second_kill: int = 3) -> None:
    """Killed once after two metrics rows and again once checkpoint `second_kill` is written."""
    path = write(tmp_path, base)
    reference = tmp_path / "one"
    result = run_cli("run", str(path), "--workers", "1", "--run-dir", str(reference))
    assert result.returncode == 0, result.stdout + result.stderr
    run_dir = tmp_path / "killed"
    kill_points = [lambda: metrics_rows(run_dir) >= 2, lambda: checkpoint_written(run_dir, second_kill)]
    returncode, output = killed_and_resumed(path, run_dir, kill_points)
    assert returncode == 0, output
    assert_same_results(run_dir, reference)


def test_samcon_gives_the_same_numbers_on_one_worker_and_on_two_killed_and_resumed(tmp_path):
    _same_after_kill_9_on_two_workers_as_on_one(tmp_path, SAMCON)
    assert read_metrics(tmp_path / "one")["c0-s0"][-1]["steps_done"] == 24


@pytest.mark.parametrize("algorithm", ["cma_es", "ars"])
def test_a_feedback_policy_gives_the_same_numbers_on_one_worker_and_on_two_killed_and_resumed(
    tmp_path, samcon_trial, algorithm
):
    _same_after_kill_9_on_two_workers_as_on_one(tmp_path, feedback(samcon_trial, algorithm))
    with np.load(tmp_path / "one" / "trials" / "c0-s0" / "best_policy.npz") as saved:
        assert saved["left"].shape == (28, 2) and saved["right"].shape == (2, 12)  # M = U V of rank 2


def test_ppo_tracking_a_clip_gives_the_same_numbers_on_one_worker_and_on_two_killed_and_resumed(tmp_path):
    _same_after_kill_9_on_two_workers_as_on_one(tmp_path, PPO_WALK)


def test_a_feedback_policy_with_zero_gain_plays_its_open_loop(samcon_trial):
    [spec] = [t.policy for t in sweep.load(write(samcon_trial.parent, feedback(samcon_trial, rank=None))).trials]
    assert isinstance(spec, FeedbackPolicy) and len(spec.offsets) == 24
    a_hat = np.array(spec.offsets)
    with np.load(samcon_trial / "best_policy.npz") as saved:
        np.testing.assert_array_equal(a_hat, saved["offsets"])
    task = resolve(ImitateConfig(**WALK))
    normalizer = {"obs_mean": np.zeros(225), "obs_std": np.ones(225), "seed": 5}
    [closed] = run_job(task, spec, Record(params=np.zeros(28 * 12), **normalizer))
    [opened] = run_job(task, OpenLoopPolicy(steps=24), Record(params=a_hat.ravel(), **normalizer))
    assert isinstance(closed, Recorded) and isinstance(opened, Recorded)
    assert len(opened.xpos) == 25 and len(closed.xpos) > 25  # the open loop ends with its sequence
    np.testing.assert_array_equal(opened.xpos, closed.xpos[:25])  # from the clip's start, the same steps
    [pushed] = run_job(task, spec, Record(params=np.full(28 * 12, 0.01), **normalizer))
    assert isinstance(pushed, Recorded) and not np.array_equal(pushed.xpos[:25], opened.xpos)  # M acts


def test_past_its_end_a_sequence_that_covers_a_cycle_repeats_its_last_one():
    env = Task(resolve(ImitateConfig(**WALK))).env
    assert isinstance(env, Imitation)
    cycle = round(env.clip.duration / env.dt)
    assert cycle == 38

    def row(step: int, steps: int) -> int | None:
        env.data.time = step * env.dt
        return a_hat_row(env, steps)

    assert [row(k, 40) for k in (0, 39, 40, 41, 77, 78)] == [0, 39, 2, 3, 39, 2]
    assert row(23, 24) == 23 and row(24, 24) is None  # shorter than a cycle: nothing past its end


def test_pushed_starts_are_the_same_for_the_same_seed_and_differ_between_seeds():
    env = Task(resolve(ImitateConfig(**PUSHED))).env
    assert isinstance(env, Imitation)
    velocities = []
    for seed in (3, 3, 4):
        env.reset(seed, {"time": 0.0})
        velocities.append(env.data.qvel[:3].copy())
    assert np.array_equal(velocities[0], velocities[1]) and not np.array_equal(velocities[0], velocities[2])
    env.set_reference(env.ghost, 0.0)
    assert 0.05 < np.linalg.norm(velocities[0] - env.ghost.qvel[:3]) < 2.0
    assert env.deviation().shape == (12,) and np.abs(env.deviation()[4:7]).max() > 0.05  # the push, in delta s


def test_the_ghost_and_the_tracking_errors_are_in_the_recordings_and_the_replay(tmp_path, samcon_trial):
    run_dir = samcon_trial.parent.parent
    motion = Recording(run_dir / "dashboard" / "motion-0.rrd")
    curves = Recording(run_dir / "dashboard" / "curves-0.rrd")
    bodies = [
        "pelvis", "torso", "head", "right_thigh", "right_shin", "right_foot", "right_upper_arm", "right_forearm",
        "right_hand", "left_thigh", "left_shin", "left_foot", "left_upper_arm", "left_forearm", "left_hand",
    ]  # fmt: skip
    frames = 25  # the reset and 24 steps
    for body in bodies:
        ghost = f"/motion/c0-s0/ghost/{body}"
        assert motion.rows[ghost] == frames and any(k.startswith(ghost + "/") for k in motion.static), body
    assert "/motion/c0-s0/ghost/floor" not in motion.static  # the ghost has the character's bodies only
    assert motion.rows["/motion/c0-s0/errors/i8"] == frames  # samcon's trial ends after its 8th window
    # the errors per frame after the reset are those of the path samcon found, at the clip's times
    with np.load(samcon_trial / "best_policy.npz") as saved:
        tracking = saved["tracking"]
    per_frame = np.array(motion.columns["/motion/c0-s0/errors/i8:Scalars:scalars"])
    np.testing.assert_allclose(per_frame[1:], tracking[:, : len(TRACKING_ERRORS)], rtol=1e-9)
    dt = task_info(resolve(ImitateConfig(**WALK))).frame_dt
    times = motion.columns["/motion/c0-s0/errors/i8:clip_time"]  # in nanoseconds
    np.testing.assert_allclose(times, np.arange(frames) * dt * 1e9, atol=1)
    assert motion.columns["/motion/c0-s0/pelvis:iteration"] == [8] * frames
    # per iteration, the rows' tracking metrics: the best path's over its latest window
    rows = [json.loads(line) for line in (samcon_trial / "metrics.jsonl").read_text().splitlines()]
    assert [row["root_error"] for row in rows[-1:]] == [pytest.approx(tracking[-3:, 0].mean(), rel=1e-12)]
    for view, keys in (("tracking", (*TRACKING_ERRORS, "success")), ("reward_terms", REWARD_TERMS)):
        assert curves.columns[f"/trials/{view}/c0-s0:Scalars:scalars"] == [[row[k] for k in keys] for row in rows]

    saved_rrd = tmp_path / "replay.rrd"
    result = run_cli("replay", str(run_dir), "--trial", "c0-s0", "--save", str(saved_rrd))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "24 steps" in result.stdout
    replay = Recording(saved_rrd)
    assert all(replay.rows[f"/motion/c0-s0/ghost/{body}"] == frames for body in bodies)
    assert replay.rows["/motion/c0-s0/errors"] == frames
    assert replay.columns["/motion/c0-s0/errors:clip_time"] == times  # the dashboard's timeline


def test_policies_that_do_not_fit_the_algorithm_or_the_task_exit_2(tmp_path, samcon_trial):
    incomplete = tmp_path / "incomplete"
    incomplete.mkdir()
    (incomplete / "config.yaml").write_text((samcon_trial / "config.yaml").read_text())
    with np.load(samcon_trial / "best_policy.npz") as saved:
        np.savez(incomplete / "best_policy.npz", offsets=saved["offsets"], tracking=saved["tracking"][:12])
    fb = feedback(samcon_trial)
    cases = {
        "ppo open loop": (
            {**PPO_WALK, "policy": {"type": "open_loop", "steps": 10}},
            "policy.type: ppo takes linear, mlp policies, not open_loop",
        ),
        "samcon linear": ({**SAMCON, "policy": {"type": "linear"}}, "samcon takes open_loop policies, not linear"),
        "gym feedback": ({**fb, "task": "Hopper-v5"}, "a feedback policy needs a tracking task"),
        "no folder": (
            {**fb, "policy": {"type": "feedback", "a_hat": "nowhere"}},
            "is not a samcon or mpc trial's folder",
        ),
        "other clip": ({**fb, "task": {**PUSHED, "imitate": "run"}}, "reconstructed clip 'walk'"),
        "unfinished": (
            {**fb, "policy": {"type": "feedback", "a_hat": str(incomplete)}},
            "the trial ran 12 of its 24 steps",
        ),
    }
    # The command line turns sweep.load's UserError into exit 2 before a run directory exists: one case
    # through it, the others through sweep.load, which saves a process start each.
    config, expected = cases.pop("ppo open loop")
    result = run_cli("run", str(write(tmp_path, config)), "--in-process", "--run-dir", str(tmp_path / "run"))
    assert result.returncode == 2 and expected in " ".join(result.stdout.split()), result.stdout
    assert "Traceback" not in result.stdout + result.stderr and not (tmp_path / "run").exists()
    for name, (config, expected) in cases.items():
        with pytest.raises(UserError) as refused:
            sweep.load(write(tmp_path, config))
        assert expected in " ".join(str(refused.value).split()), (name, refused.value)


def test_the_shipped_feedback_sweep_is_valid_given_a_samcon_trial(samcon_trial):
    path = ROOT / "experiments" / "walk-feedback.yaml"
    [trial] = sweep.load(path, [f"policy.a_hat={samcon_trial}"]).trials
    assert isinstance(trial.policy, FeedbackPolicy) and len(trial.policy.offsets) == 24
    assert task_info(trial.task).max_episode_steps == 114  # three cycles of walk


def test_ilqr_given_an_a_hat_starts_from_its_sequence_and_drift_cost_0_leaves_the_drift_alone(tmp_path, samcon_trial):
    """ilqr's first trajectory is the samcon trial's first 20 steps, so that the trial's two iterations
    give a time-varying LQR around them; with drift_cost 0 its gains do not answer where the character
    stands on the floor, which the dynamics do not depend on (they do at position_cost's weight; the
    turn's tangent is about the pelvis's own axis, on which they depend where it tilts); a sequence
    shorter than the policy's steps exits 2, naming policy.steps; a resume after the sequence changed
    is refused."""
    trial = tmp_path / "samcon"
    shutil.copytree(samcon_trial, trial)
    with np.load(trial / "best_policy.npz") as saved:
        offsets, tracking = saved["offsets"], saved["tracking"]
    policy = {"type": "time_varying", "steps": 20, "a_hat": str(trial)}
    config = {
        "name": "tvlqr",
        "algorithm": "ilqr",
        "task": WALK,
        "policy": policy,
        "seeds": [0],
        "budget": {"iterations": 2},
    }
    gains = {}
    for drift in (0.0, None):
        params = {"action_cost": 1.0} | ({} if drift is None else {"drift_cost": drift})
        run_dir = tmp_path / f"drift-{drift}"
        path = write(tmp_path, config, params=params)
        result = run_cli("run", str(path), "--in-process", "--run-dir", str(run_dir))
        assert result.returncode == 0, result.stdout + result.stderr
        with np.load(run_dir / "trials" / "c0-s0" / "best_policy.npz") as saved:
            np.testing.assert_array_equal(saved["actions"], offsets[:20])
            gains[drift] = saved["gains"]
    np.savez(trial / "best_policy.npz", offsets=offsets + 0.01, tracking=tracking)
    resumed = run_cli("resume", str(tmp_path / "drift-0.0"), "-o", "budget.iterations=3", "--in-process")
    message = " ".join(resumed.stdout.split())
    assert resumed.returncode == 2 and "a_hat or policy.init files of trial c0-s0 changed" in message, message
    for drift, share in ((0.0, 1e-6), (None, 1e-2)):
        on_floor, largest = np.abs(gains[drift][:, :, ROOT_DRIFT[:2]]).max(), np.abs(gains[drift]).max()
        assert (on_floor < share * largest) == (drift == 0.0), (drift, on_floor, largest)
    with pytest.raises(UserError, match="policy.steps: 30, and policy.a_hat's sequence has 24 steps"):
        sweep.load(write(tmp_path, config, policy={**policy, "steps": 30}))
    shipped = ROOT / "experiments" / "walk-mpc-ilqr-tvlqr.yaml"
    [loaded] = sweep.load(shipped, [f"policy.a_hat={samcon_trial}", "policy.steps=24"]).trials
    assert isinstance(loaded.policy, TimeVaryingPolicy) and np.array_equal(loaded.policy.offsets, offsets)


def test_a_samcon_trial_of_an_earlier_release_is_still_an_a_hat(tmp_path, samcon_trial):
    """Its best_policy.npz holds `errors` (3 per step) where this release's holds `tracking`."""
    earlier = tmp_path / "earlier"
    earlier.mkdir()
    shutil.copy(samcon_trial / "config.yaml", earlier / "config.yaml")
    with np.load(samcon_trial / "best_policy.npz") as saved:
        offsets = saved["offsets"]
    np.savez(earlier / "best_policy.npz", offsets=offsets, errors=np.zeros((len(offsets), 3)))
    path = ROOT / "experiments" / "walk-feedback.yaml"
    [trial] = sweep.load(path, [f"policy.a_hat={earlier}"]).trials
    assert isinstance(trial.policy, FeedbackPolicy) and np.array_equal(trial.policy.offsets, offsets)


def test_resume_refuses_a_clip_file_that_changed_since_the_checkpoint(tmp_path):
    clip = tmp_path / "walk.txt"
    clip.write_text(clip_file("walk").read_text())
    config = {**SAMCON, "task": {**WALK, "imitate": "walk.txt"}, "budget": {"iterations": 2}}
    run_dir = tmp_path / "run"
    result = run_cli("run", str(write(tmp_path, config)), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0, result.stdout + result.stderr
    clip.write_text(clip.read_text().replace('"Loop": "wrap"', '"Loop": "none"'))
    resumed = run_cli("resume", str(run_dir), "-o", "budget.iterations=4", "--in-process")
    message = " ".join(resumed.stdout.split())
    assert resumed.returncode == 2 and "a_hat or policy.init files of trial c0-s0 changed" in message, message


def test_tracking_jobs_round_trip_and_malformed_ones_get_a_job_error_naming_the_problem():
    task = resolve(ImitateConfig(**WALK))
    simulate = Simulate(start=np.zeros(0), offsets=np.zeros((3, 28)), sigma=0.1, noise_seed=5)
    feedback_policy = FeedbackPolicy(a_hat="somewhere", rank=2, offsets=((0.5,) * 28,) * 3)
    record = Record(params=np.zeros(28 * 2 + 2 * 12), obs_mean=np.zeros(225), obs_std=np.ones(225), seed=1)
    for policy, request in ((OpenLoopPolicy(steps=3), simulate), (feedback_policy, record)):
        job = wire.Job(job_id="t/rt", task=task, policy=policy, requests=(request,))
        decoded = wire.decode(wire.encode(job), wire.Job)
        assert decoded.policy == policy and decoded.task == task
    decoded_simulate = wire.decode(
        wire.encode(wire.Job(job_id="t/rt", task=task, policy=OpenLoopPolicy(steps=3), requests=(simulate,))), wire.Job
    ).requests[0]
    assert isinstance(decoded_simulate, Simulate)
    np.testing.assert_array_equal(decoded_simulate.sample(), simulate.sample())  # the noise comes from the seed

    runner = JobRunner("test")
    cases = {
        "a start state of another size": (
            OpenLoopPolicy(steps=3),
            Simulate(start=np.zeros(5), offsets=np.zeros((3, 28)), sigma=0.1, noise_seed=5),
            "-long physics states",
        ),
        "offsets of another width": (
            OpenLoopPolicy(steps=3),
            Simulate(start=np.zeros(0), offsets=np.zeros((3, 7)), sigma=0.1, noise_seed=5),
            "needs offsets of 28 columns",
        ),
        "a_hat of another width": (
            feedback_policy.model_copy(update={"offsets": ((0.5,) * 7,) * 3}),
            record,
            "needs a_hat of (steps, 28)",
        ),
        "a clip's window on a gymnasium task": (
            OpenLoopPolicy(steps=3),
            simulate,
            "Hopper-v5 needs offsets of 3 columns",
        ),
    }
    for name, (policy, request, expected) in cases.items():
        on = "Hopper-v5" if "gymnasium" in name else task
        ok, payload = runner.handle(wire.encode(wire.Job(job_id="t/bad", task=on, policy=policy, requests=(request,))))
        error = wire.decode(payload, wire.JobError)
        assert not ok and expected in error.reason, (name, error.reason)
    with pytest.raises(ValueError, match="offsets must be finite"):
        Simulate(start=np.zeros(0), offsets=np.full((3, 28), np.nan), sigma=0.1, noise_seed=5)
    poses = {"episode_return": 1.0, "frame_dt": 0.03, "xpos": np.zeros((2, 3, 3)), "xquat": np.zeros((2, 3, 4))}
    ghost = {"ghost_xpos": np.zeros((2, 3, 3)), "ghost_xquat": np.zeros((2, 3, 4))}
    with pytest.raises(ValueError, match=rf"tracking must be \(2, {WIDTH}\), not \(1, {WIDTH}\)"):
        Recorded(**poses, **ghost, start_time=0.0, tracking=np.zeros((1, WIDTH)))
    with pytest.raises(ValueError, match="the ghost's poses must be"):
        Recorded(**poses, **{k: v[:1] for k, v in ghost.items()}, start_time=0.0, tracking=np.zeros((2, WIDTH)))


def test_samcon_keeps_the_cheapest_paths_and_those_that_fell_only_when_nothing_else_is_left():
    shape = TrialShape(
        obs_dim=225,
        act_dim=2,
        policy=OpenLoopPolicy(steps=6),
        n_params=12,
        seed=0,
        episodes=None,
        env_steps=None,
        iterations=None,
        frame_dt=1 / 30,
        state=StateSize(1, 1, 0),
    )
    samcon = Samcon(SamconParams(window=3, samples=4, keep=2, sigma=0.1), shape)

    def window(cost: float, ended: bool) -> Simulated:
        rows = np.full((3, 2), cost)
        return Simulated(
            actions=rows, cost=cost, reward=3 - cost, tracking=np.zeros((3, WIDTH)), ended=ended, end=np.full(4, cost)
        )

    samcon.ask()
    samcon.tell([window(0.5, True), window(2.0, False), window(1.0, False), window(0.1, True)])
    assert [p.cost for p in samcon.paths] == [1.0, 2.0]  # the falls were cheaper, and are dropped
    samcon.ask()
    samcon.tell([window(0.5, True), window(0.7, True), window(0.2, True), window(0.9, True)])
    assert [(p.cost, p.ended) for p in samcon.paths] == [(1.2, True), (1.5, True)]  # all fell: the cheapest
    assert samcon.stop() == "the sequence is complete"
    best = samcon.policies()["best"]
    np.testing.assert_array_equal(best.params.reshape(6, 2), np.vstack([np.full((3, 2), 1.0), np.full((3, 2), 0.2)]))
