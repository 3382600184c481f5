"""The wire format between coordinator and workers: typed, versioned, no code on decode.

A message is
    b"CHOR" | u16 version | u32 header length | header (UTF-8 JSON) | array buffers
The header names the message kind, its scalar fields and, for each array, its dtype and shape.
Arrays are raw little-endian buffers laid end to end in the order the message type declares.
`decode` checks every byte count, dtype, shape and field before anything reads the data, and
raises `ProtocolError` (and nothing else) on bad input.
"""

from __future__ import annotations

import json
import math
import struct
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from workers.policies import PolicySpec

MAGIC = b"CHOR"
VERSION = 1
MAX_MESSAGE_BYTES = 64 * 2**20
MAX_HEADER_BYTES = 64 * 2**10
_PREFIX = struct.Struct("<4sHI")

JobId = Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9_.:/-]+$")


class ProtocolError(ValueError):
    """A message that is not a well-formed, valid choreograph message."""


def _check_policy(params: np.ndarray, obs_mean: np.ndarray, obs_std: np.ndarray) -> None:
    """What a job's policy must be for a worker to run it."""
    if obs_mean.shape != obs_std.shape:
        raise ValueError(f"obs_mean {obs_mean.shape} and obs_std {obs_std.shape} differ in shape")
    if not (np.isfinite(params).all() and np.isfinite(obs_mean).all()):
        raise ValueError("params and obs_mean must be finite")
    if not (np.isfinite(obs_std).all() and (obs_std > 0).all()):
        raise ValueError("obs_std must be finite and positive")


class Message(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, arbitrary_types_allowed=True)
    KIND: ClassVar[str]
    ARRAYS: ClassVar[dict[str, tuple[str, int]]] = {}  # field -> (little-endian dtype, ndim)


class RolloutJob(Message):
    """Evaluate each row of `params` on the episodes seeded by the same row of `seeds`."""

    KIND: ClassVar[str] = "rollout_job"
    ARRAYS: ClassVar[dict[str, tuple[str, int]]] = {
        "params": ("<f8", 2),
        "obs_mean": ("<f8", 1),
        "obs_std": ("<f8", 1),
        "seeds": ("<i8", 2),
    }
    job_id: str = JobId
    task: str = Field(max_length=100)
    policy: PolicySpec
    params: np.ndarray
    obs_mean: np.ndarray
    obs_std: np.ndarray
    seeds: np.ndarray

    @model_validator(mode="after")
    def _consistent(self) -> RolloutJob:
        if self.params.shape[0] == 0 or self.params.shape[0] != self.seeds.shape[0]:
            raise ValueError(
                f"params {self.params.shape} and seeds {self.seeds.shape} need the same non-zero row count"
            )
        if self.seeds.shape[1] == 0 or (self.seeds < 0).any():
            raise ValueError("each candidate needs at least one non-negative episode seed")
        _check_policy(self.params, self.obs_mean, self.obs_std)
        return self


class RolloutResult(Message):
    """Per candidate (row) of a RolloutJob: episode returns and lengths, observation statistics."""

    KIND: ClassVar[str] = "rollout_result"
    ARRAYS: ClassVar[dict[str, tuple[str, int]]] = {
        "returns": ("<f8", 2),
        "lengths": ("<i8", 2),
        "obs_count": ("<i8", 1),
        "obs_mean": ("<f8", 2),
        "obs_m2": ("<f8", 2),
    }
    job_id: str = JobId
    worker: str = Field(max_length=200)
    seconds: float = Field(ge=0)
    returns: np.ndarray
    lengths: np.ndarray
    obs_count: np.ndarray
    obs_mean: np.ndarray
    obs_m2: np.ndarray

    @model_validator(mode="after")
    def _consistent(self) -> RolloutResult:
        rows = self.returns.shape[0]
        if self.lengths.shape != self.returns.shape:
            raise ValueError(f"lengths {self.lengths.shape} must match returns {self.returns.shape}")
        if (
            self.obs_count.shape != (rows,)
            or self.obs_mean.shape[0] != rows
            or self.obs_m2.shape != self.obs_mean.shape
        ):
            raise ValueError("observation statistics need one row per candidate")
        if (self.lengths < 1).any() or (self.obs_count != self.lengths.sum(axis=1)).any():
            raise ValueError("episode lengths must be positive and sum to obs_count")
        if not (
            np.isfinite(self.returns).all() and np.isfinite(self.obs_mean).all() and np.isfinite(self.obs_m2).all()
        ):
            raise ValueError("returns and observation statistics must be finite")
        if (self.obs_m2 < 0).any():
            raise ValueError("obs_m2 must be non-negative")
        return self


