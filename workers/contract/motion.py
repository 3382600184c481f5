"""The imitation task as it travels: the clip and the character themselves, and the task's options.

The coordinator reads the clip and character files (and checks them) and puts their contents in
every job, so a worker on any host needs no files and runs exactly what the coordinator checked.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

MAX_CLIP_CHARS = 600_000
MAX_XML_CHARS = 200_000
FROM_CLIP_START = {"time": 0.0}  # reset options that start a tracking task's episode at the clip's start

# What a tracking task measures at every step, the columns of its tracking rows in this order: the
# tracking errors as MimicKit reports them and the end-effector error as DeepMimic's reward measures
# it, the reward's terms (each exp(-scale * error), the
# `Reward` below), and whether the step failed ProtoMotions' rule (1.0) or not (0.0). Every result
# that runs episodes on a tracking task carries such rows (workers/contract/kinds.py);
# workers/simulation/motion/imitate.py says how each is measured.
ERROR_UNITS = {
    "root_error": "m",
    "root_rotation_error": "rad",
    "body_error": "m",
    "body_rotation_error": "rad",
    "joint_angle_error": "rad",
    "joint_velocity_error": "rad/s",
    "end_effector_error": "m",
}
TRACKING_ERRORS = tuple(ERROR_UNITS)
REWARD_TERMS = ("pose_reward", "velocity_reward", "end_effector_reward", "root_reward", "com_reward")
TRACKING_COLUMNS = (*TRACKING_ERRORS, *REWARD_TERMS, "failed")
# What a trial's metrics rows add on a tracking task: each error's and term's mean, and `success`,
# the share that did not fail.
TRACKING_METRICS = (*TRACKING_ERRORS, "success", *REWARD_TERMS)


class Reward(BaseModel):
    """DeepMimic's tracking reward: sum over terms of weight * exp(-scale * error), divided by the
    sum of the weights (the values of its published code, cSceneImitate::CalcRewardImitate)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    pose_weight: float = Field(0.5, ge=0, description="joint rotations (per-joint weights as DeepMimic's)")
    pose_scale: float = Field(2.0, ge=0, description="scale of the squared rotation-angle error")
    velocity_weight: float = Field(0.05, ge=0, description="joint angular velocities")
    velocity_scale: float = Field(0.1, ge=0, description="scale of the squared velocity error")
    end_effector_weight: float = Field(0.15, ge=0, description="hand and foot positions")
    end_effector_scale: float = Field(
        10.0, ge=0, description="scale of the sum over end effectors of their squared position errors (m^2)"
    )
    root_weight: float = Field(0.2, ge=0, description="root position, rotation and velocities")
    root_scale: float = Field(5.0, ge=0, description="scale of the root error")
    com_weight: float = Field(0.1, ge=0, description="centre-of-mass velocity")
    com_scale: float = Field(10.0, ge=0, description="scale of the centre-of-mass velocity error")


class ImitateOptions(BaseModel):
    """What a tracking task's sweep-file entry sets besides its clip and character."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    reward: Reward = Field(default_factory=Reward)
    early_termination: bool | None = Field(
        None,
        description="end an episode when a body other than the feet touches the ground "
        "(default: on, except for crawl, roll and the getup clips)",
    )
    fall_bodies: tuple[str, ...] | None = Field(
        None,
        max_length=1000,
        description="the bodies whose touching the ground is a fall (default: every body but the feet; "
        "DeepMimic's humanoid: pelvis, torso, head)",
    )
    reference_init: bool = Field(True, description="start each episode at a seeded random time of the clip")
    control_hz: float = Field(30.0, gt=0, le=1000, description="PD targets per second (DeepMimic: 30)")
    episode_seconds: float = Field(10.0, gt=0, le=3600, description="episode length for looping clips")
    perturb_start: float = Field(
        0.0, ge=0, le=10, description="standard deviation (m/s) of a push to the root at each episode start, seeded"
    )


class ImitateSpec(ImitateOptions):
    """A tracking task, complete: what a worker builds its environment from."""

    clip: str = Field(max_length=1000, description="the clip's name or path, as the sweep file gives it")
    clip_text: str = Field(max_length=MAX_CLIP_CHARS)
    character: str = Field(max_length=1000)
    character_xml: str = Field(max_length=MAX_XML_CHARS)
    joints: tuple[tuple[str, str], ...]  # DeepMimic's joint -> the model's joint
    end_effectors: tuple[str, ...]

    @property
    def label(self) -> str:
        return f"imitate {self.clip} ({self.character})"
