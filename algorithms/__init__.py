"""The algorithms a sweep file can name: every module of this package is one, named by its file
(`algorithms/common/` holds what they share). A module is imported only when a sweep names it
(PPO's brings in torch), and declares `ALGORITHM`, its `AlgorithmSpec`."""

from __future__ import annotations

import importlib
import pkgutil
from functools import cache
from typing import Any

from algorithms.common.interface import AlgorithmSpec


@cache
def names() -> tuple[str, ...]:
    return tuple(sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.ispkg))


@cache
def get(name: str) -> AlgorithmSpec[Any]:
    if name not in names():
        raise KeyError(f"unknown algorithm {name!r}")
    spec = importlib.import_module(f"{__name__}.{name}").ALGORITHM
    if not isinstance(spec, AlgorithmSpec):
        raise TypeError(f"algorithms/{name}.py: ALGORITHM must be an AlgorithmSpec")
    return spec
