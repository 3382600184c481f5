"""`choreograph clip import`: BVH files retargeted onto the humanoid by inverse kinematics, written as
clips every tracking task reads; `clip show` of a BVH file; bad input named by file and line."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import gymnasium
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from orchestrator.clips import bvh
from orchestrator.motion import ImitateConfig
from tests.conftest import ROOT, read_metrics, run_cli
from tests.test_motion import humanoid_task
from tests.test_resume import write

GAMES105 = ROOT / "tests" / "data" / "games105"  # BSD-3, its LICENSE beside them
CLIPS = ("walk_forward", "run_forward", "idle", "walk_and_turn_left")
Y_UP_TO_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # (x, y, z) -> (x, -z, y)


def text_of(motion: bvh.Bvh) -> str:
    """A Bvh written as BVH text."""
    out = ["HIERARCHY"]

    def numbers(values) -> str:
        return " ".join(repr(float(v)) for v in values)

    def joint(k: int, pad: str) -> None:
        j = motion.joints[k]
        out.extend([f"{pad}{'ROOT' if j.parent < 0 else 'JOINT'} {j.name}", pad + "{"])
        out.append(f"{pad}  OFFSET {numbers(j.offset)}")
        out.append(f"{pad}  CHANNELS {len(j.channels)} {' '.join(j.channels)}")
        for child in (c for c, other in enumerate(motion.joints) if other.parent == k):
            joint(child, pad + "  ")
        if j.end_site is not None:
            out.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET {numbers(j.end_site)}", pad + "  }"])
        out.append(pad + "}")

    joint(0, "")
    out += ["MOTION", f"Frames: {len(motion.motion)}", f"Frame Time: {motion.frame_time!r}"]
    out += [numbers(row) for row in motion.motion]
    return "\n".join(out) + "\n"


def humanoid_bvh(clip: str, frames: int) -> str:
    """The humanoid playing a bundled clip, written as BVH by its forward kinematics: a joint per
    body, named as the body, its offset the body's from its parent, rotations as Z, Y, X channels."""
    env = humanoid_task(clip, reference_init=False)
    model, data = env.model, env.data
    bodies = range(1, model.nbody)
    motion = []
    for f in range(frames):
        env.set_reference(data, f * env.dt)
        row = list(data.xpos[1])
        for b in bodies:
            parent = int(model.body_parentid[b])
            local = (
                data.xmat[b].reshape(3, 3)
                if parent == 0
                else data.xmat[parent].reshape(3, 3).T @ data.xmat[b].reshape(3, 3)
            )
            row += list(Rotation.from_matrix(local).as_euler("ZYX", degrees=True))
        motion.append(row)
    joints = tuple(
        bvh.Joint(
            model.body(b).name,
            int(model.body_parentid[b]) - 1,
            np.zeros(3) if b == 1 else model.body_pos[b].copy(),
            (*bvh.POSITIONS, "Zrotation", "Yrotation", "Xrotation")
            if b == 1
            else ("Zrotation", "Yrotation", "Xrotation"),
            None,
        )
        for b in bodies
    )
    return text_of(bvh.Bvh("humanoid", joints, env.dt, np.array(motion)))


def imported(tmp_path: Path, source: Path, *flags: str) -> tuple[Path, str]:
    out = tmp_path / f"{source.stem}.txt"
    result = run_cli("clip", "import", str(source), "-o", str(out), *flags)
    assert result.returncode == 0, result.stdout + result.stderr
    return out, " ".join(result.stdout.split())


def body_positions(clip: Path) -> np.ndarray:
    """Every frame's body positions of a clip played on the humanoid by the tracking task."""
    env = humanoid_task(str(clip), reference_init=False)
    out = []
    for t in env.clip.times:
        env.set_reference(env.data, float(t))
        out.append(env.data.xpos[1:].copy())
    return np.array(out)


