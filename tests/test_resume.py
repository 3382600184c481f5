"""Resume anything: kill -9 or Ctrl-C at any point, resume, and get the files of a run that never
stopped; extend finished runs; one coordinator per run directory; no orphan workers."""

from __future__ import annotations

import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
import zenoh

from orchestrator import local_workers, sweep
from orchestrator.coordinator import free_loopback_endpoint
from orchestrator.loop import RunLoop
from orchestrator.rundir import RunDir
from orchestrator.scheduler import Scheduler
from orchestrator.sweep_schema import CheckpointSpec
from orchestrator.trials import Trial
from tests.conftest import (
    FAST_SWEEP,
    ROOT,
    numerics_key,
    popen_cli,
    pose_as_worker,
    read_metrics,
    read_summary,
    recorded,
    run_cli,
)
from workers.contract import keys

# PPO's throughput fields differ between any two runs; everything else must not.
THROUGHPUT = ("update_fps",)
CMA = {**FAST_SWEEP, "budget": {"iterations": 24}, "checkpoint": {"every": 3}}
PPO = {
    "name": "ppo",
    "algorithm": "ppo",
    "task": "InvertedPendulum-v5",
    "policy": {"type": "mlp", "hidden": [16]},
    "seeds": [0],
    "budget": {"iterations": 8},
    "params": {"frames_per_batch": 256, "num_envs": 2, "epochs": 2},
    "checkpoint": {"every": 3},
}


def write(tmp_path: Path, base: dict, name: str = "sweep.yaml", **changes) -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({**base, **changes}, sort_keys=False))
    return path


def rows_of(run_dir: Path) -> dict[str, list[dict]]:
    return {
        trial: [{k: v for k, v in row.items() if k not in THROUGHPUT} for row in rows]
        for trial, rows in read_metrics(run_dir).items()
    }


def assert_same_results(run_dir: Path, reference: Path) -> None:
    assert rows_of(run_dir) == rows_of(reference)
    assert read_summary(run_dir) == read_summary(reference)
    for trial in (reference / "trials").iterdir():
        for name in ("best_policy.npz", "latest_policy.npz"):
            if (trial / name).exists():
                a, b = np.load(trial / name), np.load(run_dir / "trials" / trial.name / name)
                assert set(a) == set(b) and all(np.array_equal(a[k], b[k]) for k in a), (trial.name, name)


