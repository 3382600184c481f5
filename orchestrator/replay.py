"""`choreograph replay`: roll out a saved policy of a run and show its motion in Rerun.

The policy is a trial's best_policy.npz, or with `--iteration I` the best policy as of iteration I
(kept by the dashboard for each motion it recorded). The rollout runs here, with the workers' own
code, on the policy's mean action from `reset(seed)` (an open-loop or feedback policy: from the
clip's start). On a tracking task the clip's reference moves beside the character as a ghost.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import yaml
from pydantic import ValidationError

from orchestrator import motion, scene
from orchestrator.dashboard import motion_blueprint, root_path
from orchestrator.errors import UserError
from orchestrator.rundir import read_policy
from orchestrator.sweep import resolved_policy
from orchestrator.sweep_schema import TrialConfig
from workers.contract import wire
from workers.contract.kinds import Record, Recorded
from workers.contract.motion import ImitateSpec
from workers.simulation.handlers import JobRunner
from workers.simulation.tasks import Task, task_info


def policy_file(run_dir: Path, trial_id: str, iteration: int | None) -> Path:
    folder = run_dir / "trials" / trial_id
    if not folder.is_dir():
        known = sorted(p.name for p in (run_dir / "trials").iterdir()) if (run_dir / "trials").is_dir() else []
        raise UserError(f"{run_dir}: no trial {trial_id!r}; trials: {', '.join(known) or 'none'}")
    if iteration is None:
        return folder / "best_policy.npz"
    kept = run_dir / "dashboard" / "policies" / trial_id
    path = kept / f"{iteration:08d}.npz"
    if not path.exists():
        have = sorted(int(p.stem) for p in kept.glob("*.npz")) if kept.is_dir() else []
        raise UserError(f"{path}: no policy kept for iteration {iteration}; kept: {have or 'none'}")
    return path


def trial_config(folder: Path) -> TrialConfig:
    """A trial folder's config.yaml (its config and seed) as a TrialConfig; raises UserError."""
    config_path = folder / "config.yaml"
    try:
        raw = yaml.safe_load(config_path.read_text())
        return TrialConfig.model_validate({k: v for k, v in raw.items() if k != "seed"})
    except (OSError, yaml.YAMLError, ValidationError, AttributeError) as exc:
        raise UserError(f"{config_path}: not a trial config: {exc}") from None


def motion_job(run_dir: Path, trial_id: str, iteration: int | None, seed: int) -> tuple[TrialConfig, wire.Job]:
    path = policy_file(run_dir, trial_id, iteration)
    config = trial_config(run_dir / "trials" / trial_id)
    task = motion.resolve(config.task)
    policy = resolved_policy(config.policy, task)
    info = task_info(task)
    try:
        saved = read_policy(path, policy, info.obs_dim, info.act_dim)
    except (OSError, KeyError, ValueError) as exc:
        raise UserError(f"{path}: not a policy of this trial: {exc}") from None
    try:
        record = Record(
            obs_clip=saved.obs_clip, seed=seed, params=saved.params, obs_mean=saved.obs_mean, obs_std=saved.obs_std
        )
        job = wire.Job(job_id=f"{trial_id}/replay", task=task, policy=policy, requests=(record,))
    except ValidationError as exc:
        raise UserError(f"{path}: {exc.errors()[0]['msg']}") from None
    return config, job


def record(trial_id: str, config: TrialConfig, job: wire.Job, rec: rr.RecordingStream) -> Recorded:
    """Roll the trial's policy out and log its scene and motion to `rec`, with a view that follows it."""
    [recorded] = JobRunner("replay").run(job).results
    assert isinstance(recorded, Recorded)
    task = Task(job.task)
    root = f"motion/{trial_id}"
    tracking = task.info.tracked
    rec.send_blueprint(motion_blueprint(root_path(task, root), tracking=tracking))
    scene.log_scene(rec, root, task.env.model, tracking)
    scene.log_recorded(rec, root, task.env.model, recorded, f"{root}/errors", None)
    task.env.close()
    return recorded


def record_clip(task: ImitateSpec, rec: rr.RecordingStream, cycles: int = 3) -> int:
    """Play a clip kinematically on its character (`cycles` times when it loops) and log its scene
    and motion to `rec`, at the clip's times; returns the number of frames."""
    played = Task(task)
    env = played.reference
    assert env is not None
    duration = env.clip.duration * (cycles if env.clip.loop else 1)
    times = np.arange(0.0, duration + 1e-9, env.dt)
    xpos, xquat = np.empty((len(times), env.model.nbody, 3)), np.empty((len(times), env.model.nbody, 4))
    for i, t in enumerate(times):
        env.set_reference(env.data, float(t))
        xpos[i], xquat[i] = env.data.xpos, env.data.xquat
    root = "motion/clip"
    rec.send_blueprint(motion_blueprint(root_path(played, root)))
    scene.log_geometry(rec, root, env.model)
    scene.log_motion(rec, root, env.model, times, xpos, xquat)
    return len(times)