def test_a_clip_written_as_bvh_and_imported_back_moves_its_bodies_within_a_millimetre(tmp_path):
    frames = 40
    source = tmp_path / "walk_humanoid.bvh"
    source.write_text(humanoid_bvh("walk", frames))
    names = [mujoco.mj_id2name(humanoid_task().model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, 16)]
    mapping = tmp_path / "map.yaml"
    mapping.write_text("bodies:\n" + "".join(f"  {n}: {n}\n" for n in names))
    clip, printed = imported(tmp_path, source, "--map", str(mapping))
    env = humanoid_task("walk", reference_init=False)
    original = []
    for f in range(frames):
        env.set_reference(env.data, f * env.dt)
        original.append(env.data.xpos[1:].copy())
    again = body_positions(clip)
    assert again.shape == (frames, 15, 3)
    lift = again[:, 0, 2] - np.array(original)[:, 0, 2]  # the ground placement moves every body alike
    assert np.abs(lift).max() < 0.05
    moved = again - np.array(original)
    moved[..., 2] -= lift[:, None]
    assert np.abs(moved).max() < 1e-3, np.abs(moved).max()
    assert "all" in printed


def test_where_a_skeleton_puts_its_root_and_shoulder_joints_does_not_move_the_character(tmp_path):
    """CMU's Hips sit 10 cm above its hip joints and its shoulders level with its Spine1, where the
    humanoid's pelvis is level with its hips and its shoulders 24 cm above its torso's origin: the
    same walk with GAMES-105's root raised 10 cm above its hips and its clavicles lowered 12 cm
    imports to the same motion, within 2 cm (the IK stops within a millimetre of its targets, from
    the frame before)."""
    text = (GAMES105 / "walk_forward.bvh").read_text()
    moved = text.replace("0.100000  -0.051395   0.000000", "0.100000  -0.151395   0.000000")
    moved = moved.replace("0.001000   0.157500   0.000000", "0.001000   0.037500   0.000000")
    assert moved.count("-0.151395") == 2 and moved.count("0.037500") == 2
    source = tmp_path / "raised.bvh"
    source.write_text(moved)
    raised, printed = imported(tmp_path, source)
    original, _ = imported(tmp_path, GAMES105 / "walk_forward.bvh")
    np.testing.assert_allclose(body_positions(raised), body_positions(original), atol=0.02)


@pytest.mark.parametrize("name", CLIPS)
def test_each_games105_clip_imports_close_to_its_skeleton_with_its_feet_on_the_floor(tmp_path, name):
    from orchestrator.clips import maps, retarget
    from workers.simulation.motion import character

    humanoid = character.build(character.humanoid_xml(), {n: n for n, _ in character.JOINTS}, (), "humanoid")
    motion = bvh.parse((GAMES105 / f"{name}.bvh").read_text(), name)
    done = retarget.retarget(
        motion, humanoid.model, maps.recognize(motion.names, name), humanoid.feet, None, slice(None), None
    )
    q = done.quality
    assert q.mean_error.mean() <= 0.03 and q.max_error.max() <= 0.08, (q.mean_error.mean(), q.max_error.max())
    assert q.penetration <= 0.01
    if name == "walk_forward":  # the target: feet in stance slide at most 1 cm a frame
        assert q.sliding <= 0.01, q.sliding
    assert q.frames == len(motion.motion) and done.qpos.shape == (len(motion.motion), humanoid.model.nq)
    clip, printed = imported(tmp_path, GAMES105 / f"{name}.bvh")
    np.testing.assert_allclose(body_positions(clip)[:, 0], done.qpos[:, :3], atol=1e-9)  # the pelvis, written
    assert f"{len(motion.motion)} frames at {motion.fps:g} fps" in printed
    committed = ROOT / "experiments" / "clips" / f"games105_{name}.txt"
    if committed.exists():  # the clips the sweep files track are what the importer makes today
        frames = [np.array(json.loads(path.read_text())["Frames"]) for path in (clip, committed)]
        np.testing.assert_allclose(*frames, atol=1e-3)  # machines may stop the IK an iteration apart


def variant(motion: bvh.Bvh, scale: float = 1.0, turn: np.ndarray | None = None) -> bvh.Bvh:
    """The same motion in other units (lengths times `scale`), or with the whole skeleton turned by
    `turn` (every offset turned, every rotation conjugated, positions turned)."""
    turn = np.eye(3) if turn is None else turn
    rows = motion.motion.copy()
    joints, column = [], 0
    for j in motion.joints:
        columns = list(range(column, column + len(j.channels)))
        column += len(j.channels)
        moved = [c for c, name in zip(columns, j.channels) if name in bvh.POSITIONS]
        turned = [c for c, name in zip(columns, j.channels) if name in bvh.ROTATIONS]
        if moved:
            rows[:, moved] = scale * rows[:, moved] @ turn.T
        order = "".join(name[0] for name in j.channels if name in bvh.ROTATIONS)
        local = Rotation.from_euler(order, rows[:, turned], degrees=True).as_matrix()
        rows[:, turned] = Rotation.from_matrix(turn @ local @ turn.T).as_euler(order, degrees=True)
        end = None if j.end_site is None else scale * turn @ j.end_site
        joints.append(bvh.Joint(j.name, j.parent, scale * turn @ j.offset, j.channels, end))
    return bvh.Bvh(motion.source, tuple(joints), motion.frame_time, rows)