def wait_for(predicate, proc: subprocess.Popen, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if proc.poll() is not None:
            raise AssertionError(f"the coordinator ended first:\n{proc.stdout.read()}")
        if time.monotonic() > deadline:
            raise AssertionError("timed out")
        time.sleep(0.01)


def metrics_rows(run_dir: Path, trial: str = "c0-s0") -> int:
    path = run_dir / "trials" / trial / "metrics.jsonl"
    return len(path.read_text().splitlines()) if path.exists() else 0


def checkpoint_written(run_dir: Path, iteration: int, trial: str = "c0-s0") -> bool:
    return (run_dir / "trials" / trial / "checkpoints" / f"{iteration:08d}.ckpt").exists()


def children(pid: int) -> list[int]:
    return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


def gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"  # a zombie has exited
    except FileNotFoundError:
        return True


def killed_and_resumed(path: Path, run_dir: Path, kill_points: list, workers: int = 2) -> tuple[int, str]:
    """Run the sweep on `workers` workers, kill -9 the coordinator at each point and resume it; the
    last resume's exit code and output."""
    proc = popen_cli("run", str(path), "--workers", str(workers), "--run-dir", str(run_dir))
    for point in kill_points:
        wait_for(point, proc)
        proc.kill()
        proc.wait()
        proc = popen_cli("resume", str(run_dir), "--workers", str(workers))
    output, _ = proc.communicate(timeout=240)
    return proc.returncode, output


@pytest.mark.parametrize("base", [CMA, PPO], ids=["cma_es", "ppo"])
def test_kill_9_at_several_points_then_resume_gives_the_same_files(tmp_path, base):
    path = write(tmp_path, base)
    reference = tmp_path / "reference"
    result = run_cli("run", str(path), "--in-process", "--run-dir", str(reference))
    assert result.returncode == 0, result.stdout + result.stderr

    run_dir = tmp_path / "killed"
    kill_points = [
        lambda: metrics_rows(run_dir) >= 2,  # before the first checkpoint: the trial restarts
        lambda: checkpoint_written(run_dir, 3),  # just as a checkpoint lands
        lambda: metrics_rows(run_dir) >= 5,  # mid-way between two checkpoints
    ]
    returncode, output = killed_and_resumed(path, run_dir, kill_points)
    assert returncode == 0, output
    assert_same_results(run_dir, reference)


def test_ctrl_c_checkpoints_and_exits_then_resume_finishes_the_same(tmp_path):
    path = write(tmp_path, CMA, checkpoint={"every": 100})  # only the interrupt writes one
    reference = tmp_path / "reference"
    assert run_cli("run", str(path), "--in-process", "--run-dir", str(reference)).returncode == 0

    run_dir = tmp_path / "run"
    proc = popen_cli("run", str(path), "--workers", "2", "--run-dir", str(run_dir))
    wait_for(lambda: metrics_rows(run_dir) >= 4, proc)
    proc.send_signal(signal.SIGINT)
    started = time.monotonic()
    output, _ = proc.communicate(timeout=30)
    assert proc.returncode == 130 and time.monotonic() - started < 10, output
    assert "interrupted by SIGINT" in output and f"choreograph resume {run_dir}" in output
    for trial in ("c0-s0", "c0-s1"):  # each trial's last completed iteration is checkpointed
        assert checkpoint_written(run_dir, metrics_rows(run_dir, trial), trial)
    status = run_cli("status", str(run_dir))
    assert status.returncode == 0 and "interrupted (resumable from iteration" in status.stdout, status.stdout

    proc = popen_cli("resume", str(run_dir), "--workers", "2")
    wait_for(lambda: metrics_rows(run_dir) >= 12, proc)
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.2)  # two signals in a row can reach Python's handler as one
    proc.send_signal(signal.SIGTERM)  # a second signal: out at once, what is checkpointed resumes
    proc.wait(timeout=10)
    # 143 from our handler; -15 when the first stop was already done and the interpreter, shutting
    # down, had put the default handler back.
    assert proc.returncode in (128 + signal.SIGTERM, -signal.SIGTERM)
    result = run_cli("resume", str(run_dir), "--workers", "2")
    assert result.returncode == 0, result.stdout + result.stderr
    assert_same_results(run_dir, reference)


