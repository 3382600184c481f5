"""Policies as flat parameter vectors, evaluated with plain numpy.

A policy is fixed by its spec (the sweep file's `policy:` section) and the task's observation and
action sizes. Its parameters travel as one flat float64 vector whose layout `layout()` defines, so
an optimizer can treat it as a point in R^n and a worker can rebuild the same function from it.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PositiveInt


class LinearPolicy(BaseModel):
    """a = clip(W @ normalize(obs) + b)"""

    model_config = ConfigDict(extra="forbid", frozen=True)
    type: Literal["linear"] = "linear"


class MlpPolicy(BaseModel):
    """a = clip(W_k @ tanh(... tanh(W_0 @ normalize(obs) + b_0) ...) + b_k), clipped to the action bounds"""

    model_config = ConfigDict(extra="forbid", frozen=True)
    type: Literal["mlp"] = "mlp"
    hidden: list[PositiveInt] = Field(default_factory=lambda: [64, 64], min_length=1, max_length=8)


# The deviation a feedback policy answers, of a tracking task's character from its reference: the
# root's height, tilt (a rotation vector), linear and angular velocity, and the centre of mass's
# horizontal offset from the root, in the root's heading frame (Terrain Runner's 12 numbers).
REDUCED_STATE = 12


class OpenLoopPolicy(BaseModel):
    """a = offsets[k] at control step k from a tracking task's clip start (zero after the last),
    whatever the character does: what samcon reconstructs. Its episodes start at the clip's start."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    type: Literal["open_loop"] = "open_loop"
    steps: PositiveInt = Field(le=100_000, description="control steps of the sequence (30 per second by default)")


class FeedbackPolicy(BaseModel):
    """a = M @ delta_s + a_hat(t) on a tracking task (Terrain Runner): a_hat is a samcon trial's
    open-loop sequence, delta_s the reduced state's deviation from the reference, M = U @ V with
    `rank`. Its episodes start at the clip's start."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    type: Literal["feedback"] = "feedback"
    a_hat: str = Field(min_length=1, max_length=1000, description="a samcon trial folder: its sequence is a_hat")
    rank: PositiveInt | None = Field(None, description="rank of M (none: full, act_dim x 12)")
    # the sequence itself, (steps, act_dim), read from `a_hat` by the coordinator; it travels in jobs
    offsets: tuple[tuple[float, ...], ...] = Field((), max_length=100_000)


PolicySpec = Annotated[LinearPolicy | MlpPolicy | OpenLoopPolicy | FeedbackPolicy, Field(discriminator="type")]
AnyPolicy = LinearPolicy | MlpPolicy | OpenLoopPolicy | FeedbackPolicy
TRACKING_ONLY = ("open_loop", "feedback")  # policy types that need a tracking task


def layout(spec: AnyPolicy, obs_dim: int, act_dim: int) -> list[tuple[str, tuple[int, ...]]]:
    """Names and shapes of the parameter arrays, in the order they are packed: `weights`, `bias`
    for a linear policy; `weights0`, `bias0`, `weights1`, ... layer by layer for an MLP; `offsets`
    for an open-loop sequence; `gain` (M), or `left` and `right` (U and V), for feedback."""
    if isinstance(spec, OpenLoopPolicy):
        return [("offsets", (spec.steps, act_dim))]
    if isinstance(spec, FeedbackPolicy):
        if spec.rank is None:
            return [("gain", (act_dim, REDUCED_STATE))]
        return [("left", (act_dim, spec.rank)), ("right", (spec.rank, REDUCED_STATE))]
    sizes = [obs_dim, *getattr(spec, "hidden", []), act_dim]
    pairs = list(zip(sizes[:-1], sizes[1:]))
    shapes: list[tuple[str, tuple[int, ...]]] = []
    for i, (fan_in, fan_out) in enumerate(pairs):
        suffix = str(i) if len(pairs) > 1 else ""
        shapes += [(f"weights{suffix}", (fan_out, fan_in)), (f"bias{suffix}", (fan_out,))]
    return shapes


def num_params(spec: AnyPolicy, obs_dim: int, act_dim: int) -> int:
    return sum(int(np.prod(shape)) for _, shape in layout(spec, obs_dim, act_dim))


def pack(spec: AnyPolicy, obs_dim: int, act_dim: int, arrays: dict[str, np.ndarray]) -> np.ndarray:
    """The flat vector of named arrays, checked against the layout (the inverse of `unflatten`)."""
    expected = layout(spec, obs_dim, act_dim)
    got = [(name, tuple(np.shape(array))) for name, array in arrays.items()]
    if got != expected:
        raise ValueError(f"policy arrays {got} do not follow the layout {expected}")
    return np.concatenate([np.asarray(array, dtype=np.float64).ravel() for array in arrays.values()])


def unflatten(spec: AnyPolicy, obs_dim: int, act_dim: int, theta: np.ndarray) -> dict[str, np.ndarray]:
    """Split a flat vector into contiguous named arrays (contiguity keeps BLAS on one code path)."""
    arrays, start = {}, 0
    for name, shape in layout(spec, obs_dim, act_dim):
        size = int(np.prod(shape))
        arrays[name] = np.ascontiguousarray(theta[start : start + size].reshape(shape), dtype=np.float64)
        start += size
    if start != theta.size:
        raise ValueError(f"policy expects {start} parameters, got {theta.size}")
    return arrays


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
