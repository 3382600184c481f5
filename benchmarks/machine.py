"""The line each benchmark prints first, so its figures can be read against the machine they came from."""

import os
import platform
from pathlib import Path


def describe(libraries: dict[str, str]) -> str:
    cpuinfo = Path("/proc/cpuinfo").read_text()
    model = next((line.split(":", 1)[1].strip() for line in cpuinfo.splitlines() if line.startswith("model name")), "?")
    versions = ", ".join(f"{name} {version}" for name, version in libraries.items())
    return (
        f"nproc {len(os.sched_getaffinity(0))}, {model}; Python {platform.python_version()}, {versions}; "
        f"load average {os.getloadavg()[0]:.2f} at start"
    )