def test_the_same_clip_in_centimetres_or_turned_z_up_imports_to_the_same_motion(tmp_path):
    motion = bvh.parse((GAMES105 / "run_forward.bvh").read_text(), "run")
    metres, _ = imported(tmp_path, GAMES105 / "run_forward.bvh")
    for name, changed in (("cm", variant(motion, scale=100.0)), ("z_up", variant(motion, turn=Y_UP_TO_Z_UP))):
        path = tmp_path / name / "run_forward.bvh"
        path.parent.mkdir()
        path.write_text(text_of(changed))
        again, _ = imported(path.parent, path)
        np.testing.assert_allclose(body_positions(again), body_positions(metres), atol=1e-4, err_msg=name)


def test_an_imported_clip_is_tracked_like_a_bundled_one(tmp_path):
    clip, _ = imported(tmp_path, GAMES105 / "walk_forward.bvh")
    config = {
        "name": "imported",
        "algorithm": "mpc",
        "task": {"imitate": str(clip), "reference_init": False},
        "policy": {"type": "open_loop", "steps": 6},
        "seeds": [0],
        "budget": {"iterations": 6},
        "params": {"horizon": 0.1, "samples": 4},
    }
    result = run_cli("run", str(write(tmp_path, config)), "--in-process", "--run-dir", str(tmp_path / "run"))
    assert result.returncode == 0, result.stdout + result.stderr
    rows = read_metrics(tmp_path / "run")["c0-s0"]
    assert len(rows) == 6 and rows[-1]["root_error"] < 0.1
    ImitateConfig(imitate=str(clip))  # and the clip names no joint map: it is the humanoid's


def test_clip_show_of_a_bvh_file_draws_its_skeleton_beside_the_retargeted_character(tmp_path):
    from tests.test_dashboard import Recording

    out = tmp_path / "show.rrd"
    result = run_cli("clip", "show", str(GAMES105 / "walk_forward.bvh"), "--save", str(out))
    assert result.returncode == 0, result.stdout + result.stderr
    recording = Recording(out)
    assert recording.rows["/motion/skeleton/joints"] == 100 and recording.rows["/motion/skeleton/bones"] == 100
    assert recording.rows["/motion/clip/head"] > 0
    joints = np.reshape(recording.columns["/motion/skeleton/joints:Points3D:positions"][0], (20, 3))
    pelvis = np.ravel(recording.columns["/motion/clip/pelvis:Transform3D:translation"][0])
    np.testing.assert_allclose(joints[0, :2] - pelvis[:2], [0.0, 1.0], atol=0.05)  # a metre to its left


BAD = {
    "no HIERARCHY": (lambda t: t.replace("HIERARCHY", "HIERARCHX", 1), ":1: expected HIERARCHY"),
    "no MOTION": (lambda t: t.replace("MOTION", "MOTON", 1), "expected MOTION after the hierarchy"),
    "a short frame": (lambda t: t.rsplit(" ", 1)[0] + "\n", "frame 99: expected 63 numbers, got 62"),
    "not a number": (lambda t: t[: t.rindex(" ")] + " x\n", "frame 99: 'x' is not a number"),
    "not finite": (lambda t: t[: t.rindex(" ")] + " nan\n", "frame 99: every value must be finite"),
    "frame count": (lambda t: t.replace("Frames: 100", "Frames: 101"), "Frames: says 101, the file has 100"),
    "channel": (lambda t: t.replace("Xrotation", "Wrotation", 1), "unknown channel 'Wrotation'"),
}


@pytest.mark.parametrize("case", BAD)
def test_a_malformed_bvh_file_exits_2_naming_the_file_and_line_and_writes_no_clip(tmp_path, case):
    change, expected = BAD[case]
    source = tmp_path / "bad.bvh"
    source.write_text(change((GAMES105 / "walk_forward.bvh").read_text()))
    out = tmp_path / "bad.txt"
    result = run_cli("clip", "import", str(source), "-o", str(out))
    printed = " ".join(result.stdout.split())
    assert result.returncode == 2 and expected in printed and f"{source}:" in printed, printed
    assert "Traceback" not in result.stdout + result.stderr and not out.exists()


