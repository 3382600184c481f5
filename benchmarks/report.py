"""What every benchmark shares: the line it prints first (the machine its figures came from), and
its figures as JSON (`--json FILE`), so that runs on different machines can be compared:

    {"metric": {"value": x, "unit": "...", "target": t or null, "peers": {"name": y, ...}}, ...,
     "machine": {"value": "<the first line>", "unit": "description"}}
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from collections.abc import Callable
from pathlib import Path


def describe(libraries: dict[str, str]) -> str:
    cpuinfo = Path("/proc/cpuinfo").read_text()
    model = next((line.split(":", 1)[1].strip() for line in cpuinfo.splitlines() if line.startswith("model name")), "?")
    versions = ", ".join(f"{name} {version}" for name, version in libraries.items())
    return (
        f"nproc {len(os.sched_getaffinity(0))}, {model}; Python {platform.python_version()}, {versions}; "
        f"load average {os.getloadavg()[0]:.2f} at start"
    )


def arguments(doc: str | None, extra: Callable[[argparse.ArgumentParser], None] | None = None) -> argparse.Namespace:
    """The command line every benchmark takes; `extra` adds a benchmark's own options to it."""
    parser = argparse.ArgumentParser(description=(doc or "").split("\n\n")[0])
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the figures to FILE as JSON")
    if extra is not None:
        extra(parser)
    return parser.parse_args()


class Figures:
    """A benchmark's figures, printed as it measures them and written to `--json FILE` at the end."""

    def __init__(self, machine: str):
        print(f"machine: {machine}")
        self._figures: dict[str, dict] = {"machine": {"value": machine, "unit": "description"}}

    def add(
        self, metric: str, value: float, unit: str, target: float | None = None, peers: dict[str, float] | None = None
    ) -> None:
        self._figures[metric] = {"value": value, "unit": unit, "target": target, "peers": peers or {}}

    def write(self, path: Path | None) -> None:
        if path is not None:
            path.write_text(json.dumps(self._figures, indent=2) + "\n")
            print(f"figures written to {path}")
