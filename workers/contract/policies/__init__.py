"""Policies as flat parameter vectors: the registry of policy types.

Every module of this package that declares `POLICY` is a policy type, named by its spec's `type`
(workers/contract/policies/base.py says what a type declares). A policy is fixed by its spec and
the task's observation and action sizes; its parameters travel as one flat float64 vector whose
layout the type defines, so an optimizer can treat it as a point in R^n and a worker can rebuild the
same function from it. The sweep, the algorithms' declarations and the handlers read `TYPES`.
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import TYPE_CHECKING, Annotated, Union

import numpy as np
from pydantic import Field

from workers.contract.policies.base import Layout, PolicySpecBase, PolicyType


def _discover() -> dict[str, PolicyType]:
    types = {}
    for module in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        declared = getattr(importlib.import_module(f"{__name__}.{module.name}"), "POLICY", None)
        if isinstance(declared, PolicyType):
            types[declared.spec.model_fields["type"].default] = declared
    return types


TYPES: dict[str, PolicyType] = _discover()

if TYPE_CHECKING:
    PolicySpec = PolicySpecBase
else:
    # The sweep file's `policy:` block and a job's policy: one of the registered specs, by `type`.
    PolicySpec = Annotated[Union[tuple(t.spec for t in TYPES.values())], Field(discriminator="type")]  # noqa: UP007


def policy_type(spec: PolicySpecBase) -> PolicyType:
    return TYPES[spec.type]


def layout(spec: PolicySpecBase, obs_dim: int, act_dim: int) -> Layout:
    """Names and shapes of the parameter arrays, in the order they are packed."""
    return policy_type(spec).layout(spec, obs_dim, act_dim)


def num_params(spec: PolicySpecBase, obs_dim: int, act_dim: int) -> int:
    return sum(int(np.prod(shape)) for _, shape in layout(spec, obs_dim, act_dim))


def pack(spec: PolicySpecBase, obs_dim: int, act_dim: int, arrays: dict[str, np.ndarray]) -> np.ndarray:
    """The flat vector of named arrays, checked against the layout (the inverse of `unflatten`)."""
    expected = layout(spec, obs_dim, act_dim)
    got = [(name, tuple(np.shape(array))) for name, array in arrays.items()]
    if got != expected:
        raise ValueError(f"policy arrays {got} do not follow the layout {expected}")
    return np.concatenate([np.asarray(array, dtype=np.float64).ravel() for array in arrays.values()])


def unflatten(spec: PolicySpecBase, obs_dim: int, act_dim: int, theta: np.ndarray) -> dict[str, np.ndarray]:
    """Split a flat vector into contiguous named arrays (contiguity keeps BLAS on one code path)."""
    arrays, start = {}, 0
    for name, shape in layout(spec, obs_dim, act_dim):
        size = int(np.prod(shape))
        arrays[name] = np.ascontiguousarray(theta[start : start + size].reshape(shape), dtype=np.float64)
        start += size
    if start != theta.size:
        raise ValueError(f"policy expects {start} parameters, got {theta.size}")
    return arrays