class CollectJob(Message):
    """Continue each slot (one task copy) for `frames` steps of the stochastic policy (PPO)."""

    KIND: ClassVar[str] = "collect_job"
    ARRAYS: ClassVar[dict[str, tuple[str, int]]] = {
        "params": ("<f8", 1),
        "log_std": ("<f8", 1),
        "obs_mean": ("<f8", 1),
        "obs_std": ("<f8", 1),
        "slots": ("<i8", 1),
        "started": ("|u1", 1),
        "physics": ("<f8", 2),
        "obs": ("<f8", 2),
        "steps": ("<i8", 1),
        "episodes": ("<i8", 1),
        "episode_returns": ("<f8", 1),
    }
    job_id: str = JobId
    task: str = Field(max_length=100)
    policy: PolicySpec
    frames: int = Field(ge=1, le=100_000)
    obs_clip: float = Field(gt=0)
    reset_seed: int = Field(ge=0, lt=2**63)
    noise_seed: int = Field(ge=0, lt=2**63)
    params: np.ndarray
    log_std: np.ndarray
    obs_mean: np.ndarray
    obs_std: np.ndarray
    slots: np.ndarray
    started: np.ndarray
    physics: np.ndarray
    obs: np.ndarray
    steps: np.ndarray
    episodes: np.ndarray
    episode_returns: np.ndarray

    @model_validator(mode="after")
    def _consistent(self) -> CollectJob:
        n = self.slots.shape[0]
        if n == 0 or n > 1024:
            raise ValueError(f"a job holds 1 to 1024 slots, got {n}")
        per_slot = (self.started, self.physics, self.obs, self.steps, self.episodes, self.episode_returns)
        if any(a.shape[0] != n for a in per_slot):
            raise ValueError("every slot array needs one row per slot")
        if self.obs_mean.shape != self.obs_std.shape or self.obs.shape[1] != self.obs_mean.shape[0]:
            raise ValueError("obs, obs_mean and obs_std must agree on the observation size")
        if (self.slots < 0).any() or (self.steps < 0).any() or (self.episodes < 0).any() or (self.started > 1).any():
            raise ValueError("slots, steps and episodes must be non-negative; started 0 or 1")
        arrays = (self.params, self.log_std, self.obs_mean, self.physics, self.obs, self.episode_returns)
        if not all(np.isfinite(a).all() for a in arrays):
            raise ValueError("params, log_std, normalizer and slot states must be finite")
        if not (np.isfinite(self.obs_std).all() and (self.obs_std > 0).all()):
            raise ValueError("obs_std must be finite and positive")
        if self.slots.shape[0] * self.frames * max(self.obs.shape[1], 1) > 2**25:
            raise ValueError("the job would collect more than 2**25 observation values")
        return self


