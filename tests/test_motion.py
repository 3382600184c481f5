"""Motion imitation: clips, the humanoid, the tracking task, and tracking tasks in sweeps."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from algorithms.common.tracking import tracking_means
from orchestrator.errors import UserError
from orchestrator.motion import ImitateConfig, clip_file, resolve
from tests.conftest import read_metrics, run_cli
from tests.test_resume import write
from workers.contract import wire
from workers.contract.kinds import Evaluate, SlotState
from workers.contract.motion import REWARD_TERMS, TRACKING_COLUMNS, TRACKING_ERRORS, TRACKING_METRICS, ImitateSpec
from workers.contract.policies.dense import NumpyPolicy
from workers.contract.policies.linear import LinearPolicy
from workers.simulation.collect import run_slot
from workers.simulation.motion.character import humanoid_xml
from workers.simulation.motion.clip import FRAME_WIDTH, JOINTS, ClipError, parse
from workers.simulation.motion.imitate import Imitation, episode_row
from workers.simulation.tasks import Task

# DeepMimic's humanoid, Y-up: each joint's offset from its parent's (pybullet's humanoid.urdf,
# which is 4 times larger), the root first; the wrists are fixed.
SKELETON = {
    "chest": ("root", (0, 0.236151, 0)),
    "neck": ("chest", (0, 0.223894, 0)),
    "right_hip": ("root", (0, 0, 0.084887)),
    "right_knee": ("right_hip", (0, -0.421546, 0)),
    "right_ankle": ("right_knee", (0, -0.40987, 0)),
    "right_shoulder": ("chest", (-0.02405, 0.2435, 0.18311)),
    "right_elbow": ("right_shoulder", (0, -0.274788, 0)),
    "right_wrist": ("right_elbow", (0, -0.258947, 0)),
    "left_hip": ("root", (0, 0, -0.084887)),
    "left_knee": ("left_hip", (0, -0.421546, 0)),
    "left_ankle": ("left_knee", (0, -0.40987, 0)),
    "left_shoulder": ("chest", (-0.02405, 0.2435, -0.18311)),
    "left_elbow": ("left_shoulder", (0, -0.274788, 0)),
    "left_wrist": ("left_elbow", (0, -0.258947, 0)),
}
BODY_OF = {
    "root": "pelvis", "chest": "torso", "neck": "head", "right_hip": "right_thigh", "right_knee": "right_shin",
    "right_ankle": "right_foot", "right_shoulder": "right_upper_arm", "right_elbow": "right_forearm",
    "right_wrist": "right_hand", "left_hip": "left_thigh", "left_knee": "left_shin", "left_ankle": "left_foot",
    "left_shoulder": "left_upper_arm", "left_elbow": "left_forearm", "left_wrist": "left_hand",
}  # fmt: skip


def humanoid_task(clip: str = "walk", **options) -> Imitation:
    spec = resolve(ImitateConfig(imitate=clip, **options))
    assert isinstance(spec, ImitateSpec)
    env = Task(spec).env
    assert isinstance(env, Imitation)
    return env


def frame(dt=0.5, root=(0.0, 0.9, 0.0), root_quat=(1.0, 0.0, 0.0, 0.0), joints=None) -> list[float]:
    values = {name: [1.0, 0.0, 0.0, 0.0] if width == 4 else [0.0] for name, width in JOINTS} | (joints or {})
    return [dt, *root, *root_quat, *(v for name, _ in JOINTS for v in values[name])]


def clip_text(frames, loop="none") -> str:
    return json.dumps({"Loop": loop, "Frames": frames})


def test_clip_loader_turns_deepmimic_frames_z_up():
    s = np.sqrt(0.5)
    frames = [
        frame(0.5, root=(1.0, 2.0, 3.0), joints={"chest": [s, 0, 0, s], "right_knee": [-0.4]}),
        # a non-unit quaternion within DeepMimic's slack is normalized, as DeepMimic does
        frame(0.0, root=(3.0, 2.0, 1.0), root_quat=(0.0, 0.0, 0.9, 0.0), joints={"right_knee": [-1.2]}),
    ]
    clip = parse(clip_text(frames), "hand.txt")
    assert clip.duration == 0.5 and not clip.loop
    # DeepMimic's (x, y, z) is MuJoCo's (x, -z, y): up is +z, DeepMimic's right (+z) is -y
    np.testing.assert_allclose(clip.root_pos, [[1.0, -3.0, 2.0], [3.0, -1.0, 2.0]])
    # a half turn about DeepMimic's up axis (y) is a half turn about MuJoCo's z
    np.testing.assert_allclose(clip.quats[1, 0], [0.0, 0.0, 0.0, 1.0])
    # a quarter turn about DeepMimic's z (w first) is one about MuJoCo's -y
    np.testing.assert_allclose(clip.quats[0, 1], [s, 0.0, -s, 0.0])
    middle = clip.pose(0.25)
    np.testing.assert_allclose(middle.root_pos, [2.0, -2.0, 2.0])
    np.testing.assert_allclose(middle.angles[0], -0.8)  # the right knee, halfway
    np.testing.assert_allclose(middle.quats[0], [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # slerp


@pytest.mark.parametrize(
    ("frames", "expected"),
    [
        ([frame(), frame()[:-1]], f"frame 1: expected {FRAME_WIDTH} numbers, got {FRAME_WIDTH - 1}"),
        ([frame(), frame(joints={"neck": [0.2, 0.0, 0.0, 0.0]})], "frame 1: the neck quaternion has norm 0.2"),
        ([frame(root=(0.0, float("nan"), 0.0)), frame()], "frame 0: every entry must be a finite number"),
        ([frame()], "a clip needs at least 2 frames, got 1"),
        ([frame(0.5), frame(0.0), frame()], "frame 1: dt must be positive, got 0.0"),
    ],
)
def test_malformed_clips_are_refused_naming_the_frame(frames, expected):
    with pytest.raises(ClipError, match=expected):
        parse(clip_text(frames), "bad.txt")


def test_forward_kinematics_puts_bodies_where_the_clip_says():
    """Chain DeepMimic's joint rotations over its own Y-up skeleton, straight from the clip file's
    numbers, and compare with where MuJoCo puts the humanoid's bodies at that frame."""
    raw = json.loads(clip_file("walk").read_text())["Frames"]
    env = humanoid_task("walk")
    for k in (0, 7, 20):
        values, at = raw[k], 8
        local = {}
        for name, width in JOINTS:
            part = values[at : at + width]
            local[name] = part / np.linalg.norm(part) if width == 4 else part[0]
            at += width
        world = {"root": (np.array(values[1:4]), _matrix(np.array(values[4:8]) / np.linalg.norm(values[4:8])))}
        for name, (parent, offset) in SKELETON.items():
            position, rotation = world[parent]
            joint = local.get(name, 0.0)
            own = _matrix(joint) if np.ndim(joint) else _about_z(joint)
            world[name] = (position + rotation @ np.array(offset), rotation @ own)
        env.set_reference(env.data, float(env.clip.times[k]))
        for joint, (position, _) in world.items():
            x, y, z = position
            body = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, BODY_OF[joint])
            np.testing.assert_allclose(env.data.xpos[body], [x, -z, y], atol=1e-9, err_msg=f"frame {k} {joint}")


