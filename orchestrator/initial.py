"""A policy's starting point: another trial's best policy (`policy: {type: mlp, init: FOLDER}`),
read and checked here and handed to the algorithm, which starts its own policy there (dagger's
student from PPO's walker). Jobs do not carry it: workers see the parameters the algorithm sends.
"""

from __future__ import annotations

import hashlib

import numpy as np

from algorithms.common.interface import Policy
from orchestrator.errors import UserError
from workers.contract.policies import PolicySpec, layout, pack
from workers.contract.tasks import TaskSpec
from workers.simulation.tasks import task_info


def read(policy: PolicySpec, task: TaskSpec) -> Policy | None:
    """The best policy of the trial folder `policy.init` names, checked against the policy's layers
    and the task's observation; None without one; raises UserError."""
    folder = getattr(policy, "init", None)
    if folder is None:
        return None
    path = f"{folder}/best_policy.npz"
    info = task_info(task)
    names = [name for name, _ in layout(policy, info.obs_dim, info.act_dim)]
    try:
        with np.load(path, allow_pickle=False) as saved:
            arrays = {name: np.asarray(saved[name], dtype=np.float64) for name in names}
            obs_mean, obs_std = (np.asarray(saved[key], dtype=np.float64) for key in ("obs_mean", "obs_std"))
            obs_clip = float(saved["obs_clip"]) if "obs_clip" in saved else 0.0
    except (OSError, ValueError, KeyError) as exc:
        raise UserError(f"policy.init: {folder} is not a trial's folder with a best policy: {exc}") from None
    try:
        params = pack(policy, info.obs_dim, info.act_dim, arrays)
    except ValueError as exc:
        raise UserError(f"policy.init: {path}: {exc}; policy.hidden must be the layers it was trained with") from None
    obs = (info.obs_dim,)
    if obs_mean.shape != obs or obs_std.shape != obs:
        raise UserError(f"policy.init: {path}: a normalizer of {obs_mean.shape}, {obs_std.shape}, expected {obs}")
    if not (np.isfinite(params).all() and np.isfinite(obs_mean).all() and (obs_std > 0).all()):
        raise UserError(f"policy.init: {path}: expected finite parameters and a positive observation scale")
    if not np.isfinite(obs_clip) or obs_clip < 0:
        raise UserError(f"policy.init: {path}: obs_clip {obs_clip}, expected a finite number >= 0")
    extras: dict[str, np.ndarray | np.generic] = {"obs_clip": np.float64(obs_clip)} if obs_clip else {}
    return Policy(params, obs_mean, obs_std, None, extras)


def digest(initial: Policy) -> str:
    """What a checkpoint of a trial that started from `initial` must match."""
    arrays = (initial.params, initial.obs_mean, initial.obs_std, np.float64(initial.obs_clip))
    return hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()
