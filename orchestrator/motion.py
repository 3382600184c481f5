"""Motion on the coordinator's side: tracking tasks in sweep files (`task: {imitate: walk}`), read
from files and checked here, and the a_hat of a feedback or time_varying policy read from its samcon
or mpc trial.

A clip is a name (one of the humanoid clips pybullet's data files carry, `choreograph[motion]`) or a
path to a DeepMimic clip; a character is `humanoid` (choreograph's own, DeepMimic's skeleton) or an
MJCF file with a joint map. Paths are relative to the sweep file's folder; a run directory keeps
them absolute, so `resume` reads the same files. The coordinator reads the files, builds the task
once to check it, and sends its contents in every job (an ImitateSpec).
"""

from __future__ import annotations

import difflib
import importlib.util
from functools import cache
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag

from orchestrator.errors import UserError
from workers.contract.motion import MAX_CLIP_CHARS, MAX_XML_CHARS, ImitateOptions, ImitateSpec
from workers.contract.policies import PolicySpec
from workers.contract.policies.feedback import FeedbackPolicy
from workers.contract.policies.time_varying import TimeVaryingPolicy
from workers.contract.tasks import TaskSpec
from workers.simulation.motion.character import HUMANOID_END_EFFECTORS, CharacterError, humanoid_xml
from workers.simulation.motion.clip import JOINTS, NAMED, ClipError, parse
from workers.simulation.tasks import task_info


class CharacterFile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    xml: str = Field(min_length=1, description="an MJCF file; its first joint is the root's free joint")
    joints: dict[str, str] = Field(
        default_factory=dict,
        description="DeepMimic's joint -> the model's joint (none with a clip of the model's generalized positions)",
    )
    end_effectors: list[str] = Field(default_factory=list, description="bodies whose positions the reward tracks")


class ImitateConfig(ImitateOptions):
    imitate: str = Field(min_length=1, description=f"a clip: one of {', '.join(NAMED)}, or a path")
    character: Annotated[
        Annotated[Literal["humanoid"], Tag("humanoid")] | Annotated[CharacterFile, Tag("file")],
        Discriminator(lambda value: "humanoid" if isinstance(value, str) else "file"),
    ] = "humanoid"


def anchor_paths(task: Any, base: Path) -> Any:
    """`task` (a sweep file's raw value) with its relative paths made absolute against `base`."""
    if not isinstance(task, dict):
        return task
    task = dict(task)
    if isinstance(task.get("imitate"), str) and task["imitate"] not in NAMED:
        task["imitate"] = str((base / task["imitate"]).resolve())
    character = task.get("character")
    if isinstance(character, dict) and isinstance(character.get("xml"), str):
        task["character"] = {**character, "xml": str((base / character["xml"]).resolve())}
    return task


def anchor_policy(policy: Any, base: Path) -> Any:
    """The trial folders a policy names (the `a_hat` of a feedback or time_varying policy, the `init`
    an mlp starts from) made absolute against `base`."""
    if not isinstance(policy, dict):
        return policy
    return {
        **policy,
        **{key: str((base / policy[key]).resolve()) for key in ("a_hat", "init") if isinstance(policy.get(key), str)},
    }


def clip_file(name: str) -> Path:
    """Where a named clip is: pybullet's data files, found without running any of pybullet's code."""
    found = importlib.util.find_spec("pybullet_data")
    if found is None or not found.submodule_search_locations:
        raise UserError(
            f"task.imitate: {name!r} is one of the clips in pybullet's data files, which are not installed; "
            "install them with: pip install 'choreograph[motion]'"
        )
    return Path(list(found.submodule_search_locations)[0]) / "data" / "motions" / f"humanoid3d_{name}.txt"


def _read(path: Path, limit: int, what: str) -> str:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the {what}: {getattr(exc, 'strerror', None) or exc}") from None
    if len(text) > limit:
        raise UserError(f"{path}: the {what} has {len(text)} characters; at most {limit} travel in a job")
    return text


def resolve(task: str | ImitateConfig) -> TaskSpec:
    """The task as jobs carry it, checked by building it; raises UserError."""
    if isinstance(task, str):
        return task
    return _resolve(task.model_dump_json())


