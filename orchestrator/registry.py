"""The algorithms a sweep file can name, and how the trial loop builds each one."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pydantic import BaseModel

from algorithms.base import Algorithm
from algorithms.cma_es import CmaEs, CmaEsParams
from algorithms.ppo_params import PpoParams


@dataclass(frozen=True)
class TrialShape:
    """What an algorithm needs to know of its trial besides its params."""

    obs_dim: int
    act_dim: int
    n_params: int
    hidden: list[int]  # the policy's hidden layers ([] for linear)
    seed: int
    env_steps: int | None  # budget
    iterations: int | None  # budget


def _ppo(params: PpoParams, shape: TrialShape) -> Algorithm:
    from algorithms.ppo import Ppo  # torch loads only when a trial needs it

    limits = [shape.iterations, shape.env_steps and math.ceil(shape.env_steps / params.frames_per_batch)]
    known = [n for n in limits if n]
    return Ppo(params, shape.obs_dim, shape.act_dim, shape.hidden, shape.seed, min(known) if known else None)


@dataclass(frozen=True)
class AlgorithmEntry:
    params: type[BaseModel]
    build: Callable[[BaseModel, TrialShape], Algorithm]


ALGORITHMS: dict[str, AlgorithmEntry] = {
    "cma_es": AlgorithmEntry(CmaEsParams, lambda p, s: CmaEs(p, s.n_params, s.obs_dim, s.seed)),
    "ppo": AlgorithmEntry(PpoParams, _ppo),
}
