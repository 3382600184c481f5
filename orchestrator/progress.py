"""Terminal output: a live trial table while a run goes, a summary table when it ends."""

from __future__ import annotations

import time
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from orchestrator.executor import Executor
from orchestrator.trials import Trial

REFRESH_S = 0.5


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _value(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


class Progress:
    def __init__(self, trials: list[Trial], scheduler: Executor, endpoint: str, console: Console):
        self.trials, self.scheduler, self.endpoint = trials, scheduler, endpoint
        self.console = console
        self.started = time.monotonic()
        self._last = 0.0
        self._reported: set[str] = set()
        self._live = (
            Live(self._render(), console=self.console, refresh_per_second=2, transient=False)
            if self.console.is_terminal
            else None
        )

    def __enter__(self) -> Progress:
        if self._live is not None:
            self._live.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._live is not None:
            self._live.update(self._render())
            self._live.__exit__(*exc)

    def tick(self) -> None:
        now = time.monotonic()
        if now - self._last < REFRESH_S:
            return
        self._last = now
        if self._live is not None:
            self._live.update(self._render())
        else:  # plain log lines when the output is not a terminal
            for trial in self.trials:
                if not trial.active and trial.spec.id not in self._reported:
                    self._reported.add(trial.spec.id)
                    self.console.print(
                        f"trial {trial.spec.id} {trial.status}: {trial.iteration} iterations, "
                        f"best return {_fmt(trial.best_return)}"
                    )

    def _render(self) -> Group:
        elapsed = time.monotonic() - self.started
        steps = sum(t.env_steps for t in self.trials)
        sched = self.scheduler
        head = Text(
            f"workers {sched.workers} on {self.endpoint} | jobs in flight {sched.in_flight}, queued "
            f"{sched.queued} | {steps / max(elapsed, 1e-9):,.0f} env-steps/s | {elapsed:.0f} s"
        )
        if sched.workers == 0:
            head.append(f"\nwaiting for workers: choreograph worker --connect {self.endpoint}", style="yellow")
        table = Table(box=None, pad_edge=False)
        for column in ("trial", "config", "seed", "status", "iter", "budget", "best return", "steps/s"):
            table.add_column(column, justify="right" if column not in ("trial", "config", "status") else "left")
        for t in self.trials:
            table.add_row(
                t.spec.id,
                t.spec.label,
                str(t.spec.seed),
                t.status,
                str(t.iteration),
                f"{min(1.0, t.budget_used()):.0%}",
                _fmt(t.best_return),
                f"{t.steps_per_s:,.0f}",
            )
        return Group(head, table)


def summary_table(rows: list[dict]) -> Table:
    table = Table(title="trials")
    for column in ("trial", "config", "seed", "status", "best return", "episodes", "env steps", "wall time"):
        table.add_column(column, justify="left" if column in ("trial", "config", "status") else "right")
    for row in rows:
        config = " ".join(f"{k}={_value(v)}" for k, v in row["config"].items())
        status = row["status"] + (f": {row['reason'].splitlines()[0][:80]}" if row.get("reason") else "")
        table.add_row(
            row["id"],
            config,
            str(row["seed"]),
            status,
            _fmt(row["best_return"]),
            str(row["episodes"]),
            f"{row['env_steps']:,}",
            f"{row.get('elapsed_s', 0):.1f} s",
        )
    return table


def search_lines(search: dict[str, Any] | None) -> list[str]:
    """A search's or a schedule's state under the trial table: configurations by state, the best."""
    if search is None:
        return []
    lines = [
        f"configurations: {search['done']} done, {search['running']} running, {search['stopped']} stopped early, "
        f"{search['failed']} failed, of {search['configurations']}"
    ]
    best = search.get("best")
    if isinstance(best, dict):
        config = " ".join(f"{k}={_value(v)}" for k, v in best.get("config", {}).items())
        lines.append(
            f"best so far: c{best.get('configuration')} ({config}), {best.get('metric')} {_fmt(best.get('value'))}"
        )
    return lines