def _matrix(q) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, dtype=np.float64))
    return out.reshape(3, 3)


def _about_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_playing_the_reference_gets_the_maximal_reward_at_every_step():
    env = humanoid_task("walk")
    env.reset(seed=3)
    sums, steps = np.zeros(len(TRACKING_COLUMNS)), 2 * env.max_episode_steps // 10  # past the end of a cycle
    for _ in range(steps):
        t = env.data.time + env.dt
        env.set_reference(env.data, t)
        env.set_reference(env.ghost, t)
        assert env.reward() == pytest.approx(1.0, abs=1e-12)
        sums += env.tracking
    means = tracking_means(episode_row(sums, steps)[None], tracked=True)
    assert means is not None and list(means) == list(TRACKING_METRICS)
    assert all(means[name] == pytest.approx(0.0, abs=1e-7) for name in TRACKING_ERRORS)
    assert all(means[name] == pytest.approx(1.0, abs=1e-12) for name in REWARD_TERMS)
    assert means["success"] == 1.0
    env.data.qpos[0] += 0.05  # the root 5 cm off: less
    assert env.reward() < 0.999


@pytest.mark.parametrize("offset, failed", [((0.03, -0.04, 0.0), 0.0), ((0.6, 0.0, 0.8), 1.0)])
def test_a_root_offset_is_root_error_alone_and_fails_past_half_a_metre(offset, failed):
    """Bodies' positions count relative to their own root, so a character moved whole is off by
    the offset in root_error and not at all in body_error; the failure rule reads world positions."""
    env = humanoid_task("walk")
    env.set_reference(env.data, 0.4)
    env.set_reference(env.ghost, 0.4)
    env.data.qpos[0:3] += offset
    mujoco.mj_kinematics(env.model, env.data)
    env.reward()
    row = dict(zip(TRACKING_COLUMNS, env.tracking))
    assert row["root_error"] == pytest.approx(np.linalg.norm(offset), rel=1e-12)
    assert row["body_error"] == pytest.approx(0.0, abs=1e-12)
    assert row["root_rotation_error"] == row["joint_velocity_error"] == 0.0
    assert row["body_rotation_error"] == pytest.approx(0.0, abs=1e-7)  # arccos of a dot product near 1
    assert row["root_reward"] < 1.0 and row["pose_reward"] == pytest.approx(1.0) and row["failed"] == failed


