"""CMA-ES, the observation normalizer and numpy policies, without any I/O."""

from __future__ import annotations

import numpy as np

from algorithms.cma_es import CmaEs, CmaEsParams
from algorithms.common.normalizer import ObsNormalizer
from workers.contract.kinds import Evaluated
from workers.contract.policies import layout, num_params, unflatten
from workers.contract.policies.dense import NumpyPolicy
from workers.contract.policies.linear import LinearPolicy
from workers.contract.policies.mlp import MlpPolicy


def fake_results(requests, rng) -> list[Evaluated]:
    out = []
    for request in requests:
        obs = rng.normal(size=(5, 3))
        out.append(
            Evaluated(
                returns=np.array([-float(request.params @ request.params)]),
                lengths=np.array([5]),
                obs_count=5,
                obs_mean=obs.mean(0),
                obs_m2=((obs - obs.mean(0)) ** 2).sum(0),
            )
        )
    return out


def run(algorithm: CmaEs, iterations: int, rng) -> list[dict]:
    return [algorithm.tell(fake_results(algorithm.ask(), rng)) for _ in range(iterations)]


def test_trials_in_one_process_do_not_share_random_state():
    alone = run(CmaEs(CmaEsParams(popsize=6), 4, 3, seed=1), 5, np.random.default_rng(0))
    a, b = CmaEs(CmaEsParams(popsize=6), 4, 3, seed=1), CmaEs(CmaEsParams(popsize=6), 4, 3, seed=2)
    rng_a, rng_b = np.random.default_rng(0), np.random.default_rng(9)
    interleaved = []
    for _ in range(5):
        np.random.seed(123)  # numpy's global generator must not matter either
        interleaved.append(a.tell(fake_results(a.ask(), rng_a)))
        b.tell(fake_results(b.ask(), rng_b))
    assert interleaved == alone


def test_state_dict_continues_exactly():
    rng = np.random.default_rng(0)
    original = CmaEs(CmaEsParams(popsize=6, sigma0=0.3), 4, 3, seed=7)
    run(original, 3, rng)
    state = original.state_dict()
    restored = CmaEs(CmaEsParams(popsize=6, sigma0=0.3), 4, 3, seed=7)  # as the trial loop builds it again
    restored.load_state_dict(state)
    assert run(original, 3, np.random.default_rng(1)) == run(restored, 3, np.random.default_rng(1))


def test_alive_bonus_changes_fitness_not_reported_returns():
    def alive_only(requests) -> list[Evaluated]:  # return = steps survived, as if only paid for being alive
        lengths = [1 + int(10 * abs(r.params[0])) for r in requests]
        return [
            Evaluated(
                returns=np.array([float(n)]),
                lengths=np.array([n]),
                obs_count=n,
                obs_mean=np.zeros(3),
                obs_m2=np.zeros(3),
            )
            for n in lengths
        ]

    plain, shifted = (
        CmaEs(CmaEsParams(popsize=6), 4, 3, seed=0),
        CmaEs(CmaEsParams(popsize=6, alive_bonus=1.0), 4, 3, 0),
    )
    requests = plain.ask()
    assert [r.params.tolist() for r in requests] == [r.params.tolist() for r in shifted.ask()]
    metrics_plain, metrics_shifted = (a.tell(alive_only(requests)).metrics for a in (plain, shifted))
    for key in ("best_return", "mean_return", "std_return"):  # reported returns are the true returns
        assert getattr(metrics_plain, key) == getattr(metrics_shifted, key)
    assert not np.array_equal(plain.es.mean, shifted.es.mean)  # but the search moved differently


def test_normalizer_merge_equals_statistics_of_all_rows():
    rng = np.random.default_rng(0)
    chunks = [rng.normal(loc=3, scale=2, size=(n, 4)) for n in (1, 7, 30, 2)]
    normalizer = ObsNormalizer(4)
    for chunk in chunks:
        normalizer.merge(len(chunk), chunk.mean(0), ((chunk - chunk.mean(0)) ** 2).sum(0))
    everything = np.concatenate(chunks)
    assert normalizer.count == len(everything)
    np.testing.assert_allclose(normalizer.mean, everything.mean(0), rtol=1e-12)
    np.testing.assert_allclose(normalizer.std(), everything.std(0), rtol=1e-12)


def test_numpy_policies_compute_the_documented_functions():
    rng = np.random.default_rng(0)
    obs, mean, std = rng.normal(size=5), rng.normal(size=5), rng.uniform(0.5, 2, size=5)
    low, high = -np.ones(2), np.ones(2)
    linear = unflatten(LinearPolicy(), 5, 2, rng.normal(size=num_params(LinearPolicy(), 5, 2)))
    expected = np.clip(linear["weights"] @ ((obs - mean) / std) + linear["bias"], low, high)
    np.testing.assert_allclose(NumpyPolicy(linear, mean, std, low, high)(obs), expected, rtol=1e-12)

    spec = MlpPolicy(hidden=[8, 6])
    assert [name for name, _ in layout(spec, 5, 2)] == ["weights0", "bias0", "weights1", "bias1", "weights2", "bias2"]
    mlp = unflatten(spec, 5, 2, rng.normal(size=num_params(spec, 5, 2)))
    x = np.tanh(mlp["weights0"] @ ((obs - mean) / std) + mlp["bias0"])
    x = np.tanh(mlp["weights1"] @ x + mlp["bias1"])
    expected = np.clip(mlp["weights2"] @ x + mlp["bias2"], low, high)
    np.testing.assert_allclose(NumpyPolicy(mlp, mean, std, low, high)(obs), expected, rtol=1e-12)
