"""The Rerun dashboard, read back from the files a run leaves: curves, geometry, motion, and one
history across a resume."""

from __future__ import annotations

import socket
from collections import Counter
from pathlib import Path

import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
import yaml
from rerun.chunk import RrdReader

from orchestrator import scene
from tests.conftest import FAST_SWEEP, popen_cli, read_metrics, read_summary, run_cli
from tests.test_resume import metrics_rows, wait_for
from workers.simulation.tasks import Task

SWEEP = {
    **FAST_SWEEP,
    "task": "Hopper-v5",
    "budget": {"iterations": 6},
    "params": {"popsize": 6},
    "sweep": {"grid": {"params.sigma0": [0.3, 0.6]}},
    "dashboard": {"motion_every": 3},
}


class Recording:
    """What one .rrd file holds: its recording id, rows per (entity, timeline set), static entities
    and the components logged on each."""

    def __init__(self, path: Path):
        reader = RrdReader(path)
        [store] = reader.recordings()
        self.recording_id = store.recording_id
        self.rows: Counter = Counter()
        self.static: dict[str, set[str]] = {}
        self.static_values: dict[str, list] = {}  # entity:component -> the values logged
        self.columns: dict[str, list] = {}
        for chunk in reader.stream():
            if chunk.is_static:
                batch = chunk.to_record_batch()
                self.static.setdefault(chunk.entity_path, set()).update(batch.schema.names)
                for name in batch.schema.names:
                    self.static_values[f"{chunk.entity_path}:{name}"] = batch.column(name).to_pylist()
            else:
                self.rows[chunk.entity_path] += chunk.num_rows
                batch = chunk.to_record_batch()
                for name in batch.schema.names:
                    if name == "log_time" or name.startswith("rerun.controls"):
                        continue  # wall-clock and row ids: nothing to assert
                    column = batch.column(name)
                    if pa.types.is_temporal(column.type):
                        column = column.cast(pa.int64())  # durations in nanoseconds
                    self.columns.setdefault(f"{chunk.entity_path}:{name}", []).extend(column.to_pylist())


def write(tmp_path: Path, **changes) -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump({**SWEEP, **changes}, sort_keys=False))
    return path


def test_a_run_records_curves_per_trial_and_configuration_and_the_motion_of_its_best_policies(tmp_path):
    result = run_cli("run", str(write(tmp_path)), "--workers", "2", "--run-dir", str(tmp_path / "run"))
    assert result.returncode == 0, result.stdout + result.stderr
    folder = tmp_path / "run" / "dashboard"
    curves, motion = Recording(folder / "curves-0.rrd"), Recording(folder / "motion-0.rrd")
    assert curves.recording_id != motion.recording_id
    trials = ["c0-s0", "c0-s1", "c1-s0", "c1-s1"]
    for trial in trials:
        for entity in ("returns", "internals"):
            assert curves.rows[f"/trials/{entity}/{trial}"] == 6, curves.rows
        assert curves.columns[f"/trials/returns/{trial}:iteration"] == [1, 2, 3, 4, 5, 6]
    for config in ("c0", "c1"):
        assert curves.rows[f"/configs/best/{config}"] == curves.rows[f"/configs/mean/{config}"] == 6
    metrics = read_metrics(tmp_path / "run")
    best = [
        max(metrics[t][-1]["best_return"] for t in ("c0-s0", "c0-s1")),
        min(metrics[t][-1]["best_return"] for t in ("c0-s0", "c0-s1")),
    ]
    [last] = curves.columns["/configs/best/c0:Scalars:scalars"][-1:]
    assert last[1:] == [best[1], best[0]]  # min and max over the seeds at the last iteration

    model = Task("Hopper-v5").env.model
    bodies = [model.body(b).name for b in range(1, model.nbody)]
    for trial in trials:
        geoms = [path for path in motion.static if path.startswith(f"/motion/{trial}/") and path.count("/") == 4]
        assert len(geoms) == model.ngeom, geoms  # every geom, floor included, each with its shape
        assert all(any(c.startswith(("Capsules3D:", "Boxes3D:")) for c in motion.static[g]) for g in geoms)
        # Motions at iterations 3 and 6: one transform per body per recorded frame.
        frames = {motion.rows[f"/motion/{trial}/{body}"] for body in bodies}
        assert len(frames) == 1 and frames.pop() > 2
    logs = motion.columns["/motion/log:TextLog:text"]
    assert sorted(text[0].split(":")[0] for text in logs) == sorted(
        f"{t} iteration {i}" for t in trials for i in (3, 6)
    )


