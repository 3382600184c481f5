"""`choreograph resume`: continue a run directory where its checkpoints left it, optionally with a
larger budget (`-o budget.KEY=N`) or more seeds (`--add-seeds`).

What already ran fixes everything else, and an extension is accepted only where the extended run
equals one started with the larger budget or the extra seeds from the beginning.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from typing import Any

import yaml

import algorithms
from orchestrator import sweep
from orchestrator.errors import UserError
from orchestrator.rundir import SWEEP, RunDir, latest_checkpoint, read_summary
from orchestrator.schedule import Halving
from orchestrator.sweep_schema import Budget
from orchestrator.trial_status import TrialStatus
from orchestrator.trials import Trial, budget_used, trial_shape

CHANGEABLE = ("budget", "checkpoint", "dashboard", "verify")


def parse_seeds(text: str) -> list[int]:
    """`--add-seeds 5,6`."""
    parts = [part.strip() for part in text.split(",")]
    if not all(part.isdigit() for part in parts):
        raise UserError(f"--add-seeds {text}: expected non-negative integers separated by commas, e.g. 5,6")
    return [int(part) for part in parts]


def load(
    rundir: RunDir, overrides: list[str], add_seeds: list[int], go_on: str | None = None
) -> tuple[sweep.Sweep, sweep.Sweep]:
    """(the sweep as it ran, the sweep to continue). `go_on`: --continue's trial ids (or "stopped":
    all that the schedule stopped), to run to the budget whatever the milestones decided."""
    for item in overrides:
        key, _ = sweep.parse_override(item)
        if key.split(".")[0] not in CHANGEABLE:
            raise UserError(
                f"-o {item}: a resumed run can change only budget.*, checkpoint.*, dashboard.* and verify.*; "
                f"{key} is fixed by what already ran (start a new run to change it)"
            )
    path = rundir.path / SWEEP
    ran = sweep.load(path)
    seeds = ran.resolved["seeds"]
    if again := sorted(set(add_seeds) & set(seeds)) or sorted({s for s in add_seeds if add_seeds.count(s) > 1}):
        raise UserError(f"--add-seeds: seed {again[0]} is already in the run or given twice (seeds: {seeds})")
    more = [f"seeds={yaml.safe_dump(seeds + add_seeds, default_flow_style=True).strip()}"] if add_seeds else []
    if go_on is not None:
        more.append(f"schedule.continued={json.dumps(_continued(ran, rundir, go_on))}")
    return ran, sweep.load(path, [*overrides, *more])


def _continued(ran: sweep.Sweep, rundir: RunDir, go_on: str) -> list[str]:
    """The schedule's `continued` list with --continue's trials added."""
    schedule = ran.schedule
    if not isinstance(schedule, Halving):
        raise UserError("--continue: this run has no successive_halving or hyperband schedule that stops trials")
    rows = {row["id"]: row for row in read_summary(rundir.path)}
    stopped = [
        i
        for i, row in rows.items()
        if row["status"] == TrialStatus.STOPPED and row.get("reason", "").startswith(schedule.type)
    ]
    asked = stopped if go_on == "stopped" else [part.strip() for part in go_on.split(",") if part.strip()]
    for trial in asked:
        if trial not in stopped:
            state = rows[trial]["status"] if trial in rows else "not a trial of this run"
            raise UserError(
                f"--continue {trial}: expected a trial the schedule stopped ({', '.join(stopped) or 'none'}), "
                f"got one that is {state}"
            )
    if not asked:
        raise UserError("--continue stopped: the schedule stopped no trial of this run")
    return list(dict.fromkeys([*schedule.continued, *asked]))


def restore_trial(trial: Trial, rundir: RunDir, warn: Callable[[str], None]) -> list[dict[str, Any]]:
    """Put a trial back where its newest intact checkpoint left it (or at the start when it has
    none), in memory only; returns its metrics rows up to there. Writes nothing, so a resume
    refused afterwards leaves the run directory as it was."""
    found = latest_checkpoint(rundir.checkpoint_dir(trial.spec.id), warn)
    if found is None:
        return []
    meta, state = found
    path = rundir.checkpoint_dir(trial.spec.id) / f"{meta['iteration']:08d}.ckpt"
    for key, value in trial.checkpoint_meta().items():
        if meta.get(key) == value:
            continue
        if key == "inputs":
            raise UserError(
                f"{path}: the clip, character, a_hat or policy.init files of trial {trial.spec.id} changed since this "
                "checkpoint was written; restore them to resume"
            )
        raise UserError(f"{path}: written for another {key} than trial {trial.spec.id} now has: {meta.get(key)!r}")
    try:
        trial.restore(state)
    except (KeyError, IndexError, TypeError, AttributeError, ValueError, RuntimeError) as exc:  # intact, not its state
        raise UserError(f"{path}: does not fit trial {trial.spec.id}: {type(exc).__name__}: {exc}") from None
    return rundir.checkpointed_metrics(trial.spec.id, trial.iteration)


def settle_trial(trial: Trial, rundir: RunDir) -> None:
    """Make a restored trial's files match its state: metrics cut back to its iteration, policy
    files as of then."""
    rundir.cut_metrics(trial.spec.id, trial.iteration)
    for name, policy in trial.algorithm.policies().items():
        rundir.save_policy(trial.spec.id, name, trial.policy_arrays(policy), policy.torch_state)


class Restorer:
    """Makes the continued run's trials (as orchestrator/adaptive.py asks for them), each put back
    where its newest checkpoint left it and checked against what ran, with its rows up to there:
    adaptive.py hands them to the run loop as trials added, which settles their status (one its
    state ends joins ended). Until `settle()`, nothing is written, so a resume refused on any trial
    leaves the run directory as it was; trials made after (a search's later batches) settle at once."""

    def __init__(self, ran: sweep.Sweep, rundir: RunDir, warn: Callable[[str], None]):
        self.ran_budget = Budget.model_validate(ran.resolved["budget"])
        self.ran_seeds = set(ran.seeds)
        self.rundir, self.warn = rundir, warn
        self._unsettled: list[Trial] | None = []

    def __call__(self, spec: sweep.TrialSpec, index: int) -> tuple[Trial, list[dict[str, Any]]]:
        trial = Trial(spec, index)
        rows = restore_trial(trial, self.rundir, self.warn)
        if spec.seed in self.ran_seeds:  # else an added seed: a new trial
            self._check_budget(trial, rows)
        if self._unsettled is None:
            settle_trial(trial, self.rundir)
        else:
            self._unsettled.append(trial)
        return trial, rows

    def settle(self) -> None:
        """Every check passed: now the files follow."""
        for trial in self._unsettled or ():
            settle_trial(trial, self.rundir)
        self._unsettled = None

    def _check_budget(self, trial: Trial, rows: list[dict[str, Any]]) -> None:
        """A new budget must continue what ran: refused where the numbers would differ from a run
        started with it, or where it is below what the trial already ran."""
        spec = trial.spec
        before = dataclasses.replace(spec, config=spec.config.model_copy(update={"budget": self.ran_budget}))
        horizon = algorithms.get(spec.config.algorithm).horizon
        old = horizon(before.params, trial_shape(before))
        new = horizon(spec.params, trial_shape(spec))
        if old != new:
            why = next(h for h in (old, new) if h is not None)[0]
            raise UserError(
                f"budget: {why}, so trial {spec.id} cannot be extended to equal a longer run; "
                "resume with the budget it started with, or start a new run"
            )
        budget = spec.config.budget
        for row in rows[:-1]:
            if budget_used(budget, row["iteration"], row["episodes"], row["env_steps"]) >= 1.0:
                raise UserError(
                    f"budget: {budget.model_dump(exclude_none=True)} is less than trial {spec.id} has "
                    f"already run (reached at iteration {row['iteration']}, checkpointed at {rows[-1]['iteration']}); "
                    "a budget can only grow on resume"
                )
