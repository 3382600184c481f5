"""`--in-process`: the trial loop with every job run in the coordinator's process, same numbers."""

from __future__ import annotations

import pytest

from tests.conftest import FAST_SWEEP, run_cli
from tests.test_ars import ARS
from tests.test_resume import PPO, assert_same_results, write

SWEEPS = {
    "cma_es": {**FAST_SWEEP, "budget": {"iterations": 4}},
    "ppo": {**PPO, "budget": {"iterations": 2}, "params": {**PPO["params"], "eval_every": 2}},
    "ars": {**ARS, "budget": {"iterations": 4}},
}


@pytest.mark.parametrize("algorithm", SWEEPS)
def test_in_process_equals_a_zenoh_run(tmp_path, algorithm):
    path = write(tmp_path, SWEEPS[algorithm])
    zenoh_run = run_cli("run", str(path), "--workers", "2", "--run-dir", str(tmp_path / "zenoh"))
    assert zenoh_run.returncode == 0, zenoh_run.stdout + zenoh_run.stderr
    here = run_cli("run", str(path), "--in-process", "--run-dir", str(tmp_path / "here"))
    assert here.returncode == 0, here.stdout + here.stderr
    assert "coordinator on this process (--in-process)" in " ".join(here.stdout.split())
    assert not (tmp_path / "here" / "workers.log").exists()  # no worker process ran
    assert_same_results(tmp_path / "here", tmp_path / "zenoh")


def test_in_process_takes_no_network_flags(tmp_path):
    path = write(tmp_path, SWEEPS["cma_es"])
    for flags in (["--workers", "2"], ["--listen", "tcp/127.0.0.1:7447"]):
        result = run_cli("run", str(path), "--in-process", *flags, "--run-dir", str(tmp_path / "x"))
        assert result.returncode == 2 and "--in-process runs every job in this process" in result.stdout
        assert not (tmp_path / "x").exists()