def test_every_internal_an_algorithm_declares_is_plotted_once_per_iteration(tmp_path):
    """PPO's losses, KL, clip fraction and explained variance, and its eval_return with the returns."""
    from tests.test_resume import PPO

    sweep = {**PPO, "budget": {"iterations": 2}, "params": {**PPO["params"], "eval_every": 2}}
    path = tmp_path / "ppo.yaml"
    path.write_text(yaml.safe_dump(sweep))
    result = run_cli("run", str(path), "--in-process", "--run-dir", str(tmp_path / "run"))
    assert result.returncode == 0, result.stdout + result.stderr
    curves = Recording(tmp_path / "run" / "dashboard" / "curves-0.rrd")
    internals = curves.columns["/trials/internals/c0-s0:Scalars:scalars"]
    assert curves.columns["/trials/internals/c0-s0:iteration"] == [1, 2]
    rows = read_metrics(tmp_path / "run")["c0-s0"]
    declared = ["policy_loss", "value_loss", "entropy_loss", "approx_kl", "clip_fraction", "explained_variance"]
    assert internals == [[pytest.approx(row[key]) for key in declared] for row in rows]
    returns = curves.columns["/trials/returns/c0-s0:Scalars:scalars"]
    assert [r[2] for r in returns[1::2]] == [pytest.approx(row["eval_return"]) for row in rows[1::2]]


def test_motion_does_not_change_a_trial_s_numbers(tmp_path):
    for every in (0, 1):
        run_dir = tmp_path / f"every{every}"
        path = write(tmp_path, dashboard={"motion_every": every}, sweep={})
        assert run_cli("run", str(path), "--in-process", "--run-dir", str(run_dir)).returncode == 0
    assert read_metrics(tmp_path / "every0") == read_metrics(tmp_path / "every1")
    assert read_summary(tmp_path / "every0") == read_summary(tmp_path / "every1")
    assert Recording(tmp_path / "every1" / "dashboard" / "motion-0.rrd").rows["/motion/log"] == 12
    assert "/motion/log" not in Recording(tmp_path / "every0" / "dashboard" / "motion-0.rrd").rows


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the part a kill -9 cut short
def test_a_resumed_run_continues_the_same_recordings_in_new_parts(tmp_path):
    path = write(tmp_path, budget={"iterations": 40}, sweep={}, seeds=[0], checkpoint={"every": 5})
    run_dir = tmp_path / "run"
    proc = popen_cli("run", str(path), "--workers", "2", "--run-dir", str(run_dir))
    wait_for(lambda: metrics_rows(run_dir) >= 12, proc)
    proc.kill()
    proc.wait()
    result = run_cli("resume", str(run_dir), "--workers", "2")
    assert result.returncode == 0, result.stdout + result.stderr
    folder = run_dir / "dashboard"
    parts = [Recording(folder / f"curves-{i}.rrd") for i in (0, 1)]
    motions = [Recording(folder / f"motion-{i}.rrd") for i in (0, 1)]
    assert parts[0].recording_id == parts[1].recording_id and motions[0].recording_id == motions[1].recording_id
    # A kill -9 leaves the first part readable up to its last flush; the resume logs again what
    # its checkpoint holds, so the second part has every iteration.
    first = set(parts[0].columns.get("/trials/returns/c0-s0:iteration", []))
    assert set(parts[1].columns["/trials/returns/c0-s0:iteration"]) == set(range(1, 41)) >= first
    assert set(parts[1].columns["/configs/best/c0:iteration"]) == set(range(1, 41))


