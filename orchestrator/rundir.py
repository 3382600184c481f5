"""The run directory: what a run leaves on disk, and the only code that writes it.

RUN_DIR/sweep.yaml                 the sweep file as run (overrides applied)
RUN_DIR/summary.json               {"trials": [{id, seed, config, status, ...}, ...]}
RUN_DIR/trials/<id>/config.yaml    the trial's resolved config
RUN_DIR/trials/<id>/metrics.jsonl  one JSON object per iteration
RUN_DIR/trials/<id>/best_policy.npz  best policy so far: plain numpy arrays, no pickle
"""

from __future__ import annotations

import json
import os
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from orchestrator.errors import UserError

SUMMARY = "summary.json"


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


class RunDir:
    def __init__(self, path: Path):
        self.path = path
        self._metrics: dict[str, Any] = {}

    @classmethod
    def create(cls, path: Path, resolved_sweep: dict[str, Any]) -> RunDir:
        if path.exists() and any(path.iterdir()):
            raise UserError(f"{path}: the run directory exists and is not empty; pick another --run-dir")
        (path / "trials").mkdir(parents=True, exist_ok=True)
        (path / "sweep.yaml").write_text(yaml.safe_dump(resolved_sweep, sort_keys=False))
        return cls(path)

    def trial_dir(self, trial_id: str) -> Path:
        return self.path / "trials" / trial_id

    def start_trial(self, trial_id: str, config: dict[str, Any]) -> None:
        folder = self.trial_dir(trial_id)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
        self._metrics[trial_id] = open(folder / "metrics.jsonl", "a", buffering=1)

    def append_metrics(self, trial_id: str, row: dict[str, Any]) -> None:
        self._metrics[trial_id].write(json.dumps(row) + "\n")

    def save_policy(self, trial_id: str, name: str, arrays: dict[str, np.ndarray], torch_state: Any = None) -> None:
        """`<name>_policy.npz` for numpy, and `<name>_policy.pt` (a torch state dict) where there is one."""
        folder = self.trial_dir(trial_id)
        tmp = folder / f".{name}_policy.tmp.npz"
        np.savez(tmp, **arrays)
        os.replace(tmp, folder / f"{name}_policy.npz")
        if torch_state is not None:
            import torch  # only learners with torch modules hand one over

            tmp = folder / f".{name}_policy.tmp.pt"
            torch.save(torch_state, tmp)
            os.replace(tmp, folder / f"{name}_policy.pt")

    def write_summary(self, trials: list[dict[str, Any]]) -> None:
        write_atomic(self.path / SUMMARY, json.dumps({"trials": trials}, indent=2).encode())

    def close(self) -> None:
        for f in self._metrics.values():
            f.close()
        self._metrics.clear()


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
    return data["trials"]
