"""The run directory: what a run leaves on disk, and the only code that writes it.

RUN_DIR/sweep.yaml                 the sweep file as run (overrides applied)
RUN_DIR/summary.json               {"trials": [{id, seed, config, status, ...}, ...], and for a search
                                   or a schedule "search": {configurations, done, running, stopped,
                                   failed, best, drawn, decisions} (orchestrator/adaptive.py)}
RUN_DIR/trials/<id>/config.yaml    the trial's resolved config
RUN_DIR/trials/<id>/metrics.jsonl  one JSON object per iteration
RUN_DIR/trials/<id>/best_policy.npz  best policy so far: plain numpy arrays, no pickle
RUN_DIR/trials/<id>/checkpoints/<iteration>.ckpt  the trial's whole state (orchestrator.checkpoints)
RUN_DIR/trials/<id>/lineage.jsonl  population-based training: whom it copied, when, which params
RUN_DIR/workers.jsonl              workers let in with other versions (--allow-mixed-versions), and
                                   workers quarantined by spot checks: {worker, event, details, wall_time}
RUN_DIR/.lock                      held (flock) by the coordinator that owns the directory

Every file a reader may see half-written is written whole to a temporary name, fsynced and
renamed. The lock is an advisory flock: the kernel drops it when its holder dies, even by
SIGKILL, so a crashed coordinator never leaves a stale lock behind.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from algorithms.common.interface import Policy
from orchestrator import checkpoints
from orchestrator.errors import UserError
from orchestrator.trial_status import TrialStatus
from workers.contract.policies import PolicySpec, layout

SUMMARY = "summary.json"
SWEEP = "sweep.yaml"
WORKER_EVENTS = "workers.jsonl"
LOCK = ".lock"


def default_path(name: str) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path("runs") / f"{name}-{stamp}"


def write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _fsync_dir(path: Path) -> None:
    """Make a rename in `path` survive a crash of the machine, not only of the process."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _try_lock(path: Path, flags: int = os.O_RDWR | os.O_CREAT) -> int | None:
    """An fd holding the directory's lock, or None when another process holds it."""
    fd = os.open(path / LOCK, flags, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def lock_holder(path: Path) -> str | None:
    """Who holds the run directory now ("pid 12 on host, since ..."), or None when nobody does."""
    if not (path / LOCK).exists():
        return None
    fd = _try_lock(path, os.O_RDONLY)  # a look only: works on a read-only copy too
    if fd is not None:
        os.close(fd)
        return None
    return (path / LOCK).read_text().strip() or "another process"


def _in_use(path: Path, holder: str) -> UserError:
    return UserError(f"{path}: the run directory is in use by a live coordinator ({holder}); stop it first")


class RunDir:
    def __init__(self, path: Path, lock_fd: int):
        self.path = path
        self._lock_fd = lock_fd
        self._metrics: dict[str, Any] = {}

    @classmethod
    def create(cls, path: Path, resolved_sweep: dict[str, Any]) -> RunDir:
        if path.is_dir() and any(p.name != LOCK for p in path.iterdir()):
            holder = lock_holder(path)
            if holder is not None:
                raise _in_use(path, holder)
            raise UserError(f"{path}: the run directory exists and is not empty; pick another --run-dir")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"{path}: cannot create the run directory: {exc.strerror}") from None
        rundir = cls(path, cls._lock(path))
        (path / "trials").mkdir()
        rundir.write_sweep(resolved_sweep)
        return rundir

    @classmethod
    def open(cls, path: Path) -> RunDir:
        """An existing run directory, to resume."""
        if not (path / SWEEP).is_file() or not (path / SUMMARY).is_file():
            raise UserError(f"{path}: not a run directory (expected {SWEEP} and {SUMMARY} in it)")
        return cls(path, cls._lock(path))

    @staticmethod
    def _lock(path: Path) -> int:
        fd = _try_lock(path)
        if fd is None:
            raise _in_use(path, (path / LOCK).read_text().strip() or "another process")
        started = datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}, since {started}\n".encode(), 0)
        return fd

    def write_sweep(self, resolved_sweep: dict[str, Any]) -> None:
        write_atomic(self.path / SWEEP, yaml.safe_dump(resolved_sweep, sort_keys=False).encode())

    def trial_dir(self, trial_id: str) -> Path:
        return self.path / "trials" / trial_id

    def start_trial(self, trial_id: str, config: dict[str, Any]) -> None:
        folder = self.trial_dir(trial_id)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
        self._metrics[trial_id] = open(folder / "metrics.jsonl", "a", buffering=1)

    def append_metrics(self, trial_id: str, row: dict[str, Any]) -> None:
        self._metrics[trial_id].write(json.dumps(row) + "\n")

    def checkpointed_metrics(self, trial_id: str, iterations: int) -> list[dict[str, Any]]:
        """A trial's first `iterations` metrics rows (those its checkpoint covers), each checked to
        be the row of its iteration."""
        path = self.trial_dir(trial_id) / "metrics.jsonl"
        lines = path.read_bytes().split(b"\n")[:iterations] if path.exists() else []
        rows = []
        for number, line in enumerate(lines, 1):
            try:
                row = json.loads(line)
            except ValueError:
                row = None
            if not isinstance(row, dict) or row.get("iteration") != number:
                raise UserError(f"{path}:{number}: expected the metrics row of iteration {number}, got {line[:80]!r}")
            rows.append(row)
        if len(rows) < iterations:
            raise UserError(f"{path}: {len(rows)} rows, but the trial's checkpoint is at iteration {iterations}")
        return rows

    def cut_metrics(self, trial_id: str, iterations: int) -> None:
        """Drop the rows after the first `iterations`: a resumed trial computes them again."""
        path = self.trial_dir(trial_id) / "metrics.jsonl"
        path.parent.mkdir(parents=True, exist_ok=True)  # a trial added on resume has no folder yet
        lines = path.read_bytes().split(b"\n")[:iterations] if path.exists() else []
        write_atomic(path, b"".join(line + b"\n" for line in lines))

    def sync_metrics(self, trial_id: str) -> None:
        f = self._metrics[trial_id]
        f.flush()
        os.fsync(f.fileno())

    def checkpoint_dir(self, trial_id: str) -> Path:
        return self.trial_dir(trial_id) / "checkpoints"

    def write_checkpoint(self, trial_id: str, iteration: int, data: bytes, keep: int) -> None:
        """Write one, then drop all but the newest `keep`."""
        folder = self.checkpoint_dir(trial_id)
        folder.mkdir(exist_ok=True)
        write_atomic(folder / f"{iteration:08d}.ckpt", data)
        for old in checkpoint_files(folder)[keep:]:
            old.unlink()

    def write_lineage(self, trial_id: str, lineage: list[dict[str, Any]]) -> None:
        """Whom the trial copied, when, with which params (population-based training), as of its
        newest checkpoint."""
        write_atomic(
            self.trial_dir(trial_id) / "lineage.jsonl", "".join(json.dumps(e) + "\n" for e in lineage).encode()
        )

    def save_policy(
        self, trial_id: str, name: str, arrays: dict[str, np.ndarray | np.generic], torch_state: Any = None
    ) -> None:
        """`<name>_policy.npz` for numpy, and `<name>_policy.pt` (a torch state dict) where there is one."""
        folder = self.trial_dir(trial_id)
        tmp = folder / f".{name}_policy.tmp.npz"
        np.savez(tmp, **arrays)  # type: ignore[arg-type]  # mypy matches **arrays against allow_pickle
        os.replace(tmp, folder / f"{name}_policy.npz")
        if torch_state is not None:
            import torch  # only learners with torch modules hand one over

            tmp = folder / f".{name}_policy.tmp.pt"
            torch.save(torch_state, tmp)
            os.replace(tmp, folder / f"{name}_policy.pt")

    def record_worker(self, worker: str, event: str, details: list[str]) -> None:
        row = {"worker": worker, "event": event, "details": details, "wall_time": datetime.now(UTC).isoformat()}
        with open(self.path / WORKER_EVENTS, "a") as f:
            f.write(json.dumps(row) + "\n")

    def write_summary(self, trials: list[dict[str, Any]], search: dict[str, Any] | None = None) -> None:
        summary = {"trials": trials} | ({} if search is None else {"search": search})
        write_atomic(self.path / SUMMARY, json.dumps(summary, indent=2).encode())

    def close(self) -> None:
        for f in self._metrics.values():
            f.close()
        self._metrics.clear()
        os.close(self._lock_fd)


