"""The algorithms a sweep file can name, and how the trial loop builds each one."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pydantic import BaseModel

from algorithms.base import Algorithm
from algorithms.cma_es import CmaEs, CmaEsParams


@dataclass(frozen=True)
class AlgorithmEntry:
    params: type[BaseModel]
    build: Callable[[BaseModel, int, int, int], Algorithm]  # (params, n_params, obs_dim, seed)


ALGORITHMS: dict[str, AlgorithmEntry] = {
    "cma_es": AlgorithmEntry(CmaEsParams, CmaEs),
}
