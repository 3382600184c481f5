"""The run loop: algorithms ask, workers roll out, results are told back; the loop alone changes
the trials' state.

All trials of a sweep run at once: each holds at most one iteration of jobs in the executor, which
serves the trials that are furthest behind first (by iteration, then trial number). Trials thus
advance together, and to the end of the run other trials' jobs fill the gaps that one iteration's
stragglers would leave on idle workers.

What a conductor (orchestrator/adaptive.py) decides comes as values (orchestrator/decisions.py),
applied here in order through the trials' own methods. Every job the loop submits is filed under
its owner, a trial's iteration or a side job asked for on a trial's behalf (the dashboard's motion
recordings), and its reply goes to that owner: a job id is a name in logs, never read back.

Every `checkpoint.every` iterations, at its end, when it waits, when a decision changed its state,
and when the run stops early, a trial's state as of its last completed iteration goes to a
checkpoint. A resumed trial continues from there exactly: the iterations after it are computed
again, with the same numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol, assert_never

from orchestrator import checkpoints
from orchestrator.decisions import Added, Adopt, Decision, GoOn, Stop, Wait
from orchestrator.executor import Completion, Executor
from orchestrator.rundir import RunDir
from orchestrator.sweep_schema import CheckpointSpec
from orchestrator.trial_status import TrialStatus
from orchestrator.trials import Trial
from workers.contract import wire

SUMMARY_EVERY_S = 2.0
SIDE_JOBS_WAIT_S = 30.0


class Observer(Protocol):
    def added(self, trial: Trial, rows: list[dict[str, Any]]) -> None:
        """A trial that joined the run while it goes (a search's next batch), with its restored rows."""

    def copied(self, trial: Trial, entry: dict[str, Any]) -> None:
        """A trial continued from another's state (population-based training): its lineage entry."""

    def iteration(self, trial: Trial, row: dict[str, Any]) -> list[wire.Job]:
        """A trial's metrics row, as it goes to metrics.jsonl; returns side jobs to run for it,
        outside any trial's numbers (the dashboard's motion recordings)."""

    def side_done(self, trial: Trial, completion: Completion) -> None:
        """A side job asked for on `trial`'s behalf came back (or failed: completion.error)."""


class Conductor(Protocol):
    """What decides which trials run, wait, stop or continue from another (orchestrator/adaptive.py)."""

    def start(self) -> list[Decision]:
        """The trials the run starts with (Added), and what is decided about them already."""

    def iterated(self, trial: Trial, row: dict[str, Any]) -> None: ...

    def advance(self) -> list[Decision]:
        """What is decided since the last call; applied, all of it, before the next."""

    def summary(self) -> dict[str, Any] | None: ...


class _Given:
    """The conductor of a fixed list of trials: it decides nothing."""

    def __init__(self, trials: list[Trial]):
        self._trials = trials

    def start(self) -> list[Decision]:
        return [Added(trial, []) for trial in self._trials]

    def iterated(self, trial: Trial, row: dict[str, Any]) -> None:
        pass

    def advance(self) -> list[Decision]:
        return []

    def summary(self) -> dict[str, Any] | None:
        return None


class RunLoop:
    # Where `run` runs: set as it starts.
    _executor: Executor
    _rundir: RunDir
    _checkpoint: CheckpointSpec
    _observer: Observer | None

    def __init__(self, conductor: Conductor | list[Trial]):
        """The trials the conductor starts with (a list: those trials, nothing decided about them),
        as its first decisions leave them. In memory only: `run` writes what follows from them, so
        a resume refused before it leaves the run directory as it was."""
        self.conductor: Conductor = _Given(conductor) if isinstance(conductor, list) else conductor
        self.trials: list[Trial] = []
        self.restored: dict[str, list[dict[str, Any]]] = {}  # trial id -> its rows up to its checkpoint
        self._joined: list[Trial] = []  # applied, their folders not started yet
        self._adopted: list[Adopt] = []  # applied, not checkpointed yet
        self._jobs: dict[str, Trial] = {}  # job id -> the trial whose iteration it holds
        self._side: dict[str, Trial] = {}  # side job id -> the trial it was asked for
        # Each trial's state as of its last completed iteration, until a checkpoint holds it.
        self._unsaved: dict[str, dict[str, Any]] = {}
        self._summary_at = 0.0  # when summary.json was last written (0: it is due)
        self._apply(self.conductor.start())

    def run(
        self,
        executor: Executor,
        rundir: RunDir,
        checkpoint: CheckpointSpec,
        *,
        on_tick: Callable[[], None] = lambda: None,
        stop: Callable[[], str | None] = lambda: None,
        observer: Observer | None = None,
    ) -> str | None:
        """Drive every active trial to its budget (or failure). `stop` is asked between events; when
        it gives a reason, every trial's last completed iteration is checkpointed, the unfinished ones
        are marked interrupted, and that reason is returned (None when all trials ended).

        `observer` sees every metrics row and may ask for side jobs, which run at the priority of the
        trial's next iteration and are waited for (up to SIDE_JOBS_WAIT_S) once the trials end; it
        knows the trials the run starts with already (`added` tells of later ones)."""
        self._executor, self._rundir, self._checkpoint, self._observer = executor, rundir, checkpoint, observer
        self._record(announce=False)
        self._settle()
        self._write_summary()
        reason = self._until_ended(on_tick, stop)
        if reason is None:
            reason = self._wait_for_side_jobs(stop)
        executor.cancel(list(self._side))
        if reason is not None:
            self._interrupt()
        self._write_summary()
        return reason

    # -- decisions -----------------------------------------------------------------------------

    def _apply(self, decisions: list[Decision]) -> None:
        """The conductor's decisions, in order, through the trials' own methods; in memory (the
        files follow in `_record`)."""
        for decision in decisions:
            match decision:
                case Added(trial, rows):
                    self.trials.append(trial)
                    self.restored[trial.spec.id] = rows
                    trial.settle()  # restored: its own state may end it
                    self._joined.append(trial)
                case Wait(trial):
                    trial.wait()
                case GoOn(trial):
                    trial.go_on()
                case Stop(trial, reason):
                    trial.stop(reason)
                case Adopt(trial, state, params, generation, entry):
                    trial.adopt(state, params, generation, entry)
                    self._adopted.append(decision)
                case _:
                    assert_never(decision)

    def _record(self, announce: bool) -> bool:
        """What the decisions applied since the last call leave on disk: a joined trial's folder
        (and, `announce`, the observer told of it), an adopting trial's checkpoint, written before any
        trial goes on so that a resume makes no decision again. True when a checkpoint was written."""
        for trial in self._joined:
            spec = trial.spec
            self._rundir.start_trial(spec.id, spec.config.model_dump(mode="json") | {"seed": spec.seed})
            if announce and self._observer is not None:
                self._observer.added(trial, self.restored[trial.spec.id])
        for adopt in self._adopted:
            self._save(adopt.trial, adopt.trial.state())
            self._unsaved.pop(adopt.trial.spec.id, None)
            if self._observer is not None:
                self._observer.copied(adopt.trial, adopt.entry)
        saved = bool(self._adopted)
        self._joined, self._adopted = [], []
        return saved

    def _settle(self) -> bool:
        """Apply what the conductor decided since it was last asked, checkpoint the trials that wait
        or ended, and submit the next iteration of the others; True when a checkpoint was written."""
        self._apply(self.conductor.advance())
        saved = self._record(announce=True)
        for trial in self.trials:
            if trial.status == TrialStatus.WAITING or not trial.active:
                saved |= self._save(trial, self._unsaved.pop(trial.spec.id, None))
            elif not trial.job_ids():
                self._submit(trial)
        return saved

    # -- jobs ----------------------------------------------------------------------------------

    def _until_ended(self, on_tick: Callable[[], None], stop: Callable[[], str | None]) -> str | None:
        """Events until every trial ended (None) or `stop` gives a reason (returned)."""
        while any(trial.active for trial in self.trials):
            if (reason := stop()) is not None:
                return reason
            for done in self._executor.wait(0.25):
                self._complete(done)
            if self._settle():
                self._summary_at = 0.0
            on_tick()
            if time.monotonic() - self._summary_at > SUMMARY_EVERY_S:
                self._write_summary()
        return None

    def _submit(self, trial: Trial) -> None:
        for position, job in enumerate(trial.next_jobs(self._executor.workers)):
            self._executor.submit(job, (trial.iteration, trial.index, position))
            self._jobs[job.job_id] = trial

    def _cancel(self, trial: Trial) -> None:
        job_ids = trial.job_ids()
        self._executor.cancel(job_ids)
        for job_id in job_ids:
            self._jobs.pop(job_id, None)

    def _complete(self, done: Completion) -> None:
        """Give a job that ended to its owner."""
        if (asker := self._side.pop(done.job_id, None)) is not None:
            assert self._observer is not None  # side jobs are the observer's
            self._observer.side_done(asker, done)
            return
        trial = self._jobs.pop(done.job_id, None)
        if trial is None or not trial.active:
            return  # cancelled (its trial failed) while the reply was on its way
        if done.error is not None:
            self._cancel(trial)
            trial.fail(f"job {done.job_id}: {done.error}")
        elif done.reply is not None and trial.take(done.job_id, done.reply):
            self._finish_iteration(trial)

    def _finish_iteration(self, trial: Trial) -> None:
        """Tell the algorithm; its row to metrics.jsonl, the conductor and the observer (and the side
        jobs it asks for), the policies the tell changed to their files, and every
        `checkpoint.every` iterations a checkpoint."""
        row, changed = trial.finish_iteration()
        self._rundir.append_metrics(trial.spec.id, row)
        self.conductor.iterated(trial, row)
        for job in self._observer.iteration(trial, row) if self._observer is not None else ():
            self._executor.submit(job, (trial.iteration, trial.index, -1))
            self._side[job.job_id] = trial
        policies = trial.algorithm.policies()
        for name in changed:
            policy = policies[name]
            self._rundir.save_policy(trial.spec.id, name, trial.policy_arrays(policy), policy.torch_state)
        self._unsaved[trial.spec.id] = trial.state()
        if trial.iteration % self._checkpoint.every == 0:
            self._save(trial, self._unsaved.pop(trial.spec.id))
            self._summary_at = 0.0  # the summary says which iteration resumes

    def _wait_for_side_jobs(self, stop: Callable[[], str | None]) -> str | None:
        """Side jobs still out, for up to SIDE_JOBS_WAIT_S; returns `stop`'s reason if it gives one."""
        deadline = time.monotonic() + SIDE_JOBS_WAIT_S
        while self._side and time.monotonic() < deadline:
            for done in self._executor.wait(0.25):
                self._complete(done)
            if (reason := stop()) is not None:
                return reason
        return None

    # -- files ---------------------------------------------------------------------------------

    def _interrupt(self) -> None:
        """The run stops early: every trial's last completed iteration to a checkpoint, and the
        unfinished ones interrupted."""
        for trial in self.trials:
            self._cancel(trial)
            self._save(trial, self._unsaved.pop(trial.spec.id, None))
            trial.interrupt()

    def _save(self, trial: Trial, state: dict[str, Any] | None) -> bool:
        """Checkpoint `state` (the trial's, as of its last completed iteration), if there is one."""
        if state is None:
            return False
        self._rundir.sync_metrics(trial.spec.id)  # the rows a checkpoint covers are on disk before it is
        data = checkpoints.encode(trial.checkpoint_meta() | {"iteration": state["iteration"]}, state)
        self._rundir.write_checkpoint(trial.spec.id, state["iteration"], data, self._checkpoint.keep)
        if state["lineage"]:
            self._rundir.write_lineage(trial.spec.id, state["lineage"])
        trial.checkpoint = state["iteration"]
        return True

    def _write_summary(self) -> None:
        self._rundir.write_summary([trial.summary() for trial in self.trials], self.conductor.summary())
        self._summary_at = time.monotonic()
