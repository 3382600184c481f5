"""What the command line prints: one console for every command; warnings and errors with rich's
markup escaped, so a message's own [...] stays text."""

from __future__ import annotations

import sys

from rich.console import Console
from rich.markup import escape

console = Console(width=None if sys.stdout.isatty() else 140)  # log files get whole table rows


def warn(text: str) -> None:
    console.print(f"[yellow]warning:[/yellow] {escape(text)}", highlight=False, soft_wrap=True)


def error(text: str) -> None:
    console.print(f"[red]error:[/red] {escape(text)}", highlight=False, markup=True, soft_wrap=True)
