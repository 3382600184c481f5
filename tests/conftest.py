"""Helpers shared by the tests: the real CLI in a subprocess, sweep files, run-dir readers, and
recordings made on machines that compute as this one does."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest
import yaml
import zenoh

from workers.contract import keys

CLI = [sys.executable, "-m", "orchestrator.cli"]
ROOT = Path(__file__).resolve().parents[1]
CLOCK_FIELDS = ("elapsed_s", "wall_time")

# Solved in a few CMA-ES iterations by a linear policy, and cheap to simulate.
FAST_SWEEP = {
    "name": "fast",
    "algorithm": "cma_es",
    "task": "InvertedPendulum-v5",
    "policy": {"type": "linear"},
    "seeds": [0, 1],
    "budget": {"iterations": 6},
    "params": {"popsize": 8, "sigma0": 0.5},
}


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200"}
    return subprocess.run([*CLI, *args], cwd=cwd or ROOT, env=env, capture_output=True, text=True, timeout=timeout)


def popen_cli(*args: str, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [*CLI, *args], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kwargs
    )


@pytest.fixture
def sweep_file(tmp_path: Path):
    """Write a sweep file (FAST_SWEEP updated with the given keys) and return its path."""

    def write(text: str | None = None, **keys) -> Path:
        path = tmp_path / "sweep.yaml"
        path.write_text(text if text is not None else yaml.safe_dump({**FAST_SWEEP, **keys}, sort_keys=False))
        return path

    return write


def read_metrics(run_dir: Path, *, drop_clock: bool = True) -> dict[str, list[dict]]:
    out = {}
    for folder in sorted((run_dir / "trials").iterdir()):
        rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
        out[folder.name] = [{k: v for k, v in r.items() if not (drop_clock and k in CLOCK_FIELDS)} for r in rows]
    return out


def read_summary(run_dir: Path) -> list[dict]:
    return [
        {k: v for k, v in row.items() if k not in CLOCK_FIELDS}
        for row in json.loads((run_dir / "summary.json").read_text())["trials"]
    ]


def pose_as_worker(session: zenoh.Session, name: str, on_query) -> tuple:
    """A peer posing as a worker: its job queryable and liveliness token, under an id that ends in
    its session's Zenoh id as a worker's does. Returns both, to undeclare."""
    worker_id = f"{name}-{session.zid()}"
    queryable = session.declare_queryable(keys.job_key(keys.DEFAULT_NAMESPACE, worker_id), on_query)
    return queryable, session.liveliness().declare_token(keys.worker_token(keys.DEFAULT_NAMESPACE, worker_id))


RECORDED_TASKS = ("Hopper-v5", "Walker2d-v5", "InvertedPendulum-v5")


@cache
def numerics_key() -> str:
    """What decides the bits of the recorded runs on this machine, hashed: NumPy's and its BLAS's
    numerics, the recorded tasks' physics, and torch's (PPO) on a fixed small network."""
    import torch

    from workers.simulation.environment import fingerprint, numerics

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(11, 64), torch.nn.Tanh(), torch.nn.Linear(64, 3))
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    loss = torch.distributions.Normal(net(torch.randn(256, 11)), 0.5).log_prob(torch.randn(256, 3)).mean()
    loss.backward()
    optimizer.step()
    digest = hashlib.sha256(numerics().encode())
    digest.update("".join(fingerprint(task).digest for task in RECORDED_TASKS).encode())
    digest.update(b"".join(p.detach().numpy().tobytes() for p in net.parameters()))
    return digest.hexdigest()[:16]


def recorded(folder: Path) -> Path:
    """Where `folder`'s recordings of this machine's numerics are: CPUs of other instruction sets
    compute other bits with every version equal (workers/simulation/environment.py), so a recording compares
    only on a machine that computes as its own did. `folder` holds those of the first machine
    (2026-12-15, an Intel Xeon with AVX-512); `folder/numerics-KEY` those of others, made by the
    same code (the commit named in `folder/numerics-KEY/MADE`) on a machine of that key."""
    other = folder / f"numerics-{numerics_key()}"
    return other if other.is_dir() else folder