MJCF = """
<mujoco>
  <asset><mesh name="tetra" vertex="0 0 0  1 0 0  0 1 0  0 0 1"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1"/>
    <body name="thing" pos="0 0 1">
      <freejoint/>
      <geom type="box" size=".1 .2 .3"/>
      <geom type="capsule" size=".1 .2" pos="1 0 0"/>
      <geom type="sphere" size=".1" pos="2 0 0"/>
      <geom type="cylinder" size=".1 .2" pos="3 0 0"/>
      <geom type="ellipsoid" size=".1 .2 .3" pos="4 0 0"/>
      <geom type="mesh" mesh="tetra" pos="5 0 0"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_every_geom_type_is_drawn_and_bodies_move_per_frame(tmp_path):
    model = mujoco.MjModel.from_xml_string(MJCF)
    data = mujoco.MjData(model)
    rec = rr.RecordingStream("test", recording_id="scene")
    rec.set_sinks(rr.FileSink(tmp_path / "scene.rrd"))
    assert scene.log_geometry(rec, "motion/t", model) == model.ngeom == 7
    frames = []
    for _ in range(5):
        mujoco.mj_step(model, data)
        frames.append((data.xpos.copy(), data.xquat.copy()))
    xpos, xquat = (np.stack(parts) for parts in zip(*frames))
    scene.log_motion(rec, "motion/t", model, np.arange(5) * model.opt.timestep, xpos, xquat)
    rec.flush(timeout_sec=10)
    rec.disconnect()
    recording = Recording(tmp_path / "scene.rrd")
    kinds = Counter(
        column.split(":")[0]
        for components in recording.static.values()
        for column in components
        if column.endswith((":half_sizes", ":lengths", ":vertex_positions"))
    )
    assert kinds == {"Boxes3D": 2, "Capsules3D": 1, "Cylinders3D": 1, "Ellipsoids3D": 2, "Mesh3D": 1}, kinds
    assert recording.rows == {"/motion/t/thing": 5}  # the world body does not move
    translations = recording.columns["/motion/t/thing:Transform3D:translation"]
    assert np.allclose(np.reshape(translations, (5, 3)), xpos[:, 1])  # stored as float32


def test_replay_rolls_out_a_saved_policy_and_records_its_motion(tmp_path):
    run_dir = tmp_path / "run"
    path = write(tmp_path, sweep={}, seeds=[0])
    assert run_cli("run", str(path), "--in-process", "--run-dir", str(run_dir)).returncode == 0
    for iteration in (None, 3):
        out = tmp_path / f"replay-{iteration}.rrd"
        flags = [] if iteration is None else ["--iteration", str(iteration)]
        result = run_cli("replay", str(run_dir), "--trial", "c0-s0", *flags, "--save", str(out))
        assert result.returncode == 0 and "return" in result.stdout, result.stdout + result.stderr
        recording = Recording(out)
        steps = int(result.stdout.split(" steps")[0].rsplit(" ", 1)[1])
        assert recording.rows["/motion/c0-s0/torso"] == steps + 1  # the reset pose, then one per step
        assert len([p for p in recording.static if p.count("/") == 4]) == Task("Hopper-v5").env.model.ngeom
    missing = run_cli("replay", str(run_dir), "--trial", "c0-s0", "--iteration", "4", "--save", str(out))
    assert missing.returncode == 2 and "kept: [3, 6]" in missing.stdout, missing.stdout
    assert run_cli("replay", str(run_dir), "--trial", "c7-s0", "--save", str(out)).returncode == 2
    assert run_cli("dashboard", str(tmp_path)).returncode == 2  # no recordings there


def test_a_taken_web_viewer_port_is_refused_before_the_run_starts(tmp_path):
    with socket.socket() as taken:
        taken.bind(("0.0.0.0", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = run_cli("run", str(write(tmp_path)), "--serve-web", str(port), "--run-dir", str(tmp_path / "run"))
    assert result.returncode == 2 and f"port {port} is not free" in result.stdout, result.stdout + result.stderr
    assert not (tmp_path / "run").exists()