def test_a_map_that_does_not_fit_exits_2_naming_what_is_missing(tmp_path):
    source = GAMES105 / "walk_forward.bvh"
    cases = {
        "pelvis: RootJoint\n  tail: lHip\n": "the character has no body 'tail'",
        "pelvis: RootJoint\n  right_foot: Toe\n": "the BVH has no joint 'Toe'",
        "torso: lowerback_torso\n": "the character's root body 'pelvis' must be mapped",
    }
    for k, (bodies, expected) in enumerate(cases.items()):
        mapping = tmp_path / f"map{k}.yaml"
        mapping.write_text("bodies:\n  " + bodies)
        out = tmp_path / "x.txt"
        result = run_cli("clip", "import", str(source), "--map", str(mapping), "-o", str(out))
        printed = " ".join(result.stdout.split())
        assert result.returncode == 2 and expected in printed and not out.exists(), printed
    renamed = tmp_path / "renamed.bvh"
    renamed.write_text(source.read_text().replace("lHip", "LeftThigh"))
    result = run_cli("clip", "import", str(renamed), "-o", str(tmp_path / "x.txt"))
    printed = " ".join(result.stdout.split())
    assert result.returncode == 2 and "no built-in map (games105, cmu, lafan1, mixamo)" in printed, printed
    assert "LeftThigh" in printed and "--map MAP.yaml" in printed


def test_a_character_of_ones_own_with_a_joint_map_takes_the_import_as_the_humanoid_does(tmp_path):
    from workers.simulation.motion.character import JOINTS, humanoid_xml

    xml = tmp_path / "me.xml"
    xml.write_text(humanoid_xml())
    joints = ",".join(f"{name}={name}" for name, _ in JOINTS)
    (tmp_path / "own").mkdir()
    own, _ = imported(tmp_path / "own", GAMES105 / "walk_forward.bvh", "--character", str(xml), "--joints", joints)
    ours, _ = imported(tmp_path, GAMES105 / "walk_forward.bvh")
    assert own.read_text() == ours.read_text()


CMU = {
    "RootJoint": "Hips", "lowerback_torso": "Spine1", "torso_head": "Neck1", "{s}Hip": "{Side}UpLeg",
    "{s}Knee": "{Side}Leg", "{s}Ankle": "{Side}Foot", "{s}Shoulder": "{Side}Arm", "{s}Elbow": "{Side}ForeArm",
    "{s}Wrist": "{Side}Hand",
}  # fmt: skip


@pytest.mark.parametrize(
    "skeleton, prefix, scale", [("cmu", "", 1.0), ("lafan1", "", 100.0), ("mixamo", "mixamorig:", 100.0)]
)
def test_a_skeleton_named_as_cmu_s_lafan1_s_or_mixamo_s_is_recognized_and_imports_within_the_targets(
    tmp_path, skeleton, prefix, scale
):
    """GAMES-105's walk with its joints renamed as CMU's BVH conversion, LAFAN1 or Mixamo (the last
    two in centimetres) names them: the built-in map is chosen by the names and fits the skeleton's
    hierarchy."""
    from orchestrator.clips import maps, retarget
    from workers.simulation.motion import character

    names = {}
    for theirs, ours in CMU.items():
        for s, side in (("l", "Left"), ("r", "Right")):
            names[theirs.format(s=s)] = prefix + ours.format(Side=side)
    if skeleton == "mixamo":
        names["lowerback_torso"], names["torso_head"] = prefix + "Spine2", prefix + "Neck"
    if skeleton == "lafan1":
        names["lowerback_torso"], names["torso_head"] = "Spine2", "Head"
    motion = variant(bvh.parse((GAMES105 / "walk_forward.bvh").read_text(), "walk"), scale=scale)
    renamed = bvh.Bvh(
        "renamed",
        tuple(replace(j, name=names.get(j.name, j.name)) for j in motion.joints),
        motion.frame_time,
        motion.motion,
    )
    assert maps.recognize(renamed.names, "renamed") == maps.BUILT_IN[skeleton]
    humanoid = character.build(character.humanoid_xml(), {n: n for n, _ in character.JOINTS}, (), "humanoid")
    body_map = maps.BUILT_IN[skeleton]
    q = retarget.retarget(renamed, humanoid.model, body_map, humanoid.feet, None, slice(None), None).quality
    assert q.mean_error.mean() <= 0.03 and q.max_error.max() <= 0.08 and q.penetration <= 0.01