def test_reference_state_initialization_is_seeded():
    env = humanoid_task("walk")
    starts = []
    for seed in (4, 4, 5):
        obs, _ = env.reset(seed=seed)
        starts.append((env.data.time, env.data.qpos.copy(), obs))
    assert starts[0][0] == starts[1][0] and np.array_equal(starts[0][1], starts[1][1])
    assert np.array_equal(starts[0][2], starts[1][2])
    assert starts[0][0] != starts[2][0]
    assert 0.0 <= starts[2][0] < env.clip.duration
    # the character starts in the clip's pose: the reward of standing still there is near 1
    env.reset(seed=4)
    env.set_reference(env.ghost, env.data.time)
    assert env.reward() == pytest.approx(1.0, abs=1e-12)


def test_early_termination_fires_for_the_head_and_not_for_a_foot():
    env = humanoid_task("walk")
    env.set_reference(env.data, 0.0)
    mujoco.mj_forward(env.model, env.data)
    foot = {mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("right_foot", "left_foot")}
    touching = {int(env.model.geom_bodyid[g]) for g in env.data.contact.geom[: env.data.ncon].ravel()}
    assert touching & foot and not env.fallen()  # standing: a foot on the ground is allowed
    head = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "head")
    env.data.qpos[0:7] = [0.0, 0.0, 0.08, np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0]  # lying on its face
    mujoco.mj_forward(env.model, env.data)
    touching = {int(env.model.geom_bodyid[g]) for g in env.data.contact.geom[: env.data.ncon].ravel()}
    assert head in touching and env.fallen()
    _, _, terminated, _, _ = env.step(np.zeros(env.act_dim))
    assert terminated
    assert not humanoid_task("crawl").early_termination  # switched off for crawling and rolling clips
    assert humanoid_task("crawl", early_termination=True).early_termination


def test_an_imitation_task_travels_whole_in_a_job():
    spec = resolve(ImitateConfig(imitate="spinkick", episode_seconds=3.0))
    assert isinstance(spec, ImitateSpec)
    env = Task(spec)
    request = Evaluate(
        params=np.zeros(env.info.obs_dim * env.info.act_dim + env.info.act_dim),
        obs_mean=np.zeros(env.info.obs_dim),
        obs_std=np.ones(env.info.obs_dim),
        obs_clip=0.0,
        seeds=np.array([1, 2], dtype=np.int64),
    )
    job = wire.Job(job_id="t/i0/0-1", task=spec, policy=LinearPolicy(), requests=(request,))
    decoded = wire.decode(wire.encode(job), wire.Job)
    assert decoded.task == spec and decoded.task.clip_text == clip_file("spinkick").read_text()


