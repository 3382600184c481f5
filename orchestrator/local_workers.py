"""Worker processes started by this process: fresh interpreters (never forked from one that holds a
Zenoh session), one BLAS thread each, and gone when their parent goes."""

from __future__ import annotations

import os
import subprocess
import sys
from typing import IO


def spawn(count: int, endpoint: str, *, wait_s: float | None = None, log: IO | None = None) -> list[subprocess.Popen]:
    """`log`: where the workers' output goes (default: inherited)."""
    command = [sys.executable, "-m", "workers", "--connect", endpoint, "--parent-pid", str(os.getpid())]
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
