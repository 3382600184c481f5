"""CMA-ES over flat policy parameters, through pycma's ask/tell.

Each iteration samples `popsize` candidates; every candidate runs the same `eval_episodes` episode
seeds (common random numbers, so candidates are ranked on equal terms). Fitness is the mean episode
return minus `alive_bonus` per step, which keeps CMA-ES from settling on standing still in tasks
that pay for being alive (ARS's trick); reported returns stay the true returns. Observation
statistics of all episodes are merged in candidate order after each iteration (ARS-style
normalization), and the next iteration's candidates run with the updated normalizer.

The state is plain data: rather than pycma's object (which only pickles), it holds the fitness
values told so far. pycma is deterministic given its `randn` stream, so replaying those tells on a
fresh instance rebuilds it exactly; the mean it must arrive at is kept as a check.
"""

from __future__ import annotations

import copy
import dataclasses
import warnings
from typing import Any

with warnings.catch_warnings():  # pycma warns at import that matplotlib (cma.plot) is missing
    warnings.simplefilter("ignore")
    import cma
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, NonNegativeFloat, PositiveFloat, PositiveInt

from algorithms.base import Evaluate, Evaluated, Policy
from algorithms.normalizer import ObsNormalizer


class CmaEsParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sigma0: PositiveFloat = 0.5
    popsize: int | None = Field(default=None, ge=2, description="default: pycma's 4 + 3 ln(n)")
    eval_episodes: PositiveInt = 1
    alive_bonus: NonNegativeFloat = 0.0
    normalize_obs: bool = True


class _Randn:
    """pycma's `randn` option drawn from the trial's own generator instead of numpy's global one,
    so concurrent trials in one process never share random state."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


class CmaEs:
    def __init__(self, params: CmaEsParams, n_params: int, obs_dim: int, seed: int):
        self.params = params
        self.n_params = n_params
        self.cma_seed, episode_seed = np.random.SeedSequence(seed).spawn(2)
        self.es = self._new_es()
        self.episode_rng = np.random.default_rng(episode_seed)
        self.normalizer = ObsNormalizer(obs_dim)
        self.asked: list[np.ndarray] = []
        self.told: list[np.ndarray] = []  # the fitness values of every tell, for the state
        self.best_policy: Policy | None = None

    def _new_es(self) -> cma.CMAEvolutionStrategy:
        options = {"randn": _Randn(np.random.default_rng(self.cma_seed)), "verbose": -9, "seed": np.nan}
        if self.params.popsize is not None:
            options["popsize"] = self.params.popsize
        return cma.CMAEvolutionStrategy(np.zeros(self.n_params), self.params.sigma0, options)

    def ask(self) -> list[Evaluate]:
        self.asked = [np.ascontiguousarray(x) for x in self.es.ask()]
        seeds = self.episode_rng.integers(0, 2**31, size=self.params.eval_episodes, dtype=np.int64)
        obs_mean, obs_std = self.normalizer.mean.copy(), self.normalizer.std()
        return [Evaluate(x, obs_mean, obs_std, seeds) for x in self.asked]

    def tell(self, results: list[Evaluated]) -> dict[str, float]:
        if len(results) != len(self.asked):
            raise ValueError(f"expected {len(self.asked)} results, got {len(results)}")
        returns = np.array([r.returns.mean() for r in results])
        fitness = [float(r.returns.mean() - self.params.alive_bonus * r.lengths.mean()) for r in results]
        obs_mean, obs_std = self.normalizer.mean.copy(), self.normalizer.std()
        top = int(np.argmax(returns))
        if self.best_policy is None or returns[top] > self.best_policy.mean_return:
            self.best_policy = Policy(self.asked[top].copy(), obs_mean, obs_std, float(returns[top]))
        self.told.append(-np.array(fitness))  # pycma minimizes
        self.told[-1].flags.writeable = False
        self.es.tell(self.asked, list(self.told[-1]))
        if self.params.normalize_obs:
            for r in results:
                self.normalizer.merge(r.obs_count, r.obs_mean, r.obs_m2)
        self.asked = []
        return {
            "episodes": sum(len(r.returns) for r in results),
            "env_steps": int(sum(r.lengths.sum() for r in results)),
            "best_return": self.best_policy.mean_return,
            "mean_return": float(returns.mean()),
            "std_return": float(returns.std()),
            "sigma": float(self.es.sigma),
        }

    def policies(self) -> dict[str, Policy]:
        return {} if self.best_policy is None else {"best": self.best_policy}

    def state_dict(self) -> dict[str, Any]:
        # The told values are read-only arrays: sharing them keeps a snapshot O(1) in the run's length.
        return {"told": list(self.told)} | copy.deepcopy(
            {
                "es_mean": self.es.mean,
                "episode_rng": self.episode_rng.bit_generator.state,
                "normalizer": self.normalizer.state_dict(),
                "best_policy": None if self.best_policy is None else dataclasses.asdict(self.best_policy),
            }
        )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        es = self._new_es()
        for fitness in state["told"]:
            es.tell(es.ask(), list(fitness))
        if not np.array_equal(es.mean, state["es_mean"]):
            raise ValueError("replaying the told fitness values does not rebuild pycma's state (another pycma?)")
        self.es, self.told = es, state["told"]
        for fitness in self.told:
            fitness.flags.writeable = False
        self.episode_rng.bit_generator.state = state["episode_rng"]
        self.normalizer.load_state_dict(state["normalizer"])
        self.best_policy = None if state["best_policy"] is None else Policy(**state["best_policy"])
        self.asked = []