GYM_HUMANOID = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "humanoid.xml"
GYM_MAP = {
    "torso": "lowerback_torso", "pelvis": "RootJoint", "right_thigh": "rHip", "right_shin": "rKnee",
    "right_foot": "rAnkle", "left_thigh": "lHip", "left_shin": "lKnee", "left_foot": "lAnkle",
    "right_upper_arm": "rShoulder", "right_lower_arm": "rElbow", "left_upper_arm": "lShoulder",
    "left_lower_arm": "lElbow",
}  # fmt: skip


def test_a_character_without_deepmimic_s_skeleton_gets_its_generalized_positions_which_its_task_follows(tmp_path):
    """gymnasium's humanoid (hinge joints only, its root the torso): the import writes a clip of its
    qpos with its joint names, and a tracking task on it, with no joint map, starts in its pose."""
    mapping = tmp_path / "gym.yaml"
    mapping.write_text("bodies:\n" + "".join(f"  {body}: {joint}\n" for body, joint in GYM_MAP.items()))
    clip, printed = imported(
        tmp_path, GAMES105 / "walk_forward.bvh", "--character", str(GYM_HUMANOID), "--map", str(mapping)
    )
    document = json.loads(clip.read_text())
    model = mujoco.MjModel.from_xml_path(str(GYM_HUMANOID))
    assert document["Format"] == "qpos" and document["FPS"] == 100.0
    assert [name for name, _ in document["Joints"]] == [model.joint(j).name for j in range(model.njnt)]
    assert np.shape(document["Frames"]) == (100, model.nq)
    config = {
        "name": "gym-humanoid",
        "algorithm": "mpc",
        "task": {"imitate": str(clip), "reference_init": False, "character": {"xml": str(GYM_HUMANOID)}},
        "policy": {"type": "open_loop", "steps": 4},
        "seeds": [0],
        "budget": {"iterations": 4},
        "params": {"horizon": 0.1, "samples": 4},
    }
    result = run_cli("run", str(write(tmp_path, config)), "--in-process", "--run-dir", str(tmp_path / "run"))
    assert result.returncode == 0 and "finished" in result.stdout, result.stdout + result.stderr
    rows = read_metrics(tmp_path / "run")["c0-s0"]
    assert rows[0]["root_error"] < 0.1 and np.isfinite(rows[-1]["root_error"])
    deepmimic = {**config["task"], "imitate": "walk"}  # a DeepMimic clip needs the joint map
    result = run_cli(
        "run", str(write(tmp_path, {**config, "task": deepmimic})), "--in-process", "--run-dir", str(tmp_path / "x")
    )
    assert result.returncode == 2 and "task.character.joints: a DeepMimic clip needs a joint map" in result.stdout


QPOS = {"Format": "qpos", "Loop": "none", "FPS": 30, "Joints": [["root", "free"], ["knee", "hinge"]]}


@pytest.mark.parametrize(
    "change, expected",
    [
        ({"Format": "bvh"}, "Format must be 'deepmimic' (the default) or 'qpos', got 'bvh'"),
        ({"FPS": 0}, "FPS must be a number above 0"),
        ({"Joints": [["knee", "hinge"], ["root", "free"]]}, "the first, and only the first, must be the root's free"),
        ({"Joints": [["root", "free"], ["knee", "slide"]]}, "Joints must list [NAME, 'free' | 'ball' | 'hinge']"),
        ({"Frames": [[0, 0, 1, 1, 0, 0, 0, 0.5]] * 2 + [[0, 0, 1, 1, 0, 0, 0]]}, "frame 2: expected 8 numbers, got 7"),
        ({"Frames": [[0, 0, 1, 0.1, 0, 0, 0, 0.5]] * 2}, "frame 0: the root quaternion has norm 0.1"),
    ],
)
def test_a_malformed_clip_of_generalized_positions_is_refused_naming_what_is_wrong(change, expected):
    from workers.simulation.motion.clip import ClipError, parse

    document = {**QPOS, "Frames": [[0, 0, 1, 1, 0, 0, 0, 0.5]] * 2, **change}
    with pytest.raises(ClipError, match=re.escape(expected)):
        parse(json.dumps(document), "clip.json")
    parsed = parse(json.dumps({**QPOS, "Frames": [[0, 0, 1, 1, 0, 0, 0, 0.5]] * 3}), "clip.json")
    assert parsed.generalized and parsed.hinges == ("knee",) and parsed.duration == pytest.approx(2 / 30)


