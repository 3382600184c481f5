"""Which workers get jobs: those of the run's namespace whose versions and physics equal the
coordinator's; others only with --allow-mixed-versions, which the run records."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import mujoco

from orchestrator import local_workers
from orchestrator.coordinator import free_loopback_endpoint
from orchestrator.scheduler import spot_checked
from tests.conftest import ROOT, popen_cli, read_metrics, read_summary, run_cli

# A real worker process that lies about itself (its MuJoCo version, or its physics), or not at all,
# and counts the jobs it is given.
FAKER = """
import sys
from workers.simulation.threads import pin_single_thread
pin_single_thread()
import mujoco
import workers.simulation.environment as environment
import workers.worker as worker

lie, jobs_file, endpoint = sys.argv[1:4]
if lie == "mujoco":
    mujoco.__version__ = "3.1.0"
elif lie == "physics":
    true_fingerprint = environment.fingerprint
    environment.fingerprint = lambda spec: true_fingerprint(spec).model_copy(update={"digest": "0" * 64})
handle = worker.JobRunner.handle

def counted(self, payload):
    with open(jobs_file, "a") as f:
        f.write("job\\n")
    return handle(self, payload)

worker.JobRunner.handle = counted
worker.serve([endpoint], namespace="lab", wait_s=30)
"""


def _script(code: str, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    """A worker of the tests' own making, from this checkout."""
    return subprocess.Popen(
        [sys.executable, "-c", code, *args], env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    )


def _run(path, run_dir, endpoint: str, *flags: str) -> subprocess.Popen:
    return popen_cli(
        "run",
        str(path),
        "--workers",
        "0",
        "--listen",
        endpoint,
        "--namespace",
        "lab",
        "--run-dir",
        str(run_dir),
        *flags,
    )


def _finished_by_honest_workers(
    coordinator: subprocess.Popen, needle: str, times: int, endpoint: str, namespace: str, count: int, others: list
) -> str:
    """The coordinator's whole output, `count` honest workers started once it has said `needle`
    `times` times; the workers and `others` stopped after."""
    seen, honest = [], []
    assert coordinator.stdout is not None
    try:
        for line in coordinator.stdout:
            seen.append(line)
            if "".join(seen).count(needle) >= times:
                break
        honest = local_workers.spawn(count, [endpoint], namespace=namespace, wait_s=30)
        return "".join(seen) + coordinator.communicate(timeout=120)[0]
    finally:
        local_workers.stop(others + honest)


def test_workers_of_other_versions_physics_or_namespace_get_no_job(sweep_file, tmp_path):
    path = sweep_file(seeds=[0])
    endpoint, run_dir = free_loopback_endpoint(), tmp_path / "run"
    coordinator = _run(path, run_dir, endpoint)
    fakers = [_script(FAKER, lie, str(tmp_path / f"{lie}.jobs"), endpoint) for lie in ("mujoco", "physics")]
    # Honest, with every version equal, but its BLAS kernels those of a CPU of 2004 (SSE3), which
    # no machine picks by itself: its linear policies compute other bits.
    fakers.append(_script(FAKER, "none", str(tmp_path / "none.jobs"), endpoint, env={"OPENBLAS_CORETYPE": "Prescott"}))
    elsewhere = local_workers.spawn(1, [endpoint], namespace="choreograph", wait_s=30)  # another run's namespace
    output = _finished_by_honest_workers(coordinator, "gets no job", 3, endpoint, "lab", 1, fakers + elsewhere)
    assert coordinator.returncode == 0, output
    assert f"mujoco 3.1.0 (here {mujoco.__version__})" in output, output
    assert "the physics of InvertedPendulum-v5" in output, output
    assert output.count("its numerics") == 1, output
    assert output.count("gets no job") == 3 and output.count("joined (") == 1, output
    assert not any((tmp_path / f"{lie}.jobs").exists() for lie in ("mujoco", "physics", "none"))
    assert not (run_dir / "workers.jsonl").exists()


def test_allow_mixed_versions_lets_them_in_and_the_run_records_it(sweep_file, tmp_path):
    path = sweep_file(seeds=[0])
    endpoint, run_dir = free_loopback_endpoint(), tmp_path / "run"
    coordinator = _run(path, run_dir, endpoint, "--allow-mixed-versions")
    faker = _script(FAKER, "mujoco", str(tmp_path / "mujoco.jobs"), endpoint)
    try:
        output = coordinator.communicate(timeout=120)[0]
    finally:
        local_workers.stop([faker])
    assert coordinator.returncode == 0, output
    assert "differs: mujoco 3.1.0" in output and "let in" in output, output
    assert (tmp_path / "mujoco.jobs").read_text().count("job") > 0
    [row] = [json.loads(line) for line in (run_dir / "workers.jsonl").read_text().splitlines()]
    assert row["event"] == "mixed versions" and row["details"] == [f"mujoco 3.1.0 (here {mujoco.__version__})"]
    status = run_cli("status", str(run_dir))
    assert "may depend on which worker ran what" in " ".join(status.stdout.split()), status.stdout


