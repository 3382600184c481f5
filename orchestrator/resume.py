"""`choreograph resume`: continue a run directory where its checkpoints left it, optionally with a
larger budget (`-o budget.KEY=N`) or more seeds (`--add-seeds`).

What already ran fixes everything else, and an extension is accepted only where the extended run
equals one started with the larger budget or the extra seeds from the beginning.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import yaml

import algorithms
from orchestrator import sweep
from orchestrator.errors import UserError
from orchestrator.rundir import SWEEP, RunDir
from orchestrator.trials import Trial, budget_used, restore_trial, settle_trial, trial_shape

CHANGEABLE = ("budget", "checkpoint", "dashboard", "verify")


def parse_seeds(text: str) -> list[int]:
    """`--add-seeds 5,6`."""
    parts = [part.strip() for part in text.split(",")]
    if not all(part.isdigit() for part in parts):
        raise UserError(f"--add-seeds {text}: expected non-negative integers separated by commas, e.g. 5,6")
    return [int(part) for part in parts]


def load(rundir: RunDir, overrides: list[str], add_seeds: list[int]) -> tuple[sweep.Sweep, sweep.Sweep]:
    """(the sweep as it ran, the sweep to continue)."""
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
    return ran, sweep.load(path, [*overrides, *more])


def restore(
    trials: list[Trial], ran: sweep.Sweep, rundir: RunDir, warn: Callable[[str], None]
) -> dict[str, list[dict[str, Any]]]:
    """Bring every trial back to its newest checkpoint, and return each one's metrics rows up to
    there; raises UserError, before anything is written, when the new budget cannot continue what
    ran."""
    ran_by_id = {spec.id: spec for spec in ran.trials}
    restored = {}
    for trial in trials:
        rows = restored[trial.spec.id] = restore_trial(trial, rundir, warn)
        before = ran_by_id.get(trial.spec.id)
        if before is None:
            continue  # an added seed: a new trial
        horizon = algorithms.get(trial.spec.config.algorithm).horizon
        old = horizon(before.params, trial_shape(before))
        new = horizon(trial.spec.params, trial_shape(trial.spec))
        if old != new:
            why = next(h for h in (old, new) if h is not None)[0]
            raise UserError(
                f"budget: {why}, so trial {trial.spec.id} cannot be extended to equal a longer run; "
                "resume with the budget it started with, or start a new run"
            )
        budget = trial.spec.config.budget
        for row in rows[:-1]:
            if budget_used(budget, row["iteration"], row["episodes"], row["env_steps"]) >= 1.0:
                raise UserError(
                    f"budget: {budget.model_dump(exclude_none=True)} is less than trial {trial.spec.id} has "
                    f"already run (reached at iteration {row['iteration']}, checkpointed at {rows[-1]['iteration']}); "
                    "a budget can only grow on resume"
                )
    for trial in trials:  # every check passed: now the files follow
        settle_trial(trial, rundir)
    return restored