IMITATE_ARS = {
    "name": "walk-ars",
    "algorithm": "ars",
    "task": {"imitate": "walk", "episode_seconds": 2.0},
    "seeds": [0],
    "budget": {"iterations": 3},
    "params": {"directions": 3},
}


def test_an_imitation_sweep_gives_the_same_numbers_on_one_worker_and_two(tmp_path):
    path = write(tmp_path, IMITATE_ARS)
    runs = {}
    for workers in ("1", "2"):
        result = run_cli("run", str(path), "--workers", workers, "--run-dir", str(tmp_path / workers))
        assert result.returncode == 0, result.stdout + result.stderr
        runs[workers] = read_metrics(tmp_path / workers)
    assert runs["1"] == runs["2"]
    assert runs["1"]["c0-s0"][-1]["episodes"] == 18


def test_bad_clips_and_characters_exit_2_naming_the_frame_or_joint(tmp_path):
    (tmp_path / "short.txt").write_text(clip_text([frame(), frame()[:-3]]))
    (tmp_path / "broken.xml").write_text("<mujoco><worldbody><body></mujoco>")
    cases = {
        "clip": ({"imitate": "short.txt"}, "short.txt: frame 1: expected 44 numbers, got 41"),
        "model": (
            {"imitate": "walk", "character": {"xml": "broken.xml", "joints": {"chest": "chest"}}},
            "broken.xml: the model does not load",
        ),
        "model joint": (
            {"imitate": "walk", "character": {"xml": str(_humanoid_copy(tmp_path)), "joints": {"chest": "abdomen"}}},
            "joints: chest: the model has no joint 'abdomen'",
        ),
        "clip joint": (
            {"imitate": "walk", "character": {"xml": str(_humanoid_copy(tmp_path)), "joints": {"tail": "chest"}}},
            "joints: 'tail' is not a joint of DeepMimic's clips",
        ),
    }
    for name, (task, expected) in cases.items():
        path = write(tmp_path, {**IMITATE_ARS, "task": task})
        result = run_cli("run", str(path), "--run-dir", str(tmp_path / "never"))
        assert result.returncode == 2, (name, result.stdout + result.stderr)
        assert expected in " ".join(result.stdout.split()), (name, result.stdout)
        assert "sweep.yaml:3" in result.stdout, name  # the task's line
        assert not (tmp_path / "never").exists()


def _humanoid_copy(folder):
    path = folder / "me.xml"
    path.write_text(humanoid_xml())
    return path


def test_clip_show_records_the_clip_played_on_the_humanoid(tmp_path):
    from tests.test_dashboard import Recording

    out = tmp_path / "walk.rrd"
    result = run_cli("clip", "show", "walk", "--save", str(out))
    assert result.returncode == 0, result.stdout + result.stderr
    frames = int(result.stdout.split(" frames")[0].rsplit(" ", 1)[1])
    recording = Recording(out)
    env = humanoid_task("walk")
    assert frames == len(np.arange(0.0, 3 * env.clip.duration + 1e-9, env.dt))  # three cycles of a looping clip
    assert recording.rows["/motion/clip/head"] == frames
    clip_times = np.array(recording.columns["/motion/clip/head:clip_time"]) / 1e9  # the dashboard's timeline
    np.testing.assert_allclose(clip_times, np.arange(frames) * env.dt, atol=1e-9)
    env.set_reference(env.data, 10 * env.dt)
    heads = np.reshape(recording.columns["/motion/clip/head:Transform3D:translation"], (frames, 3))
    np.testing.assert_allclose(
        heads[10], env.data.xpos[mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "head")], atol=1e-5
    )
    assert len([p for p in recording.static if p.startswith("/motion/clip/")]) >= env.model.ngeom
    bad = run_cli("clip", "show", "walk", "--joints", "chest=abdomen", "--save", str(out))
    assert bad.returncode == 2 and "--joints maps the joints of a --character" in bad.stdout


