"""A policy's starting point: another trial's best policy (`policy: {type: mlp, init: FOLDER}`),
read and checked here and handed to the algorithm, which starts its own policy there (dagger's
student from PPO's walker). Jobs do not carry it: workers see the parameters the algorithm sends.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from algorithms.common.interface import Policy
from orchestrator.errors import UserError
from orchestrator.rundir import PolicyLayoutError, read_policy
from workers.contract.policies import PolicySpec
from workers.contract.tasks import TaskSpec
from workers.simulation.tasks import task_info


def read(policy: PolicySpec, task: TaskSpec) -> Policy | None:
    """The best policy of the trial folder `policy.init` names, checked against the policy's layers
    and the task's observation; None without one; raises UserError."""
    folder = getattr(policy, "init", None)
    if folder is None:
        return None
    path = Path(folder) / "best_policy.npz"
    info = task_info(task)
    try:
        initial = read_policy(path, policy, info.obs_dim, info.act_dim)
    except PolicyLayoutError as exc:
        raise UserError(f"policy.init: {path}: {exc}; policy.hidden must be the layers it was trained with") from None
    except (OSError, ValueError, KeyError) as exc:
        raise UserError(f"policy.init: {folder} is not a trial's folder with a best policy: {exc}") from None
    obs = (info.obs_dim,)
    if initial.obs_mean.shape != obs or initial.obs_std.shape != obs:
        raise UserError(
            f"policy.init: {path}: a normalizer of {initial.obs_mean.shape}, {initial.obs_std.shape}, expected {obs}"
        )
    if not (np.isfinite(initial.params).all() and np.isfinite(initial.obs_mean).all() and (initial.obs_std > 0).all()):
        raise UserError(f"policy.init: {path}: expected finite parameters and a positive observation scale")
    if not np.isfinite(initial.obs_clip) or initial.obs_clip < 0:
        raise UserError(f"policy.init: {path}: obs_clip {initial.obs_clip}, expected a finite number >= 0")
    return initial


def digest(initial: Policy) -> str:
    """What a checkpoint of a trial that started from `initial` must match."""
    arrays = (initial.params, initial.obs_mean, initial.obs_std, np.float64(initial.obs_clip))
    return hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()