class Trajectories(Message):
    """What a CollectJob collected, per slot in job order, and where each slot now stands."""

    KIND: ClassVar[str] = "trajectories"
    ARRAYS: ClassVar[dict[str, tuple[str, int]]] = {
        "obs": ("<f8", 3),
        "actions": ("<f8", 3),
        "rewards": ("<f8", 2),
        "terminated": ("|u1", 2),
        "truncated": ("|u1", 2),
        "final_obs": ("<f8", 2),
        "final_at": ("<i8", 2),
        "episode_returns": ("<f8", 1),
        "episode_lengths": ("<i8", 1),
        "end_physics": ("<f8", 2),
        "end_obs": ("<f8", 2),
        "end_steps": ("<i8", 1),
        "end_episodes": ("<i8", 1),
        "end_episode_returns": ("<f8", 1),
    }
    job_id: str = JobId
    worker: str = Field(max_length=200)
    seconds: float = Field(ge=0)
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    final_obs: np.ndarray  # one row per step that ended an episode, in (slot, step) order
    final_at: np.ndarray  # (K, 2): slot row and step of each
    episode_returns: np.ndarray
    episode_lengths: np.ndarray
    end_physics: np.ndarray
    end_obs: np.ndarray
    end_steps: np.ndarray
    end_episodes: np.ndarray
    end_episode_returns: np.ndarray

    @model_validator(mode="after")
    def _consistent(self) -> Trajectories:
        slots, frames, obs_dim = self.obs.shape
        if self.actions.shape[:2] != (slots, frames) or any(
            a.shape != (slots, frames) for a in (self.rewards, self.terminated, self.truncated)
        ):
            raise ValueError("obs, actions, rewards, terminated and truncated must share (slots, frames)")
        ended = (self.terminated | self.truncated).astype(bool)
        if (self.terminated > 1).any() or (self.truncated > 1).any() or (self.terminated & self.truncated).any():
            raise ValueError("terminated and truncated must be 0 or 1, and not both")
        where = np.argwhere(ended)
        if self.final_at.shape != where.shape or not np.array_equal(self.final_at, where):
            raise ValueError("final_at must list exactly the steps that ended an episode, in order")
        if self.final_obs.shape != (len(where), obs_dim):
            raise ValueError(f"final_obs must be ({len(where)}, {obs_dim})")
        if self.episode_lengths.shape != self.episode_returns.shape or (self.episode_lengths < 1).any():
            raise ValueError("episode_returns and episode_lengths must match, lengths positive")
        ends = (self.end_physics, self.end_obs, self.end_steps, self.end_episodes, self.end_episode_returns)
        if any(a.shape[0] != slots for a in ends) or self.end_obs.shape[1] != obs_dim:
            raise ValueError("end state needs one row per slot")
        floats = (
            self.obs,
            self.actions,
            self.rewards,
            self.final_obs,
            self.episode_returns,
            self.end_physics,
            self.end_obs,
            self.end_episode_returns,
        )
        if not all(np.isfinite(a).all() for a in floats):
            raise ValueError("trajectories must be finite")
        return self


class MotionJob(Message):
    """Record one episode of a policy, acting on its mean (no exploration noise), for the dashboard:
    the world pose of every body at every frame."""

    KIND: ClassVar[str] = "motion_job"
    ARRAYS: ClassVar[dict[str, tuple[str, int]]] = {"params": ("<f8", 1), "obs_mean": ("<f8", 1), "obs_std": ("<f8", 1)}
    job_id: str = JobId
    task: str = Field(max_length=100)
    policy: PolicySpec
    obs_clip: float = Field(ge=0, description="0: observations are not clipped")
    seed: int = Field(ge=0, lt=2**31)
    params: np.ndarray
    obs_mean: np.ndarray
    obs_std: np.ndarray

    @model_validator(mode="after")
    def _consistent(self) -> MotionJob:
        _check_policy(self.params, self.obs_mean, self.obs_std)
        return self


class Motion(Message):
    """A recorded episode: body positions and orientations (MuJoCo's xpos, xquat as w x y z) per
    frame, the reset state first."""

    KIND: ClassVar[str] = "motion"
    ARRAYS: ClassVar[dict[str, tuple[str, int]]] = {"xpos": ("<f8", 3), "xquat": ("<f8", 3)}
    job_id: str = JobId
    worker: str = Field(max_length=200)
    seconds: float = Field(ge=0)
    episode_return: float
    frame_dt: float = Field(gt=0)
    xpos: np.ndarray
    xquat: np.ndarray

    @model_validator(mode="after")
    def _consistent(self) -> Motion:
        frames, bodies, three = self.xpos.shape
        if frames < 1 or three != 3 or self.xquat.shape != (frames, bodies, 4):
            raise ValueError(f"xpos {self.xpos.shape} and xquat {self.xquat.shape} must be (frames, bodies, 3 and 4)")
        if not (np.isfinite(self.xpos).all() and np.isfinite(self.xquat).all() and math.isfinite(self.episode_return)):
            raise ValueError("poses and the return must be finite")
        return self


class JobError(Message):
    """A job the worker could not run (bad job, or a failure inside the rollout)."""

    KIND: ClassVar[str] = "job_error"
    job_id: str = Field(max_length=200)
    reason: str = Field(max_length=4000)


MESSAGE_TYPES: dict[str, type[Message]] = {
    m.KIND: m for m in (RolloutJob, RolloutResult, CollectJob, Trajectories, MotionJob, Motion, JobError)
}


