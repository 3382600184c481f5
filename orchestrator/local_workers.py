"""Worker processes started by this process: fresh interpreters (never forked from one that holds a
Zenoh session), one BLAS thread each, and gone when their parent goes."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import IO


def spawn(
    count: int,
    connect: Sequence[str],
    *,
    namespace: str,
    zenoh_config: Path | None = None,
    wait_s: float | None = None,
    log: IO | None = None,
) -> list[subprocess.Popen]:
    """`log`: where the workers' output goes (default: inherited)."""
    command = [sys.executable, "-m", "workers", "--namespace", namespace, "--parent-pid", str(os.getpid())]
    for endpoint in connect:
        command += ["--connect", endpoint]
    if zenoh_config is not None:
        command += ["--zenoh-config", str(zenoh_config)]
    if wait_s is not None:
        command += ["--wait", str(wait_s)]
    return [subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=log, stderr=log) for _ in range(count)]


def stop(procs: list[subprocess.Popen], grace_s: float = 3.0) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
    for proc in procs:
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