def test_the_humanoid_has_deepmimic_s_gains_and_the_task_its_sizes():
    env = humanoid_task("walk", episode_seconds=2.0)
    assert (env.obs_dim, env.act_dim) == (225, 28)  # 8 ball joints x 3 + 4 hinges
    chest = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_ACTUATOR, "chest_0")
    assert env.model.actuator_gainprm[chest, 0] == 1000.0 and env.model.actuator_biasprm[chest, 2] == -100.0
    assert env.substeps == 8 and env.dt == pytest.approx(1 / 30)  # 240 Hz physics, PD targets at 30 Hz
    assert env.max_episode_steps == 60  # 2 s of a looping clip
    # a zero action tracks the reference with PD control alone; offsets pull away from it
    env.reset(seed=1)
    _, tracked, *_ = env.step(np.zeros(env.act_dim))
    env.reset(seed=1)
    _, offset, *_ = env.step(np.ones(env.act_dim))
    assert tracked > 0.9 and offset < tracked
    # a looping clip repeats one cycle on: the root moves on by the cycle's displacement
    t = 0.3
    np.testing.assert_allclose(
        env.clip.pose(env.clip.duration + t).root_pos, env.clip.pose(t).root_pos + env.clip.cycle_offset
    )
    assert humanoid_task("walk", reference_init=False).start_time(seed=5) == 0.0


def test_a_clip_that_does_not_loop_ends_the_episode():
    env = humanoid_task("kick", early_termination=False, reference_init=False)
    assert not env.clip.loop
    env.reset(seed=0)
    for step in range(1, env.max_episode_steps + 1):
        *_, terminated, truncated, _ = env.step(np.zeros(env.act_dim))
        assert not terminated and truncated == (step == env.max_episode_steps)
    assert env.max_episode_steps == int(env.clip.duration / env.dt)


def test_reward_weights_are_the_task_s_to_set():
    only_pose = {name: 0.0 for name in ("velocity_weight", "end_effector_weight", "root_weight", "com_weight")}
    env = humanoid_task("walk", reward=only_pose)
    env.set_reference(env.data, 0.5)
    env.set_reference(env.ghost, 0.5)
    env.data.qpos[0] += 0.05  # the root 5 cm off counts for nothing when only the pose is weighted
    assert env.reward() == pytest.approx(1.0, abs=1e-12)


def test_a_slot_continues_on_another_worker_where_it_stopped():
    """A PPO slot's physics state carries its place in the clip: two jobs of 20 steps, the second
    on another copy of the task, equal one job of 40."""
    spec = resolve(ImitateConfig(imitate="walk", episode_seconds=1.0))
    first, second = Task(spec), Task(spec)
    info = first.info
    policy = NumpyPolicy(
        {"weights": np.zeros((info.act_dim, info.obs_dim)), "bias": np.zeros(info.act_dim)},
        np.zeros(info.obs_dim),
        np.ones(info.obs_dim),
    )
    log_std = np.full(info.act_dim, -np.inf)  # no noise: the two ways see the same actions
    empty = SlotState(started=False, physics=np.zeros(0), obs=np.zeros(0), steps=0, episodes=0, episode_return=0.0)
    whole = run_slot(first, policy, log_std, empty, 0, 40, reset_seed=7, noise_seed=8)
    head = run_slot(first, policy, log_std, empty, 0, 20, reset_seed=7, noise_seed=8)
    tail = run_slot(second, policy, log_std, head.end, 0, 20, reset_seed=7, noise_seed=8)
    np.testing.assert_array_equal(whole.obs, np.concatenate([head.obs, tail.obs]))
    np.testing.assert_array_equal(whole.rewards, np.concatenate([head.rewards, tail.rewards]))
    assert whole.episode_lengths.tolist() == [*head.episode_lengths, *tail.episode_lengths]
    # the episode that ends in the second job has the tracking row of all its 30 steps
    assert (len(head.tracking), len(tail.tracking)) == (0, 1) and head.end.tracking.shape == (len(TRACKING_COLUMNS),)
    np.testing.assert_array_equal(whole.tracking, tail.tracking)
    np.testing.assert_array_equal(whole.end.tracking, tail.end.tracking)