def test_a_damaged_newest_checkpoint_falls_back_to_the_one_before_with_a_warning(tmp_path):
    path = write(tmp_path, CMA, budget={"iterations": 9})
    reference = tmp_path / "reference"
    assert run_cli("run", str(path), "--in-process", "--run-dir", str(reference)).returncode == 0
    run_dir = tmp_path / "run"
    assert run_cli("run", str(path), "--in-process", "--run-dir", str(run_dir)).returncode == 0
    folder = run_dir / "trials" / "c0-s0" / "checkpoints"
    newest = folder / "00000009.ckpt"
    data = bytearray(newest.read_bytes())
    data[len(data) // 2] ^= 0xFF
    newest.write_bytes(bytes(data))
    (folder / "00000006.ckpt").write_bytes((folder / "00000006.ckpt").read_bytes()[:-100])  # torn write
    (folder / ".00000012.ckpt.tmp").write_bytes(b"CHORCKPT half")  # a write that never finished

    result = run_cli("resume", str(run_dir), "--in-process")
    assert result.returncode == 0, result.stdout + result.stderr
    warnings = " ".join(result.stdout.split())
    assert f"{newest}: damaged checkpoint skipped (checksum mismatch" in warnings, result.stdout
    assert "00000006.ckpt: damaged checkpoint skipped" in warnings
    assert_same_results(run_dir, reference)  # c0-s0 ran iterations 4-9 again


def test_one_coordinator_per_run_directory_and_no_orphans_after_kill_9(tmp_path):
    path = write(tmp_path, CMA, task="Swimmer-v5", budget={"iterations": 400})  # a task pycma does not stop early
    run_dir = tmp_path / "run"
    proc = popen_cli("run", str(path), "--workers", "2", "--run-dir", str(run_dir))
    wait_for(lambda: metrics_rows(run_dir) >= 2, proc)
    for attempt in (["resume", str(run_dir)], ["run", str(path), "--run-dir", str(run_dir)]):
        busy = run_cli(*attempt, "--workers", "0")
        assert busy.returncode == 2, busy.stdout + busy.stderr
        assert f"in use by a live coordinator (pid {proc.pid} on" in " ".join(busy.stdout.split())
    status = run_cli("status", str(run_dir))
    assert f"coordinator: pid {proc.pid}" in status.stdout and "running" in status.stdout

    workers = children(proc.pid)
    assert len(workers) == 2
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 5
    while not all(gone(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert all(gone(pid) for pid in workers), "local workers outlived their coordinator"

    # The dead coordinator's lock does not block the next one.
    proc = popen_cli("resume", str(run_dir), "--workers", "1")
    try:
        wait_for(lambda: metrics_rows(run_dir) >= 8, proc)
    finally:
        proc.kill()
        proc.wait()


def test_external_workers_outlive_a_killed_coordinator_and_serve_the_resumed_run(tmp_path):
    path = write(tmp_path, CMA, budget={"iterations": 15})
    reference = tmp_path / "reference"
    assert run_cli("run", str(path), "--in-process", "--run-dir", str(reference)).returncode == 0
    endpoint = free_loopback_endpoint()
    run_dir = tmp_path / "run"
    worker = popen_cli("worker", "--connect", endpoint, "--procs", "1")
    late = None
    try:
        proc = popen_cli("run", str(path), "--workers", "0", "--listen", endpoint, "--run-dir", str(run_dir))
        wait_for(lambda: metrics_rows(run_dir) >= 5, proc)
        proc.kill()
        proc.wait()
        assert worker.poll() is None
        # ... and one more joins the resumed run midway.
        proc = popen_cli("resume", str(run_dir), "--workers", "0", "--listen", endpoint)
        wait_for(lambda: metrics_rows(run_dir) >= 8, proc)
        late = popen_cli("worker", "--connect", endpoint, "--procs", "1")
        output, _ = proc.communicate(timeout=120)
        assert proc.returncode == 0, output
        assert "joined (2 connected)" in output, output
    finally:
        for supervisor in (worker, late):
            if supervisor is not None:
                supervisor.send_signal(signal.SIGTERM)
                supervisor.wait(timeout=20)
    assert_same_results(run_dir, reference)


def test_extending_the_budget_and_the_seeds_equals_the_longer_run_from_the_start(tmp_path):
    long = write(tmp_path, CMA, "long.yaml", seeds=[0, 1, 2], budget={"iterations": 10})
    short = write(tmp_path, CMA, "short.yaml", seeds=[0, 1], budget={"iterations": 6})
    assert run_cli("run", str(long), "--in-process", "--run-dir", str(tmp_path / "long")).returncode == 0
    assert run_cli("run", str(short), "--in-process", "--run-dir", str(tmp_path / "short")).returncode == 0
    result = run_cli("resume", str(tmp_path / "short"), "-o", "budget.iterations=10", "--add-seeds", "2")
    assert result.returncode == 0, result.stdout + result.stderr
    assert_same_results(tmp_path / "short", tmp_path / "long")
    assert yaml.safe_load((tmp_path / "short" / "sweep.yaml").read_text())["seeds"] == [0, 1, 2]


def test_ppo_extends_only_where_the_longer_run_would_have_the_same_numbers(tmp_path):
    annealed = write(tmp_path, PPO, "annealed.yaml", budget={"iterations": 3})
    assert run_cli("run", str(annealed), "--in-process", "--run-dir", str(tmp_path / "a")).returncode == 0
    refused = run_cli("resume", str(tmp_path / "a"), "-o", "budget.iterations=5")
    assert refused.returncode == 2 and "params.anneal_lr anneals the learning rate" in refused.stdout, refused.stdout

    params = {**PPO["params"], "anneal_lr": False}
    long = write(tmp_path, PPO, "long.yaml", params=params, budget={"iterations": 5})
    short = write(tmp_path, PPO, "short.yaml", params=params, budget={"iterations": 3})
    assert run_cli("run", str(long), "--in-process", "--run-dir", str(tmp_path / "long")).returncode == 0
    assert run_cli("run", str(short), "--in-process", "--run-dir", str(tmp_path / "short")).returncode == 0
    result = run_cli("resume", str(tmp_path / "short"), "-o", "budget.iterations=5", "--in-process")
    assert result.returncode == 0, result.stdout + result.stderr
    assert_same_results(tmp_path / "short", tmp_path / "long")


def test_resume_refuses_what_it_cannot_honour_with_exit_2(tmp_path):
    run_dir = tmp_path / "run"
    assert (
        run_cli(
            "run", str(write(tmp_path, CMA, budget={"iterations": 6})), "--in-process", "--run-dir", str(run_dir)
        ).returncode
        == 0
    )
    cases = {
        ("-o", "params.sigma0=1.0"): "can change only budget.*, checkpoint.*, dashboard.* and verify.*",
        ("-o", "budget.iterations=3"): "a budget can only grow on resume",
        ("--add-seeds", "1,2"): "seed 1 is already in the run",
        ("--add-seeds", "x"): "expected non-negative integers",
        ("-o", "checkpoint.keep=1"): "checkpoint.keep",
    }
    files = [run_dir / "sweep.yaml", *(run_dir / "trials").glob("*/*.*")]
    before = {path: path.stat().st_mtime_ns for path in files}
    for flags, message in cases.items():
        result = run_cli("resume", str(run_dir), *flags)
        assert result.returncode == 2 and message in " ".join(result.stdout.split()), (flags, result.stdout)
        assert "Traceback" not in result.stdout + result.stderr
    assert run_cli("resume", str(tmp_path)).returncode == 2  # not a run directory
    assert {path: path.stat().st_mtime_ns for path in files} == before  # a refused resume writes nothing

    forged = run_dir / "trials" / "c0-s0" / "checkpoints" / "00000006.ckpt"
    other = tmp_path / "other"
    assert (
        run_cli("run", str(write(tmp_path, PPO, "ppo.yaml")), "--in-process", "--run-dir", str(other)).returncode == 0
    )
    forged.write_bytes((other / "trials" / "c0-s0" / "checkpoints" / "00000008.ckpt").read_bytes())
    forged.rename(forged.with_name("00000008.ckpt"))
    result = run_cli("resume", str(run_dir))
    assert result.returncode == 2 and "written for another config" in " ".join(result.stdout.split()), result.stdout


def test_a_job_that_crashes_every_worker_it_reaches_fails_its_trial(sweep_file, tmp_path):
    """Peers that die whenever they get a job, respawned as soon as they die: the job runs out of
    attempts instead of looping."""
    endpoint = free_loopback_endpoint()
    coordinator = zenoh.open(keys.config("peer", listen=[endpoint]))
    crasher = (
        "import os, time, zenoh\n"
        "from workers.contract import keys\n"
        f"s = zenoh.open(keys.config('client', connect=['{endpoint}']))\n"
        "name, parent = f'crasher{os.getpid()}', os.getppid()\n"
        "worker = f'{name}-{s.zid()}'\n"
        "q = s.declare_queryable(keys.job_key('choreograph', worker), lambda query: os._exit(3))\n"
        "t = s.liveliness().declare_token(keys.worker_token('choreograph', worker))\n"
        "while os.getppid() == parent:\n"
        "    time.sleep(0.1)\n"
    )
    respawn = f"import subprocess, sys\nwhile True:\n    subprocess.run([sys.executable, '-c', {crasher!r}])\n"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    supervisor = subprocess.Popen([sys.executable, "-c", respawn], env=env)
    trial = Trial(sweep.load(sweep_file(seeds=[0])).trials[0], 0)
    rundir = RunDir.create(tmp_path / "run", {})
    try:
        RunLoop([trial]).run(Scheduler(coordinator, max_attempts=2), rundir, CheckpointSpec())
    finally:
        supervisor.kill()  # first: its crasher then exits, and no new one tries to connect
        supervisor.wait()
        rundir.close()
        coordinator.close()
    [row] = read_summary(tmp_path / "run")
    assert row["status"] == "failed" and "gave up after 2 attempts" in row["reason"], row
    assert row["iterations"] == 0


def test_a_worker_that_hangs_on_its_jobs_is_timed_out_and_the_numbers_stay_the_same(sweep_file, tmp_path, capfd):
    """A peer that takes jobs and never answers, while its lease stays alive: only the job
    timeout notices it, and says so (Zenoh's timeout is no reply from another sender)."""
    path = sweep_file(seeds=[0])
    reference = run_cli("run", str(path), "--in-process", "--run-dir", str(tmp_path / "reference"))
    assert reference.returncode == 0, reference.stdout + reference.stderr

    endpoint = free_loopback_endpoint()
    coordinator = zenoh.open(keys.config("peer", listen=[endpoint]))
    hanger = zenoh.open(keys.config("client", connect=[endpoint]))
    held = []  # queries kept open, never answered
    queryable, token = pose_as_worker(hanger, "hanger", held.append)
    procs = local_workers.spawn(1, [endpoint], namespace=keys.DEFAULT_NAMESPACE, wait_s=30)
    scheduler = Scheduler(coordinator, job_timeout_s=2.0)
    while scheduler.workers < 2:
        scheduler.wait(0.1)
    trials = [Trial(spec, i) for i, spec in enumerate(sweep.load(path).trials)]
    rundir = RunDir.create(tmp_path / "run", {})
    try:
        RunLoop(trials).run(scheduler, rundir, CheckpointSpec())
    finally:
        rundir.close()
        local_workers.stop(procs)
        token.undeclare()
        queryable.undeclare()
        hanger.close()
        coordinator.close()
    assert held, "the hanging peer got no job"
    said = capfd.readouterr().err
    assert "(Timeout); sent again" in said and "from another sender" not in said, said
    assert read_metrics(tmp_path / "run") == read_metrics(tmp_path / "reference")
    assert read_summary(tmp_path / "run") == read_summary(tmp_path / "reference")


DATA = Path(__file__).parent / "data" / "v1"


@pytest.mark.parametrize("name, iterations", [("cma", 6), ("ppo", 3)])
def test_a_run_directory_of_the_previous_release_resumes_and_continues_exactly(tmp_path, name, iterations):
    """Written before the algorithm seam (checkpoint format 1): it loads, and its extension equals
    the longer run of the previous release."""
    run_dir, folder = tmp_path / "run", recorded(DATA)
    shutil.copytree(folder / f"{name}-run", run_dir)
    result = run_cli("resume", str(run_dir), "-o", f"budget.iterations={iterations}", "--in-process")
    assert result.returncode == 0, result.stdout + result.stderr
    drop = ("elapsed_s", "wall_time", "update_fps", "eval_return")
    expected = [
        json.loads(line) for line in (folder / f"{name}-{iterations}-iterations.jsonl").read_text().splitlines()
    ]
    got = [json.loads(line) for line in (run_dir / "trials" / "c0-s0" / "metrics.jsonl").read_text().splitlines()]
    assert [{k: v for k, v in r.items() if k not in drop} for r in got] == [
        {k: v for k, v in r.items() if k not in drop} for r in expected
    ], f"against {folder.relative_to(ROOT)}; this machine's numerics are {numerics_key()}"


def test_a_checkpoint_of_another_format_version_is_refused_naming_it(tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(DATA / "cma-run", run_dir)
    newest = run_dir / "trials" / "c0-s0" / "checkpoints" / "00000004.ckpt"
    data = bytearray(newest.read_bytes())
    data[8:10] = struct.pack("<H", 7)
    newest.write_bytes(bytes(data))
    before = (run_dir / "trials" / "c0-s0" / "metrics.jsonl").read_bytes()
    result = run_cli("resume", str(run_dir), "--in-process")
    message = " ".join(result.stdout.split())
    assert result.returncode == 2 and "checkpoint format version 7; this choreograph reads 1" in message, message
    assert (run_dir / "trials" / "c0-s0" / "metrics.jsonl").read_bytes() == before


def test_an_algorithm_that_says_why_ends_its_trial_early_and_status_shows_why(sweep_file, tmp_path):
    """CMA-ES ends where pycma's own termination criteria say so (here: all candidates balance the
    pendulum for the whole episode, so the fitness is flat)."""
    run_dir = tmp_path / "run"
    path = sweep_file(seeds=[0], budget={"iterations": 40}, dashboard={"motion_every": 0})
    result = run_cli("run", str(path), "--in-process", "--run-dir", str(run_dir))
    assert result.returncode == 0, result.stdout + result.stderr
    [row] = read_summary(run_dir)
    assert row["status"] == "stopped" and row["reason"] == "pycma: tolflatfitness=1", row
    assert row["iterations"] == metrics_rows(run_dir) < 40 and row["checkpoint"] == row["iterations"]
    status = run_cli("status", str(run_dir))
    assert "stopped: pycma: tolflatfitness=1" in status.stdout, status.stdout
    again = run_cli("resume", str(run_dir), "-o", "budget.iterations=50", "--in-process")
    assert again.returncode == 0 and "resuming 0 of 1 trials" in again.stdout, again.stdout
    assert read_summary(run_dir) == [row]