@cache
def _resolve(config_json: str) -> ImitateSpec:
    config = ImitateConfig.model_validate_json(config_json)
    path = clip_file(config.imitate) if config.imitate in NAMED else Path(config.imitate)
    if not path.exists() and not path.suffix:
        hint = difflib.get_close_matches(path.name, NAMED, n=1)
        raise UserError(
            f"task.imitate: {path.name!r} is neither a clip file nor a named clip; expected one of: "
            f"{', '.join(NAMED)}{f'; did you mean {hint[0]!r}?' if hint else ''}"
        )
    clip_text = _read(path, MAX_CLIP_CHARS, "clip")
    try:
        clip = parse(clip_text, str(path))
    except ClipError as exc:
        raise UserError(f"task.imitate: {exc}") from None
    if isinstance(config.character, CharacterFile):
        xml_path = Path(config.character.xml)
        character, xml = str(xml_path), _read(xml_path, MAX_XML_CHARS, "character model")
        joints, effectors = config.character.joints, tuple(config.character.end_effectors)
        if not joints and not clip.generalized:
            raise UserError("task.character.joints: a DeepMimic clip needs a joint map onto the model's joints")
        joints = joints or {name: name for name, _ in clip.joints}
    else:
        character, xml = "humanoid", humanoid_xml()
        joints, effectors = {name: name for name, _ in JOINTS}, HUMANOID_END_EFFECTORS
    options = config.model_dump(exclude={"imitate", "character"})
    spec = ImitateSpec(
        **options,
        clip=config.imitate,
        clip_text=clip_text,
        character=character,
        character_xml=xml,
        joints=tuple(joints.items()),
        end_effectors=effectors,
    )
    try:
        task_info(spec)
    except ClipError as exc:
        raise UserError(f"task.imitate: {exc}") from None
    except CharacterError as exc:
        raise UserError(f"task.character: {exc}") from None
    return spec


def resolve_policy(policy: PolicySpec, task: TaskSpec) -> PolicySpec:
    """The policy as jobs carry it: a feedback policy, or a time_varying one with an `a_hat`, with
    that samcon or mpc trial's sequence read and checked against the task (a time_varying one's
    first `steps` rows); raises UserError."""
    if not isinstance(policy, FeedbackPolicy | TimeVaryingPolicy):
        return policy
    if policy.offsets:
        raise UserError("policy.offsets: set from policy.a_hat, not in the sweep file")
    if policy.a_hat is None:
        return policy
    offsets = _sequence(Path(policy.a_hat), task)
    if isinstance(policy, TimeVaryingPolicy):
        if policy.steps > len(offsets):
            raise UserError(f"policy.steps: {policy.steps}, and policy.a_hat's sequence has {len(offsets)} steps")
        offsets = offsets[: policy.steps]
    return policy.model_copy(update={"offsets": tuple(map(tuple, offsets.tolist()))})


def _sequence(folder: Path, task: TaskSpec) -> np.ndarray:
    """The actions of the samcon or mpc trial in `folder`, checked against the task."""
    path, config_path = folder / "best_policy.npz", folder / "config.yaml"
    try:
        config = yaml.safe_load(config_path.read_text())
        with np.load(path, allow_pickle=False) as arrays:
            # a row per step reconstructed: `tracking`, or `errors` in trials of earlier releases
            done = arrays["tracking"] if "tracking" in arrays else arrays["errors"]
            offsets = np.asarray(arrays["offsets"], dtype=np.float64)
    except (OSError, ValueError, KeyError, yaml.YAMLError) as exc:
        raise UserError(f"policy.a_hat: {folder} is not a samcon or mpc trial's folder: {exc}") from None
    clip = config.get("task", {}).get("imitate") if isinstance(config, dict) else None
    if not isinstance(task, ImitateSpec) or clip != task.clip:
        raise UserError(f"policy.a_hat: {folder} reconstructed clip {clip!r}, and this trial's task is another")
    act_dim = task_info(task).act_dim
    if offsets.ndim != 2 or offsets.shape[1] != act_dim or not np.isfinite(offsets).all():
        raise UserError(f"{path}: offsets of shape {offsets.shape}, expected (steps, {act_dim}), finite")
    if len(done) != len(offsets):
        raise UserError(f"{path}: the trial ran {len(done)} of its {len(offsets)} steps; let it finish")
    return offsets