def checkpoint_files(folder: Path) -> list[Path]:
    """A trial's checkpoints, newest first (temporaries of interrupted writes start with a dot)."""
    found = [p for p in folder.glob("[0-9]*.ckpt") if p.stem.isdigit()] if folder.is_dir() else []
    return sorted(found, key=lambda p: int(p.stem), reverse=True)


def latest_checkpoint(folder: Path, warn: Callable[[str], None]) -> tuple[dict, Any] | None:
    """(meta, state) of the newest intact checkpoint in `folder`; a damaged one is reported and
    skipped for the one before it."""
    for path in checkpoint_files(folder):
        try:
            meta, state = checkpoints.decode(path.read_bytes())
        except checkpoints.CheckpointVersionError as exc:  # not damaged: falling back would redo its work
            raise UserError(f"{path}: {exc}; resume it with the choreograph that wrote it") from None
        except (OSError, checkpoints.CheckpointError) as exc:
            warn(f"{path}: damaged checkpoint skipped ({exc})")
            continue
        if not isinstance(meta, dict) or meta.get("iteration") != int(path.stem):
            warn(f"{path}: damaged checkpoint skipped (its header does not match its name)")
            continue
        return meta, state
    return None


def worker_events(path: Path) -> list[dict[str, Any]]:
    """What `record_worker` wrote (lines that do not parse are left out: a reader's summary)."""
    events = path / WORKER_EVENTS
    rows = []
    for line in events.read_text().splitlines() if events.is_file() else []:
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and {"worker", "event", "details"} <= set(row):
            rows.append(row)
    return rows