def test_a_character_of_your_own_plays_the_joints_its_map_names(tmp_path):
    xml = str(_humanoid_copy(tmp_path))
    joints = {"chest": "chest", "right_knee": "right_knee"}
    spec = resolve(ImitateConfig(imitate="walk", character={"xml": xml, "joints": joints, "end_effectors": ["head"]}))
    env = Task(spec).env
    assert isinstance(env, Imitation) and env.act_dim == 4  # a ball joint's three actuators and a hinge's one
    assert env.character.joints == ("chest", "right_knee")
    mismatched = ImitateConfig(imitate="walk", character={"xml": xml, "joints": {"right_knee": "chest"}})
    with pytest.raises(UserError, match="joints: right_knee: 'chest' must be a hinge joint"):
        resolve(mismatched)
    shown = run_cli(
        "clip", "show", "walk", "--character", xml, "--joints", "chest=chest", "--save", str(tmp_path / "x.rrd")
    )
    assert shown.returncode == 0 and "clip walk on" in shown.stdout, shown.stdout + shown.stderr


def test_clip_paths_are_relative_to_the_sweep_file_and_kept_absolute(tmp_path):
    (tmp_path / "clips").mkdir()
    (tmp_path / "clips" / "mine.txt").write_text(clip_file("walk").read_text())
    task = {"imitate": "clips/mine.txt", "episode_seconds": 1.0}
    path = write(tmp_path, {**IMITATE_ARS, "task": task, "budget": {"iterations": 1}})
    result = run_cli("run", str(path), "--in-process", "--run-dir", str(tmp_path / "run"))  # run from the repo root
    assert result.returncode == 0, result.stdout + result.stderr
    saved = (tmp_path / "run" / "sweep.yaml").read_text()
    assert str(tmp_path / "clips" / "mine.txt") in saved
    for task, expected in (
        ({"imitate": "wlak"}, "did you mean 'walk'?"),
        ({"imitate": "walk", "episode_secs": 1}, "task.episode_secs: unknown key; expected one of:"),
    ):
        bad = run_cli("run", str(write(tmp_path, {**IMITATE_ARS, "task": task})), "--in-process")
        assert bad.returncode == 2 and expected in " ".join(bad.stdout.split()), bad.stdout


def test_fall_bodies_make_only_those_bodies_touching_the_ground_a_fall(tmp_path):
    """Cartwheel under PD control alone: a hand touches down at step 33, a fall by the default rule
    (any body but the feet) and not by DeepMimic's (pelvis, torso, head), under which it runs on
    until the torso lands."""
    from tests.test_tracking_methods import run_job
    from workers.contract.planning import Simulate, Simulated
    from workers.contract.policies.open_loop import OpenLoopPolicy

    window = Simulate(start=np.zeros(0), offsets=np.zeros((100, 28)), sigma=0.0, noise_seed=0)
    steps = {}
    for rule in (None, ("pelvis", "torso", "head")):
        task = resolve(ImitateConfig(imitate="cartwheel", reference_init=False, fall_bodies=rule))
        [done] = run_job(task, OpenLoopPolicy(steps=100), window)
        assert isinstance(done, Simulated) and done.ended
        steps[rule] = len(done.actions)
    assert steps[None] == 33 and steps[("pelvis", "torso", "head")] > 33
    config = {
        "name": "x",
        "algorithm": "cma_es",
        "task": {"imitate": "walk", "fall_bodies": ["pelvis", "tail"]},
        "policy": {"type": "linear"},
        "seeds": [0],
        "budget": {"episodes": 4},
    }
    result = run_cli("run", str(write(tmp_path, config)), "--in-process", "--run-dir", str(tmp_path / "run"))
    assert result.returncode == 2 and "fall_bodies: the model has no body 'tail'" in result.stdout, result.stdout