def test_frames_and_fps_import_a_stretch_of_the_clip_resampled(tmp_path):
    whole, _ = imported(tmp_path, GAMES105 / "walk_forward.bvh")
    (tmp_path / "part").mkdir()
    part, printed = imported(tmp_path / "part", GAMES105 / "walk_forward.bvh", "--frames", "10:61", "--fps", "25")
    assert "13 frames at 25 fps" in printed  # 0.5 s from frame 10, every 4th frame of 100 fps
    lifted = body_positions(part)[:, :, :2]  # the ground placement may differ in height alone
    np.testing.assert_allclose(lifted, body_positions(whole)[10:61:4, :, :2], atol=0.01)
    for flags, expected in ((("--frames", "5"), "--frames: expected A:B"), (("--fps", "0"), "--fps: expected a rate")):
        result = run_cli("clip", "import", str(GAMES105 / "walk_forward.bvh"), "-o", str(tmp_path / "x.txt"), *flags)
        assert result.returncode == 2 and expected in result.stdout and not (tmp_path / "x.txt").exists()


def test_mangled_bvh_text_is_refused_as_a_bvh_error_never_another_exception():
    """A thousand seeded cuts, insertions, deletions and shuffles of a real file."""
    text = (GAMES105 / "walk_forward.bvh").read_text()
    rng = np.random.default_rng(0)
    pieces = ["{", "}", "\n", "x", " ", "-", "1e999", "JOINT a\n", "End Site\n", "ROOT r\n", "CHANNELS 3 Xrotation\n"]
    for _ in range(1000):
        at = int(rng.integers(len(text)))
        kind = int(rng.integers(4))
        if kind == 0:
            mangled = text[:at]
        elif kind == 1:
            mangled = text[:at] + pieces[int(rng.integers(len(pieces)))] + text[at:]
        elif kind == 2:
            mangled = text[:at] + text[at + int(rng.integers(50)) :]
        else:
            lines = text.split("\n")
            head = lines[: int(rng.integers(1, 60))]
            rng.shuffle(head)
            mangled = "\n".join(head + lines[len(head) :])
        try:
            bvh.parse(mangled, "mangled.bvh")
        except bvh.BvhError as exc:
            assert str(exc).startswith("mangled.bvh:")


def test_a_skeleton_with_no_leg_at_rest_exits_2(tmp_path):
    motion = bvh.parse((GAMES105 / "walk_forward.bvh").read_text(), "walk")
    flat = bvh.Bvh(
        "flat", tuple(replace(j, offset=np.zeros(3)) for j in motion.joints), motion.frame_time, motion.motion
    )
    source = tmp_path / "flat.bvh"
    source.write_text(text_of(flat))
    result = run_cli("clip", "import", str(source), "-o", str(tmp_path / "x.txt"))
    assert result.returncode == 2 and "no leg to scale by" in result.stdout and not (tmp_path / "x.txt").exists()


def test_a_stance_is_a_planted_foot_and_a_swing_skimming_the_floor_is_none():
    """Sliding is measured in the skeleton's stances: its foot near the lowest it gets and slow. A
    swing 8 mm above the floor at 2 m/s (GAMES-105's walk skims the floor so) is no stance, though
    it is within a centimetre of the ground."""
    from orchestrator.clips import retarget

    fps, frames = 100.0, 40
    x = np.concatenate([np.full(15, 0.3), 0.3 + 0.02 * np.arange(1, 11), np.full(15, 0.5 + 0.0005 * np.arange(15))])
    z = np.concatenate([np.zeros(15), np.full(10, 0.008), np.zeros(15)])
    heel = np.stack([x, np.zeros(frames), z], axis=1)
    toe = heel + [0.15, 0.0, 0.02]  # above the heel: the heel is the lowest point throughout
    stance = retarget._stances(np.stack([heel, toe], axis=1), fps)
    assert stance[:15].all() and stance[25:].all()  # planted, and creeping at 5 cm/s still planted
    assert not stance[16:24].any()  # the swing's steps are 2 cm a frame, into and out of the frame
