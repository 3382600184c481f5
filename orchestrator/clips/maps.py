"""Which BVH joint each of a character's bodies follows: a MAP.yaml, or a built-in map chosen by the
skeleton's joint names (GAMES-105's, CMU's BVH conversion's, LAFAN1's, Mixamo's `mixamorig:`)."""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from orchestrator.errors import UserError


class Weights(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    position: float = Field(1.0, ge=0, le=1e6, description="the IK's cost on the body origin's position error")
    orientation: float = Field(0.0, ge=0, le=1e6, description="its cost on the orientation error from rest")


class BodyMap(BaseModel):
    """bodies: {CHARACTER_BODY: BVH_JOINT}; weights: {CHARACTER_BODY: {position, orientation}}."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    bodies: dict[str, str] = Field(min_length=1)
    weights: dict[str, Weights] = Field(default_factory=dict)

    def weight(self, body: str) -> Weights:
        return self.weights.get(body, Weights())


def _humanoid(names: dict[str, str], sides: tuple[str, str]) -> BodyMap:
    """choreograph's humanoid's bodies onto a skeleton's joints `names` for its pelvis, torso, head
    and limbs ({side}: how the skeleton spells right and left, `sides`). The feet and the pelvis also
    follow their joints' turn from the skeleton's rest pose, which stands upright with its feet
    forward as the humanoid does."""
    bodies = {"pelvis": names["pelvis"], "torso": names["torso"], "head": names["head"]}
    for side, spelled in zip(("right", "left"), sides):
        for body in ("thigh", "shin", "foot", "upper_arm", "forearm", "hand"):
            bodies[f"{side}_{body}"] = names[body].format(side=spelled)
    turns = Weights(orientation=0.3)
    return BodyMap(bodies=bodies, weights=dict.fromkeys(("pelvis", "torso", "right_foot", "left_foot"), turns))


BUILT_IN = {
    "games105": _humanoid(
        {
            "pelvis": "RootJoint", "torso": "lowerback_torso", "head": "torso_head", "thigh": "{side}Hip",
            "shin": "{side}Knee", "foot": "{side}Ankle", "upper_arm": "{side}Shoulder", "forearm": "{side}Elbow",
            "hand": "{side}Wrist",
        },
        ("r", "l"),
    ),
    "cmu": _humanoid(
        {
            "pelvis": "Hips", "torso": "Spine1", "head": "Neck1", "thigh": "{side}UpLeg", "shin": "{side}Leg",
            "foot": "{side}Foot", "upper_arm": "{side}Arm", "forearm": "{side}ForeArm", "hand": "{side}Hand",
        },
        ("Right", "Left"),
    ),
    "lafan1": _humanoid(
        {
            "pelvis": "Hips", "torso": "Spine2", "head": "Head", "thigh": "{side}UpLeg", "shin": "{side}Leg",
            "foot": "{side}Foot", "upper_arm": "{side}Arm", "forearm": "{side}ForeArm", "hand": "{side}Hand",
        },
        ("Right", "Left"),
    ),
    "mixamo": _humanoid(
        {
            "pelvis": "mixamorig:Hips", "torso": "mixamorig:Spine2", "head": "mixamorig:Neck",
            "thigh": "mixamorig:{side}UpLeg", "shin": "mixamorig:{side}Leg", "foot": "mixamorig:{side}Foot",
            "upper_arm": "mixamorig:{side}Arm", "forearm": "mixamorig:{side}ForeArm",
            "hand": "mixamorig:{side}Hand",
        },
        ("Right", "Left"),
    ),
}  # fmt: skip


def read(path: Path) -> BodyMap:
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the map: {getattr(exc, 'strerror', None) or exc}") from None
    except yaml.YAMLError as exc:
        raise UserError(f"{path}: not YAML: {exc}") from None
    try:
        body_map = BodyMap.model_validate(raw)
    except ValidationError as exc:
        error = exc.errors()[0]
        where = ".".join(str(part) for part in error["loc"]) or "the map"
        raise UserError(f"{path}: {where}: {error['msg']}") from None
    unmapped = sorted(set(body_map.weights) - set(body_map.bodies))
    if unmapped:
        raise UserError(f"{path}: weights: {', '.join(unmapped)} not in bodies")
    return body_map


def recognize(joints: tuple[str, ...], source: str) -> BodyMap:
    """The built-in map whose joints the skeleton has; raises UserError listing both."""
    have = set(joints)
    for body_map in BUILT_IN.values():
        if set(body_map.bodies.values()) <= have:
            return body_map
    raise UserError(
        f"{source}: no built-in map ({', '.join(BUILT_IN)}) fits this skeleton; give one with --map MAP.yaml "
        f"(bodies: {{CHARACTER_BODY: BVH_JOINT}}). Its joints: {', '.join(joints)}"
    )
