"""What a worker says about itself before it gets a job: its versions and its physics.

The coordinator asks each worker that joins, on the worker's own environment key, with the tasks
it is about to run (a Probe); the worker answers with its Environment: the versions of what decides
its numbers, a digest of its linear algebra and math on fixed inputs (the same versions compute
apart on CPUs of other instruction sets), and a fingerprint of a short fixed rollout of each task.
Both travel as JSON, checked by these models; `decode` raises ProtocolError and nothing else.
"""

from __future__ import annotations

from typing import Annotated, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from workers.contract.motion import ImitateSpec
from workers.contract.wire import MAX_MESSAGE_BYTES, ProtocolError

MAX_TASKS = 256
Version = Annotated[str, Field(max_length=100)]


class Probe(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)
    tasks: tuple[Annotated[str, Field(max_length=100)] | ImitateSpec, ...] = Field(min_length=1, max_length=MAX_TASKS)


class Fingerprint(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)
    task: str = Field(max_length=2200)
    digest: str = Field(pattern=r"^[0-9a-f]{64}$")


class Environment(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)
    choreograph: Version
    protocol: int = Field(ge=0)
    mujoco: Version
    gymnasium: Version
    numpy: Version
    numerics: str = Field(pattern=r"^[0-9a-f]{64}$")
    physics: tuple[Fingerprint, ...] = Field(max_length=MAX_TASKS)

    def differences(self, other: Environment) -> list[str]:
        """What differs in `other`, said from here: "mujoco 3.3.2 (here 4.0.1)"."""
        out = [
            f"{name} {getattr(other, name)} (here {getattr(self, name)})"
            for name in ("choreograph", "protocol", "mujoco", "gymnasium", "numpy")
            if getattr(self, name) != getattr(other, name)
        ]
        if other.numerics != self.numerics:
            out.append("its numerics (matrix products and NumPy's math compute other bits: another CPU's kernels?)")
        theirs = {f.task: f.digest for f in other.physics}
        out += [f"the physics of {f.task}" for f in self.physics if theirs.get(f.task) != f.digest]
        return out


M = TypeVar("M", Probe, Environment)


def encode(message: Probe | Environment) -> bytes:
    return message.model_dump_json().encode()


def decode(data: bytes, expected: type[M]) -> M:
    if len(data) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message of {len(data)} bytes exceeds the {MAX_MESSAGE_BYTES}-byte limit")
    try:
        return expected.model_validate_json(data)
    except (ValidationError, ValueError) as exc:
        raise ProtocolError(f"not a valid {expected.__name__}: {str(exc)[:500]}") from None