def read_summary(path: Path) -> list[dict[str, Any]]:
    summary = path / SUMMARY
    try:
        data = json.loads(summary.read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: not a run directory (no {SUMMARY})") from None
    except (OSError, ValueError) as exc:
        raise UserError(f"{summary}: cannot read it: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("trials"), list):
        raise UserError(f"{summary}: expected an object with a 'trials' list")
    for i, row in enumerate(data["trials"]):
        if not (isinstance(row, dict) and all(isinstance(row.get(key), kind) for key, kind in _SUMMARY_ROW.items())):
            expected = ", ".join(f"{key} ({kind.__name__})" for key, kind in _SUMMARY_ROW.items())
            raise UserError(f"{summary}: trials[{i}]: expected an object with {expected}")
        if row["status"] not in tuple(TrialStatus):
            raise UserError(f"{summary}: trials[{i}]: status {row['status']!r} is none of {', '.join(TrialStatus)}")
    return data["trials"]


def read_search(path: Path) -> dict[str, Any] | None:
    """The summary's account of a search or a schedule (None for a plain sweep)."""
    search = json.loads((path / SUMMARY).read_text()).get("search") if (path / SUMMARY).is_file() else None
    if search is None:
        return None
    counts = ("configurations", "done", "running", "stopped", "failed")
    if not (isinstance(search, dict) and all(isinstance(search.get(key), int) for key in counts)):
        raise UserError(f"{path / SUMMARY}: search: expected an object with {', '.join(counts)} (integers)")
    return search


_SUMMARY_ROW = {"id": str, "seed": int, "config": dict, "status": str, "episodes": int, "env_steps": int}


class PolicyLayoutError(ValueError):
    """A policy file whose arrays do not follow the layout of the policy it is read as."""


def read_policy(path: Path, spec: PolicySpec, obs_dim: int, act_dim: int) -> Policy:
    """A policy file as `RunDir.save_policy` wrote it, read as a `spec` policy: its flat parameters,
    normalizer and observation clip. Raises OSError, KeyError or ValueError (PolicyLayoutError where
    its arrays are not the layout's)."""
    shapes = layout(spec, obs_dim, act_dim)
    with np.load(path, allow_pickle=False) as arrays:
        params = [np.asarray(arrays[name], dtype=np.float64) for name, _ in shapes]
        if [p.shape for p in params] != [shape for _, shape in shapes]:
            raise PolicyLayoutError(f"arrays of shapes {[p.shape for p in params]}, expected {[s for _, s in shapes]}")
        obs_mean, obs_std = (np.asarray(arrays[key], dtype=np.float64) for key in ("obs_mean", "obs_std"))
        obs_clip = float(arrays["obs_clip"]) if "obs_clip" in arrays else 0.0
    extras: dict[str, np.ndarray | np.generic] = {"obs_clip": np.float64(obs_clip)} if obs_clip else {}
    return Policy(np.concatenate([p.ravel() for p in params]), obs_mean, obs_std, None, extras)
