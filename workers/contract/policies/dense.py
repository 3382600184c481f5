"""Dense layers on the normalized observation, as linear and MLP policies compute them in numpy."""

from __future__ import annotations

import numpy as np

from workers.contract.policies.base import Acting, Layout


def dense_layout(sizes: list[int]) -> Layout:
    """`weights`, `bias` for one layer; `weights0`, `bias0`, `weights1`, ... layer by layer for more."""
    pairs = list(zip(sizes[:-1], sizes[1:]))
    shapes: Layout = []
    for i, (fan_in, fan_out) in enumerate(pairs):
        suffix = str(i) if len(pairs) > 1 else ""
        shapes += [(f"weights{suffix}", (fan_out, fan_in)), (f"bias{suffix}", (fan_out,))]
    return shapes


class NumpyPolicy:
    """The policy function a rollout calls once per step.

    Without `obs_clip`, the observation normalizer is folded into the first layer
    (W' = W / std, b' = b - W' @ mean), which saves a subtraction and a division per step and
    computes the same function. With it, normalized observations are clipped to [-obs_clip, obs_clip]
    first, as PPO's normalizer does. Without action bounds the output is the raw mean (PPO samples
    around it and clips only what it sends to the environment).
    """

    reset_options = None  # episodes start as the task's reset puts them
    horizon = None

    def __init__(
        self,
        arrays: dict[str, np.ndarray],
        obs_mean: np.ndarray,
        obs_std: np.ndarray,
        act_low: np.ndarray | None = None,
        act_high: np.ndarray | None = None,
        obs_clip: float | None = None,
    ):
        ordered = list(arrays.values())  # layout order: weights, bias, weights, bias, ...
        weights, biases = ordered[0::2], ordered[1::2]
        self._normalize = None
        if obs_clip is None:
            w0 = np.ascontiguousarray(weights[0] / obs_std)
            biases[0] = biases[0] - w0 @ obs_mean
            weights[0] = w0
        else:
            self._normalize = (np.asarray(obs_mean), np.asarray(obs_std), float(obs_clip))
        self._layers = list(zip(weights, biases))
        self._bounds = None if act_low is None else (np.asarray(act_low, float), np.asarray(act_high, float))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = obs
        if self._normalize is not None:
            mean, std, clip = self._normalize
            x = np.clip((x - mean) / std, -clip, clip)
        for w, b in self._layers[:-1]:
            x = np.tanh(w @ x + b)
        w, b = self._layers[-1]
        a = w @ x + b
        if self._bounds is not None:
            np.minimum(a, self._bounds[1], out=a)
            np.maximum(a, self._bounds[0], out=a)
        return a


def dense_actor(spec: object, arrays: dict[str, np.ndarray], acting: Acting) -> NumpyPolicy:
    low, high = acting.bounds if acting.bounds is not None else (None, None)
    return NumpyPolicy(arrays, acting.obs_mean, acting.obs_std, low, high, obs_clip=acting.obs_clip)