def encode(message: Message) -> bytes:
    fields = message.model_dump(mode="json", exclude=set(message.ARRAYS))
    buffers, descriptors = [], []
    for name, (dtype, ndim) in message.ARRAYS.items():
        array = np.ascontiguousarray(getattr(message, name), dtype=dtype)
        if array.ndim != ndim:
            raise ValueError(f"{message.KIND}.{name} must have {ndim} dimensions, has {array.ndim}")
        descriptors.append([name, dtype, list(array.shape)])
        buffers.append(array.tobytes())
    header = json.dumps({"kind": message.KIND, "fields": fields, "arrays": descriptors}).encode()
    return b"".join([_PREFIX.pack(MAGIC, VERSION, len(header)), header, *buffers])


def decode(data: bytes, *expected: type[Message]) -> Message:
    """Parse and validate one message; `expected` restricts the kinds accepted."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message of {len(data)} bytes exceeds the {MAX_MESSAGE_BYTES}-byte limit")
    if len(data) < _PREFIX.size:
        raise ProtocolError(f"message of {len(data)} bytes is shorter than the {_PREFIX.size}-byte prefix")
    magic, version, header_len = _PREFIX.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError("not a choreograph message (bad magic bytes)")
    if version != VERSION:
        raise ProtocolError(f"protocol version {version}, this side speaks {VERSION}")
    if header_len > MAX_HEADER_BYTES or _PREFIX.size + header_len > len(data):
        raise ProtocolError(f"header length {header_len} is out of bounds")
    try:
        header = json.loads(data[_PREFIX.size : _PREFIX.size + header_len])
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(f"header is not UTF-8 JSON: {exc}") from None
    if not isinstance(header, dict) or set(header) != {"kind", "fields", "arrays"}:
        raise ProtocolError("header must be an object with exactly: kind, fields, arrays")
    kind_type = MESSAGE_TYPES.get(header["kind"]) if isinstance(header["kind"], str) else None
    if kind_type is None or (expected and kind_type not in expected):
        wanted = ", ".join(m.KIND for m in expected or MESSAGE_TYPES.values())
        raise ProtocolError(f"unexpected message kind {header['kind']!r}; expected {wanted}")
    if not isinstance(header["fields"], dict) or set(header["fields"]) & set(kind_type.ARRAYS):
        raise ProtocolError("fields must be an object that does not repeat array names")
    arrays = _read_arrays(data, _PREFIX.size + header_len, header["arrays"], kind_type)
    try:
        return kind_type.model_validate({**header["fields"], **arrays})
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or kind_type.KIND}: {e['msg']}" for e in exc.errors())
        raise ProtocolError(f"invalid {kind_type.KIND}: {problems}") from None


def _read_arrays(data: bytes, offset: int, descriptors: object, kind_type: type[Message]) -> dict[str, np.ndarray]:
    spec = kind_type.ARRAYS
    if not isinstance(descriptors, list) or [d[0] if isinstance(d, list) and d else None for d in descriptors] != list(
        spec
    ):
        raise ProtocolError(f"{kind_type.KIND} arrays must be, in order: {', '.join(spec) or 'none'}")
    arrays = {}
    for descriptor in descriptors:
        if len(descriptor) != 3:
            raise ProtocolError(f"array descriptor {descriptor!r} must be [name, dtype, shape]")
        name, dtype, shape = descriptor
        want_dtype, ndim = spec[name]
        if dtype != want_dtype:
            raise ProtocolError(f"array {name} has dtype {dtype!r}, expected {want_dtype!r}")
        if not (
            isinstance(shape, list) and len(shape) == ndim and all(type(n) is int and 0 <= n < 2**31 for n in shape)
        ):
            raise ProtocolError(f"array {name} shape {shape!r} must be {ndim} non-negative integers")
        count = math.prod(shape)
        nbytes = count * np.dtype(dtype).itemsize
        if offset + nbytes > len(data):
            raise ProtocolError(f"array {name} needs {nbytes} bytes, {len(data) - offset} remain")
        arrays[name] = np.frombuffer(data, dtype=dtype, count=count, offset=offset).reshape(shape)
        offset += nbytes
    if offset != len(data):
        raise ProtocolError(f"{len(data) - offset} trailing bytes after the arrays")
    return arrays
