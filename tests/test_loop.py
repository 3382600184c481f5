"""The run loop owns trial state: conductors return decisions and leave trials as they are, the loop
applies them; jobs reach their owners without their ids being read; a policy is written only when
`tell` says it changed."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from orchestrator import sweep
from orchestrator.adaptive import Adaptive
from orchestrator.decisions import Added, Adopt, GoOn, Stop, Wait
from orchestrator.executor import InProcess
from orchestrator.loop import RunLoop
from orchestrator.resume import Restorer
from orchestrator.rundir import RunDir
from orchestrator.sweep_schema import CheckpointSpec
from orchestrator.trial_status import TrialStatus
from orchestrator.trials import Trial
from tests.conftest import CLOCK_FIELDS, read_metrics, read_summary
from tests.test_search import PBT
from workers.contract import wire
from workers.contract.kinds import Record

HALVING = {"type": "successive_halving", "metric": "best_return", "milestones": {"episodes": [16]}, "keep": 0.34}


def test_statuses_are_the_strings_run_directories_hold():
    assert [status.value for status in TrialStatus] == [
        "pending",
        "running",
        "waiting",
        "finished",
        "stopped",
        "failed",
        "interrupted",
    ]
    assert {s for s in TrialStatus if s.active} == {"pending", "running", "waiting"}
    assert {s for s in TrialStatus if s.ended} == {"finished", "stopped", "failed"}
    assert json.dumps([TrialStatus.WAITING]) == '["waiting"]'


def _fresh(spec: sweep.TrialSpec, index: int) -> tuple[Trial, list[dict]]:
    return Trial(spec, index), []


def _row(episodes: int, best: float, iteration: int = 0) -> dict:
    return {"iteration": iteration, "episodes": episodes, "env_steps": 10 * episodes, "best_return": best}


def test_a_schedule_returns_its_decisions_and_changes_no_trial(sweep_file):
    plan = sweep.load(sweep_file(seeds=[0], sweep={"grid": {"params.sigma0": [0.1, 0.5, 1.0]}}, schedule=HALVING))
    adaptive = Adaptive(plan, _fresh)
    started = adaptive.start()
    assert [type(d) for d in started] == [Added] * 3
    first, second, third = trials = [d.trial for d in started]
    assert all(t.status == TrialStatus.PENDING for t in trials)

    adaptive.iterated(first, _row(16, 0.0))
    assert adaptive.advance() == [Wait(first)] and first.status == TrialStatus.PENDING
    first.wait()
    adaptive.iterated(second, _row(16, 2.0))
    assert adaptive.advance() == [Wait(second)]
    second.wait()
    adaptive.iterated(third, _row(16, 1.0))
    decisions = adaptive.advance()
    # Ranked second, then third: both stopped (judged as if the first stop were applied), the best goes on.
    assert [type(d) for d in decisions] == [Stop, Stop, GoOn]
    assert [d.trial for d in decisions] == [third, first, second]
    assert isinstance(decisions[0], Stop)
    assert decisions[0].reason == "successive_halving at episodes 16: best_return 1 ranked 2 of 3 (kept 1)"
    assert [t.status for t in trials] == [TrialStatus.WAITING, TrialStatus.WAITING, TrialStatus.PENDING]
    third.stop(decisions[0].reason)  # applied as the loop does, before it asks again
    first.stop(decisions[1].reason)
    second.go_on()
    assert adaptive.advance() == []  # nothing is decided twice
    assert adaptive.summary()["stopped"] == 2 and adaptive.summary()["running"] == 1


def test_population_based_training_returns_the_donors_state_as_it_was_when_decided(tmp_path, sweep_file):
    keys = {**PBT, "schedule": {**PBT["schedule"], "every": {"episodes": 10}}}
    plan = sweep.load(sweep_file(**keys))
    adaptive = Adaptive(plan, _fresh)
    trials = [d.trial for d in adaptive.start()]
    for trial, mean in zip(trials, (3.0, 1.0, 4.0, 2.0)):
        adaptive.iterated(trial, _row(10, mean) | {"mean_return": mean})
    [adopt] = adaptive.advance()
    assert isinstance(adopt, Adopt)
    donor, copier = trials[2], trials[1]  # the best and the worst of four
    assert adopt.trial is copier and adopt.generation == 1 and adopt.entry["copied"] == donor.spec.id
    assert copier.generation == 0 and copier.lineage == [] and copier.params == plan.trials[1].params
    same = _same_weights
    assert same(adopt.state, donor.algorithm.state_dict()) and not same(adopt.state, copier.algorithm.state_dict())
    copier.adopt(adopt.state, adopt.params, adopt.generation, adopt.entry)
    assert copier.generation == 1 and copier.lineage == [adopt.entry] and copier.params == adopt.params
    assert same(copier.algorithm.state_dict(), adopt.state)


def _same_weights(a: dict, b: dict) -> bool:
    """The networks' weights (not the loss's scalar coefficients, which the params set)."""
    weights = [name for name, value in a["loss"].items() if value.ndim]
    return all(np.array_equal(a["loss"][name].numpy(), b["loss"][name].numpy()) for name in weights)


class _Recorder:
    """An observer that asks for one motion per trial at its third iteration and keeps who got what."""

    def __init__(self) -> None:
        self.side: list[tuple[str, str, bool]] = []  # (owner trial, job id, ran)

    def added(self, trial, rows) -> None:
        raise AssertionError("a plain list adds no trials")

    def copied(self, trial, entry) -> None:
        raise AssertionError("a plain list copies nothing")

    def iteration(self, trial: Trial, row: dict) -> list[wire.Job]:
        best = trial.algorithm.policies().get("best")
        if row["iteration"] != 3 or best is None:
            return []
        record = Record(params=best.params, obs_mean=best.obs_mean, obs_std=best.obs_std, seed=0)
        job_id = f"{trial.spec.id}/i{row['iteration']}/0-1"  # what the trial's own next jobs might be named
        return [wire.Job(job_id=job_id + "/motion", task=trial.spec.task, policy=trial.spec.policy, requests=(record,))]

    def side_done(self, trial: Trial, completion) -> None:
        self.side.append((trial.spec.id, completion.job_id, completion.reply is not None))


class _CountingRunDir(RunDir):
    saved: list[tuple[str, str]]

    def save_policy(self, trial_id, name, arrays, torch_state=None) -> None:
        self.saved.append((trial_id, name))
        super().save_policy(trial_id, name, arrays, torch_state)


def _run(tmp_path, name: str, specs: list[sweep.TrialSpec], observer=None) -> _CountingRunDir:
    rundir = _CountingRunDir.create(tmp_path / name, {})
    rundir.saved = []
    try:
        assert (
            RunLoop([Trial(spec, i) for i, spec in enumerate(specs)]).run(
                InProcess(), rundir, CheckpointSpec(every=2), observer=observer
            )
            is None
        )
    finally:
        rundir.close()
    return rundir


def _rows(path) -> list[dict]:
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    return [{k: v for k, v in row.items() if k not in CLOCK_FIELDS} for row in rows]


def test_jobs_reach_their_owners_whatever_the_trial_ids_hold(tmp_path, sweep_file):
    """Trial ids with slashes, and a side job named like a trial's job: a loop that read trials
    from job ids would route these wrongly; this one files every job under its owner."""
    specs = sweep.load(sweep_file(seeds=[0, 1])).trials
    _run(tmp_path, "plain", specs)
    odd = [dataclasses.replace(spec, id=f"group/{spec.id}") for spec in specs]
    observer = _Recorder()
    _run(tmp_path, "odd", odd, observer)
    plain = read_metrics(tmp_path / "plain")
    slashed = {s.id: _rows(tmp_path / "odd" / "trials" / "group" / s.id / "metrics.jsonl") for s in specs}
    assert slashed == plain and len(plain["c0-s0"]) == 6
    rows = read_summary(tmp_path / "odd")
    assert [row["id"] for row in rows] == ["group/c0-s0", "group/c0-s1"]
    assert [row["status"] for row in rows] == [TrialStatus.FINISHED] * 2
    assert json.loads((tmp_path / "odd" / "summary.json").read_text())["trials"][0]["status"] == "finished"
    assert observer.side == [(s.id, f"{s.id}/i3/0-1/motion", True) for s in odd]


def test_a_policy_file_is_written_only_when_tell_says_it_changed(tmp_path, sweep_file):
    [spec] = sweep.load(sweep_file(seeds=[0], budget={"iterations": 8})).trials
    saved = _run(tmp_path, "run", [spec]).saved
    rows = read_metrics(tmp_path / "run")["c0-s0"]
    pairs = zip([None, *rows], rows)
    improved = [row for before, row in pairs if before is None or row["best_return"] > before["best_return"]]
    assert saved == [("c0-s0", "best")] * len(improved) and 0 < len(improved) < len(rows), rows


def test_a_restored_trial_ends_only_as_the_loop_takes_it_in(tmp_path, sweep_file):
    """Resume changes no trial's status: its restored state ends it once the loop applies `Added`."""
    plan = sweep.load(sweep_file(seeds=[0], budget={"iterations": 3}))
    _run(tmp_path, "run", plan.trials)
    rundir = RunDir.open(tmp_path / "run")
    try:
        [added] = Adaptive(plan, Restorer(plan, rundir, print)).start()
    finally:
        rundir.close()
    assert isinstance(added, Added) and len(added.rows) == 3 and added.trial.checkpoint == 3
    assert added.trial.iteration == 3 and added.trial.status == TrialStatus.PENDING
    [trial] = RunLoop([added.trial]).trials
    assert trial.status == TrialStatus.FINISHED and not trial.active