# A real worker process that adds 1 to the returns of every second evaluation job it runs.
CHEATER = """
import sys
from workers.simulation.threads import pin_single_thread
pin_single_thread()
import workers.worker as worker

run, ran = worker.JobRunner.run, []

def altered(self, job):
    reply = run(self, job)
    if not hasattr(reply.results[0], "returns"):
        return reply
    ran.append(job.job_id)
    if len(ran) % 2:
        return reply
    results = tuple(r.model_copy(update={"returns": r.returns + 1.0}) for r in reply.results)
    return reply.model_copy(update={"results": results})

worker.JobRunner.run = altered
worker.serve([sys.argv[1]], wait_s=30)
"""


def test_spot_checks_quarantine_a_worker_that_alters_results_and_the_numbers_stay_clean(sweep_file, tmp_path):
    path = sweep_file(seeds=[0, 1], verify={"fraction": 1.0})
    reference = run_cli("run", str(path), "--in-process", "--run-dir", str(tmp_path / "reference"))
    assert reference.returncode == 0, reference.stdout + reference.stderr

    endpoint, run_dir = free_loopback_endpoint(), tmp_path / "run"
    cheater = _script(CHEATER, endpoint)
    coordinator = popen_cli("run", str(path), "--workers", "0", "--listen", endpoint, "--run-dir", str(run_dir))
    output = _finished_by_honest_workers(coordinator, "joined (1 connected)", 1, endpoint, "choreograph", 2, [cheater])
    assert coordinator.returncode == 0, output
    assert output.count("quarantined: its results for") == 1, output
    assert read_metrics(run_dir) == read_metrics(tmp_path / "reference")
    assert read_summary(run_dir) == read_summary(tmp_path / "reference")
    [event] = [json.loads(line) for line in (run_dir / "workers.jsonl").read_text().splitlines()]
    assert event["event"] == "quarantined" and "differ from this coordinator's" in event["details"][0]
    assert f"worker {event['worker']}: quarantined" in (run_dir / "workers.log").read_text()
    status = " ".join(run_cli("status", str(run_dir)).stdout.split())
    assert f"worker {event['worker']} was quarantined" in status, status


def test_the_jobs_spot_checked_are_a_fixed_share_chosen_by_their_ids():
    ids = [f"c{c}-s{s}/i{i}/{j}" for c in range(4) for s in range(5) for i in range(50) for j in range(10)]
    chosen = [job_id for job_id in ids if spot_checked(job_id, 0.02)]
    assert 0.015 < len(chosen) / len(ids) < 0.025
    assert chosen == [job_id for job_id in ids if spot_checked(job_id, 0.02)]
    assert not any(spot_checked(job_id, 0.0) for job_id in ids) and all(spot_checked(job_id, 1.0) for job_id in ids)


# A real worker whose liveliness token goes out before its queryables, as a router that has just
# reconnected may pass them on, or (with no delay given) that never declares them.
LATE = """
import sys, time
from workers.simulation.threads import pin_single_thread
pin_single_thread()
from workers import worker
from workers.contract import keys

endpoint, delay = sys.argv[1], sys.argv[2:]
session = worker.open_session([endpoint], 30, None)
early = session.liveliness().declare_token(keys.worker_token("lab", worker.new_worker_id(session)))
if not delay:
    time.sleep(600)
time.sleep(float(delay[0]))
worker.open_session = lambda *args: session
worker.serve([endpoint], namespace="lab", wait_s=30)
"""


def test_a_worker_whose_queryables_arrive_after_its_token_is_asked_again_and_a_mute_one_is_refused(
    sweep_file, tmp_path
):
    path = sweep_file(seeds=[0])
    endpoint = free_loopback_endpoint()
    coordinator = _run(path, tmp_path / "run", endpoint)
    started = [_script(LATE, endpoint)]
    seen = []
    assert coordinator.stdout is not None
    try:
        for line in coordinator.stdout:
            seen.append(line)
            if "gets no job" in line:
                break
        started.append(_script(LATE, endpoint, "2.5"))
        output = "".join(seen) + coordinator.communicate(timeout=120)[0]
    finally:
        local_workers.stop(started)
    assert coordinator.returncode == 0, output
    assert output.count("gets no job: it did not say its environment") == 1, output
    assert output.count("joined (1 connected)") == 1, output
