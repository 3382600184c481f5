"""CMA-ES over flat policy parameters, through pycma's ask/tell.

Each iteration samples `popsize` candidates; every candidate runs the same
`episodes_per_candidate` episode seeds (common random numbers, so candidates are ranked on equal
terms). Fitness is the mean episode return minus `alive_bonus` per step, which keeps CMA-ES from
settling on standing still in tasks that pay for being alive (ARS's trick); reported returns stay
the true returns. Observation statistics of all episodes are merged in candidate order after each
iteration (ARS-style normalization), and the next iteration's candidates run with the updated
normalizer. With `eval_every`, the distribution's mean is evaluated as the papers evaluate
(algorithms/common/evaluation.py).

The state is plain data: rather than pycma's object (which only pickles), it holds the fitness
values told so far. pycma is deterministic given its `randn` stream, so replaying those tells on a
fresh instance rebuilds it exactly; the mean it must arrive at is kept as a check.
"""

from __future__ import annotations

import copy
import dataclasses
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import ConfigDict, Field

from algorithms.common.evaluation import EvaluatedMetrics, EvaluationParams, eval_return
from algorithms.common.interface import AlgorithmSpec, Policy, Told, expect, internal, reported
from algorithms.common.normalizer import ObsNormalizer
from algorithms.common.tracking import tracking_means
from workers.contract.kinds import Evaluate, Evaluated
from workers.contract.wire import Result

if TYPE_CHECKING:
    import cma


class CmaEsParams(EvaluationParams):
    model_config = ConfigDict(extra="forbid")
    sigma0: float = Field(0.5, gt=0, description="initial step size (parameters start at zero)")
    popsize: int | None = Field(None, ge=2, description="candidates per iteration (none: pycma's 4 + 3 ln n)")
    episodes_per_candidate: int = Field(
        1, ge=1, description="episodes per candidate; all candidates of an iteration share the episode seeds"
    )
    alive_bonus: float = Field(
        0.0,
        ge=0,
        description="per-step bonus subtracted from the fitness only (e.g. 1.0 for Hopper and Walker2d, 5.0 for "
        "Humanoid), so CMA-ES does not settle on standing still; reported returns stay the true returns",
    )
    normalize_obs: bool = Field(
        True,
        description="ARS-style observation normalization from all states seen, merged in candidate order after "
        "each iteration",
    )


@dataclass(frozen=True)
class CmaEsMetrics(EvaluatedMetrics):
    std_return: float = reported("standard deviation of the candidates' mean returns")
    sigma: float = internal("pycma's step size after the update")


class _Randn:
    """pycma's `randn` option drawn from the trial's own generator instead of numpy's global one,
    so concurrent trials in one process never share random state."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


def _pycma() -> Any:
    """pycma, imported when a trial first needs it rather than when a sweep naming cma_es is checked:
    with scipy it takes about a second, which a refused sweep file or resume would otherwise wait for."""
    with warnings.catch_warnings():  # pycma warns at import that matplotlib (cma.plot) is missing
        warnings.simplefilter("ignore")
        import cma
    return cma


def _stopped(es: cma.CMAEvolutionStrategy) -> str | None:
    """pycma's own termination criteria (a collapsed step size, flat fitness, ...). Asked once after
    each tell, in a run and in a replay alike: pycma counts flat iterations as it is asked."""
    met = es.stop()
    return "pycma: " + ", ".join(f"{key}={value}" for key, value in met.items()) if met else None


class CmaEs:
    def __init__(self, params: CmaEsParams, n_params: int, obs_dim: int, seed: int):
        self.params, self.seed = params, seed
        self.n_params = n_params
        self.cma_seed, episode_seed = np.random.SeedSequence(seed).spawn(2)
        self.es = self._new_es()
        self.episode_rng = np.random.default_rng(episode_seed)
        self.normalizer = ObsNormalizer(obs_dim)
        self.asked: list[np.ndarray] = []
        self.told: list[np.ndarray] = []  # the fitness values of every tell, for the state
        self.best_policy: Policy | None = None
        self.stopped: str | None = None

    def _new_es(self) -> cma.CMAEvolutionStrategy:
        options = {"randn": _Randn(np.random.default_rng(self.cma_seed)), "verbose": -9, "seed": np.nan}
        if self.params.popsize is not None:
            options["popsize"] = self.params.popsize
        return _pycma().CMAEvolutionStrategy(np.zeros(self.n_params), self.params.sigma0, options)

    def ask(self) -> list[Evaluate]:
        p = self.params
        self.asked = [np.ascontiguousarray(x) for x in self.es.ask()]
        seeds = self.episode_rng.integers(0, 2**31, size=p.episodes_per_candidate, dtype=np.int64)
        obs_mean, obs_std = self.normalizer.mean.copy(), self.normalizer.std()
        mean = Policy(np.array(self.es.mean), obs_mean, obs_std, None)
        return [
            *(Evaluate(params=x, obs_mean=obs_mean, obs_std=obs_std, seeds=seeds) for x in self.asked),
            *p.evaluation(self.seed, len(self.told), mean),
        ]

    def tell(self, answers: Sequence[Result]) -> Told:
        results = expect(answers[: len(self.asked)], Evaluated)
        evaluated = eval_return(answers[len(self.asked) :])
        returns = np.array([r.returns.mean() for r in results])
        fitness = [float(r.returns.mean() - self.params.alive_bonus * r.lengths.mean()) for r in results]
        obs_mean, obs_std = self.normalizer.mean.copy(), self.normalizer.std()
        top = int(np.argmax(returns))
        best = self.best_policy
        improved = best is None or best.mean_return is None or returns[top] > best.mean_return
        if improved:
            self.best_policy = Policy(self.asked[top].copy(), obs_mean, obs_std, float(returns[top]))
        self.told.append(-np.array(fitness))  # pycma minimizes
        self.told[-1].flags.writeable = False
        self.es.tell(self.asked, list(self.told[-1]))
        self.stopped = _stopped(self.es)
        if self.params.normalize_obs:
            for r in results:
                self.normalizer.merge(r.obs_count, r.obs_mean, r.obs_m2)
        self.asked = []
        tracking = np.concatenate([r.tracking for r in results])  # every candidate's episodes
        metrics = CmaEsMetrics(
            episodes=int(sum(len(r.returns) for r in results)),
            env_steps=int(sum(r.lengths.sum() for r in results)),
            best_return=self.best_policy.mean_return if self.best_policy else None,
            mean_return=float(returns.mean()),
            std_return=float(returns.std()),
            sigma=float(self.es.sigma),
            eval_return=evaluated,
            tracking=tracking_means(tracking, tracked=len(tracking) > 0),
        )
        return Told(metrics, ("best",) if improved else ())

    def stop(self) -> str | None:
        return self.stopped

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
            self.stopped = _stopped(es)
        if not np.array_equal(es.mean, state["es_mean"]):
            raise ValueError("replaying the told fitness values does not rebuild pycma's state (another pycma?)")
        self.es, self.told = es, state["told"]
        for fitness in self.told:
            fitness.flags.writeable = False
        self.episode_rng.bit_generator.state = state["episode_rng"]
        self.normalizer.load_state_dict(state["normalizer"])
        self.best_policy = None if state["best_policy"] is None else Policy(**state["best_policy"])
        self.asked = []


ALGORITHM = AlgorithmSpec(
    summary="CMA-ES (pycma) over a policy's flat parameters",
    params=CmaEsParams,
    metrics=CmaEsMetrics,
    build=lambda params, shape: CmaEs(params, shape.n_params, shape.obs_dim, shape.seed),
)
