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


def _ppo_iterations(params: PpoParams, shape: TrialShape) -> int | None:
    limits = [shape.iterations, shape.env_steps and math.ceil(shape.env_steps / params.frames_per_batch)]
    known = [n for n in limits if n]
    return min(known) if known else None


def _ppo(params: PpoParams, shape: TrialShape) -> Algorithm:
    from algorithms.ppo import Ppo  # torch loads only when a trial needs it

    return Ppo(params, shape.obs_dim, shape.act_dim, shape.hidden, shape.seed, _ppo_iterations(params, shape))


@dataclass(frozen=True)
class AlgorithmEntry:
    params: type[BaseModel]
    build: Callable[[BaseModel, TrialShape], Algorithm]
    # What of the budget the algorithm's numbers depend on (None: nothing), and why: a resumed run
    # may extend a budget only where this stays the same.
    horizon: Callable[[BaseModel, TrialShape], tuple[str, object] | None] = lambda params, shape: None
    internals: tuple[str, ...] = ()  # metrics of the algorithm's own state, for the dashboard


ALGORITHMS: dict[str, AlgorithmEntry] = {
    "cma_es": AlgorithmEntry(CmaEsParams, lambda p, s: CmaEs(p, s.n_params, s.obs_dim, s.seed), internals=("sigma",)),
    "ppo": AlgorithmEntry(
        PpoParams,
        _ppo,
        lambda p, s: (
            ("params.anneal_lr anneals the learning rate over the budget", _ppo_iterations(p, s))
            if p.anneal_lr
            else None
        ),
    ),
}
