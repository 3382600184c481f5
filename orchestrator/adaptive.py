"""Which trials run: a sweep's configurations in batches, drawn by a search or given by a grid, and
stopped early at milestones by a schedule (orchestrator/search.py, orchestrator/schedule.py).

Every decision is a function of the trials' metrics rows taken in configuration order, never of
the order in which they arrived: a batch's next configurations are drawn once all of its trials
have ended, and a milestone is judged once every configuration still in the race has reached it
(its trials wait there meanwhile, checkpointed). On resume the same decisions are made again from
the checkpointed rows, so a resumed run draws, stops and continues the same trials.

Decisions are returned (orchestrator/decisions.py), never applied here: the run loop applies them
in order before it asks again, and until then every judgement here sees trials as they will be
(`_status`).

A grid sweep is one batch of all its configurations; without a schedule nothing waits.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import ValidationError

from orchestrator.decisions import Added, Adopt, Decision, GoOn, Stop, Wait
from orchestrator.errors import UserError
from orchestrator.schedule import Halving, Pbt
from orchestrator.search import Search
from orchestrator.sweep import Sweep, TrialSpec
from orchestrator.trial_status import TrialStatus
from orchestrator.trials import Trial

# A trial made for a spec, at an index: fresh, or restored from its checkpoint (with its rows).
MakeTrial = Callable[[TrialSpec, int], tuple[Trial, list[dict[str, Any]]]]


@dataclass
class Batch:
    configurations: list[int]  # config indices, in order
    varied: list[dict[str, Any]]
    trials: dict[int, list[Trial]] = field(default_factory=dict)  # per configuration, one per seed
    decided: set[tuple[int, int]] = field(default_factory=set)  # (group, milestone index)
    cut: dict[int, str] = field(default_factory=dict)  # configurations stopped early: why
    told: bool = False

    def all_trials(self) -> list[Trial]:
        return [trial for c in self.configurations for trial in self.trials[c]]


class Adaptive:
    def __init__(self, sweep: Sweep, make_trial: MakeTrial):
        self.sweep = sweep
        self.search = Search(sweep.search) if sweep.search is not None else None
        self.schedule = sweep.schedule if isinstance(sweep.schedule, Halving) else None
        self.pbt = sweep.schedule if isinstance(sweep.schedule, Pbt) else None
        self._generation = 0  # population-based training's last decision
        self.make_trial = make_trial
        self.trials: list[Trial] = []
        self.batches: list[Batch] = []
        self.decisions: list[dict[str, Any]] = []
        self._at: dict[str, dict[int, dict[str, Any]]] = {}  # trial id -> milestone index -> its row there
        self._last: dict[str, dict[str, Any]] = {}  # trial id -> its last row
        self._objectives: dict[int, float] = {}  # told configurations' objectives
        self._pending: list[Decision] = []  # since the last hand-over to the loop, in order
        self._unapplied: dict[str, TrialStatus] = {}  # trial id -> the status those give it

    @property
    def configurations(self) -> int:
        """How many the run will have run once done."""
        return len(self.batches[0].configurations) if self.search is None else self.search.spec.trials

    def start(self) -> list[Decision]:
        """The first batch's trials (Added), and every decision due (on resume: all that were made)."""
        if self.search is None:
            by_config: dict[int, list[TrialSpec]] = {}
            for spec in self.sweep.trials:
                by_config.setdefault(spec.configuration, []).append(spec)
            self._open([*by_config], [specs[0].varied for specs in by_config.values()], list(by_config.values()))
        else:
            self._draw()
        return self.advance()

    def iterated(self, trial: Trial, row: dict[str, Any]) -> None:
        """A trial's new metrics row."""
        self._last[trial.spec.id] = row
        reached = self._at.setdefault(trial.spec.id, {})
        if self.schedule is not None:
            for m, value in enumerate(self.schedule.counter_values):
                if m not in reached and row[self.schedule.row_key] >= value:
                    reached[m] = row
        if self.pbt is not None:
            for k in range(1, row[self.pbt.row_key] // self.pbt.interval + 1):
                reached.setdefault(k, row)

    def advance(self) -> list[Decision]:
        """Every decision that is due (a new batch's trials among them), in the order made; the
        loop applies them all before it calls again."""
        while self.batches:
            batch = self.batches[-1]
            self._judge(batch)
            self._gate(batch)
            self._evolve(batch)
            if batch.told or not all(self._status(trial).ended for trial in batch.all_trials()):
                break
            self._tell(batch)
            if self.search is None or self.search.done:
                break
            self._draw()
        pending, self._pending, self._unapplied = self._pending, [], {}
        return pending

    def _emit(self, decision: Decision, status: TrialStatus | None = None) -> None:
        """Hand `decision` to the loop at the end of this call; until then `_status` reads as if applied."""
        self._pending.append(decision)
        if status is not None:
            self._unapplied[decision.trial.spec.id] = status

    def _status(self, trial: Trial) -> TrialStatus:
        return self._unapplied.get(trial.spec.id, trial.status)

    # -- batches -------------------------------------------------------------------------------

    def _draw(self) -> None:
        assert self.search is not None
        first = sum(len(batch.configurations) for batch in self.batches)
        varied = self.search.ask()
        indices = list(range(first, first + len(varied)))
        self._open(indices, varied, [self.sweep.configure(i, v) for i, v in zip(indices, varied)])

    def _open(self, indices: list[int], varied: list[dict[str, Any]], specs: list[list[TrialSpec]]) -> None:
        batch = Batch(indices, varied)
        self.batches.append(batch)
        for index, seeds in zip(indices, specs):
            for spec in seeds:
                trial, rows = self.make_trial(spec, len(self.trials))
                self.trials.append(trial)
                batch.trials.setdefault(index, []).append(trial)
                ending = trial.ending()  # a restored trial's own state may end it as it joins
                self._emit(Added(trial, rows), None if ending is None else ending[0])
                for row in rows:
                    self.iterated(trial, row)

    def _tell(self, batch: Batch) -> None:
        """The batch's objectives, to the search if there is one, and to the best so far."""
        batch.told = True
        objectives = [self._objective(c, batch) for c in batch.configurations]
        pruned = [c in batch.cut for c in batch.configurations]
        if self.search is not None:
            self.search.tell(objectives, pruned)
        for c, value, cut in zip(batch.configurations, objectives, pruned):
            if not cut:
                self._objectives[c] = value

    def _objective(self, config: int, batch: Batch) -> float:
        """A search's objective; without one, the schedule's metric in the trials' last rows, mean over seeds."""
        rows = [self._last.get(t.spec.id) for t in batch.trials[config]]
        if self.search is not None:
            return self.search.objective(rows)
        values = [_metric(row, self._judged_by[0]) for row in rows if row is not None]
        finite = [v for v in values if math.isfinite(v)]
        return math.fsum(finite) / len(finite) if finite else math.nan

    @property
    def _judged_by(self) -> tuple[str, str]:
        """(metric, mode) of the best so far."""
        if self.search is not None:
            return self.search.spec.objective.metric, self.search.spec.objective.mode
        schedule = self.schedule or self.pbt
        return (schedule.metric, schedule.mode) if schedule is not None else ("best_return", "max")

    # -- milestones ----------------------------------------------------------------------------

    def _judge(self, batch: Batch) -> None:
        """Decide every milestone of the batch that every configuration still in it has reached."""
        schedule = self.schedule
        if schedule is None:
            return
        groups = sorted({schedule.group(p) for p in range(len(batch.configurations))})
        for group in groups:
            positions = [p for p in range(len(batch.configurations)) if schedule.group(p) == group]
            for m in range(schedule.first_decision(positions[0]), len(schedule.counter_values)):
                if (group, m) in batch.decided:
                    continue
                racing = [p for p in positions if batch.configurations[p] not in batch.cut]
                if not all(self._reached_or_ended(t, m) for p in racing for t in batch.trials[batch.configurations[p]]):
                    break
                self._decide(batch, group, m, racing)

    def _reached_or_ended(self, trial: Trial, m: int) -> bool:
        return m in self._at.get(trial.spec.id, {}) or self._status(trial).ended

    def _value_at(self, trials: list[Trial], m: int) -> float:
        assert self.schedule is not None
        values = []
        for trial in trials:
            row = self._at.get(trial.spec.id, {}).get(m) or self._last.get(trial.spec.id)
            if row is not None and row.get(self.schedule.metric) is not None:
                values.append(float(row[self.schedule.metric]))
        return math.fsum(values) / len(values) if values else math.nan

    def _decide(self, batch: Batch, group: int, m: int, racing: list[int]) -> None:
        schedule = self.schedule
        assert schedule is not None
        batch.decided.add((group, m))
        milestone = schedule.counter_values[m]
        values = {p: self._value_at(batch.trials[batch.configurations[p]], m) for p in racing}
        if self.search is not None:
            for p, value in values.items():
                self.search.report(p, value, milestone)
        sign = -1.0 if schedule.mode == "max" else 1.0
        ranked = sorted(racing, key=lambda p: (math.isnan(values[p]), sign * values[p], p))
        kept = ranked[: schedule.kept(len(ranked))]
        where = f"{schedule.type} at {schedule.counter} {milestone}"
        for rank, p in enumerate(ranked, 1):
            if p in kept:
                continue
            config = batch.configurations[p]
            why = f"{where}: {schedule.metric} {values[p]:.4g} ranked {rank} of {len(ranked)} (kept {len(kept)})"
            batch.cut[config] = why
            for trial in batch.trials[config]:
                if not self._status(trial).ended and trial.spec.id not in schedule.continued:
                    self._emit(Stop(trial, why), TrialStatus.STOPPED)
        self.decisions.append(
            {
                "batch": len(self.batches) - 1,
                "group": group,
                schedule.counter: milestone,
                "ranking": [
                    {"configuration": batch.configurations[p], schedule.metric: _json(values[p])} for p in ranked
                ],
                "kept": [batch.configurations[p] for p in kept],
            }
        )

    def _gate(self, batch: Batch) -> None:
        """Trials wait at a milestone their group has not decided yet; decided ones go on."""
        schedule = self.schedule
        if schedule is None:
            return
        for p, config in enumerate(batch.configurations):
            group = schedule.group(p)
            due = [
                m
                for m in range(schedule.first_decision(p), len(schedule.counter_values))
                if (group, m) not in batch.decided
            ]
            for trial in batch.trials[config]:
                self._hold(trial, any(m in self._at.get(trial.spec.id, {}) for m in due))

    def _hold(self, trial: Trial, due: bool) -> None:
        """An active trial waits where a decision it must go through is due; a waiting one whose
        decisions are made goes on."""
        status = self._status(trial)
        if not status.active:
            return
        if due and status != TrialStatus.WAITING:
            self._emit(Wait(trial), TrialStatus.WAITING)
        elif not due and status == TrialStatus.WAITING:
            self._emit(GoOn(trial), TrialStatus.RUNNING)

    # -- population-based training -------------------------------------------------------------

    def _evolve(self, batch: Batch) -> None:
        """Make every generation's decision that all trials have got to; trials wait at the next."""
        pbt = self.pbt
        if pbt is None:
            return
        trials = batch.all_trials()
        while all(self._generation + 1 in self._at.get(t.spec.id, {}) or self._status(t).ended for t in trials):
            if not any(self._generation + 1 in self._at.get(t.spec.id, {}) for t in trials):
                break
            self._generation += 1
            self._exploit(trials, self._generation)
        for trial in trials:
            self._hold(trial, self._generation + 1 in self._at.get(trial.spec.id, {}))

    def _exploit(self, trials: list[Trial], k: int) -> None:
        pbt = self.pbt
        assert pbt is not None
        at = {t.spec.id: self._at[t.spec.id][k] for t in trials if k in self._at.get(t.spec.id, {})}
        # In the race: trials that got to this generation and go on after it.
        racing = [
            t
            for t in trials
            if t.spec.id in at
            and not (self._status(t).ended and self._last[t.spec.id]["iteration"] == at[t.spec.id]["iteration"])
        ]
        values = {t.spec.id: _metric(at[t.spec.id], pbt.metric) for t in racing}
        sign = -1.0 if pbt.mode == "max" else 1.0
        ranked = sorted(racing, key=lambda t: (math.isnan(values[t.spec.id]), sign * values[t.spec.id], t.index))
        m = math.floor(len(ranked) * pbt.quantile + 1e-9)
        top, bottom = ranked[:m], sorted(ranked[len(ranked) - m :], key=lambda t: t.index) if m else []
        rng = np.random.default_rng([pbt.seed, k])
        copied = []
        for trial in bottom:
            donor = top[int(rng.integers(m))]
            factors = {key: pbt.perturb[key][int(rng.integers(len(pbt.perturb[key])))] for key in pbt.perturb}
            here = at[trial.spec.id]
            entry = {"generation": k, "iteration": here["iteration"], "env_steps": here["env_steps"]}
            entry["copied"] = donor.spec.id
            copied.append({"trial": trial.spec.id, **entry})
            if trial.generation >= k:
                continue  # restored from a checkpoint written after it copied
            if donor.iteration != at[donor.spec.id]["iteration"] or trial.iteration != here["iteration"]:
                raise UserError(
                    f"population-based training: generation {k}: trials {trial.spec.id} and {donor.spec.id} are not "
                    "both at its checkpoint; the run directory lacks the checkpoints that generation needs"
                )
            params = _perturbed(donor.params, factors)
            entry |= {"params": {f"params.{key}": getattr(params, key) for key in _names(factors)}}
            entry |= {pbt.metric: _json(values[trial.spec.id]), f"copied_{pbt.metric}": _json(values[donor.spec.id])}
            self._emit(Adopt(trial, donor.algorithm.state_dict(), params, k, entry))
        self.decisions.append(
            {
                "generation": k,
                pbt.counter: k * pbt.interval,
                "ranking": [{"trial": t.spec.id, pbt.metric: _json(values[t.spec.id])} for t in ranked],
                "copied": copied,
            }
        )

    # -- what status shows ---------------------------------------------------------------------

    def summary(self) -> dict[str, Any] | None:
        """Configurations by state, the best so far, and every decision (None for a plain sweep)."""
        if self.search is None and self.schedule is None and self.pbt is None:
            return None
        states = {"done": 0, "running": 0, "stopped": 0, "failed": 0}
        for batch in self.batches:
            for config in batch.configurations:
                trials = batch.trials[config]
                if config in batch.cut:
                    states["stopped"] += 1
                elif all(self._status(t) == TrialStatus.FAILED for t in trials):
                    states["failed"] += 1
                elif all(self._status(t).ended for t in trials):
                    states["done"] += 1
                else:
                    states["running"] += 1
        out: dict[str, Any] = {"configurations": self.configurations, **states}
        best = self._best()
        if best is not None:
            out["best"] = best
        out["drawn"] = [varied for batch in self.batches for varied in batch.varied]
        out["decisions"] = self.decisions
        return out

    def _best(self) -> dict[str, Any] | None:
        finite = {c: v for c, v in self._objectives.items() if math.isfinite(v)}
        if not finite:
            return None
        metric, mode = self._judged_by
        sign = 1.0 if mode == "max" else -1.0
        config = max(finite, key=lambda c: (sign * finite[c], -c))
        varied = next(b.varied[b.configurations.index(config)] for b in self.batches if config in b.configurations)
        return {"configuration": config, "config": varied, "metric": metric, "value": finite[config]}


def _metric(row: dict[str, Any], metric: str) -> float:
    value = row.get(metric)
    return math.nan if value is None else float(value)


def _names(factors: dict[str, float]) -> list[str]:
    return [key.removeprefix("params.") for key in factors]


def _perturbed(params: Any, factors: dict[str, float]) -> Any:
    """`params` with each perturbed key times its factor; a product the params refuse (out of its
    range) keeps the donor's value."""
    for key, factor in zip(_names(factors), factors.values()):
        try:
            params = type(params).model_validate(params.model_dump() | {key: getattr(params, key) * factor})
        except ValidationError:
            continue
    return params


def _json(value: float) -> float | None:
    return value if math.isfinite(value) else None


def check_recorded(adaptive: Adaptive, recorded: dict[str, Any] | None) -> None:
    """On resume: the configurations drawn again must be those the run drew (the same Optuna)."""
    if not recorded:
        return
    drawn = [varied for batch in adaptive.batches for varied in batch.varied]
    before = recorded.get("drawn", [])
    for index, (now, then) in enumerate(zip(drawn, before)):
        if now != then:
            raise UserError(
                f"configuration {index}: the search drew {now} again, the run had drawn {then} "
                "(another version of Optuna?); resume it where it ran"
            )
