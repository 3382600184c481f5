"""This process's Environment: the versions that decide a worker's numbers, its numerics and its
physics.

A task's fingerprint is the SHA-256 of a short rollout that depends on nothing but the task: a
reset with seed 0, then fixed actions, hashing every observation and reward. Two hosts whose
MuJoCo, gymnasium or numpy compute one bit apart hash apart.

The numerics digest hashes what policies and CMA-ES compute besides physics, on fixed inputs:
matrix products, an eigendecomposition and NumPy's elementwise math. The same NumPy wheel picks
its BLAS kernels and SIMD loops by CPU at run time, so an AVX-512 host and an AVX2 host compute
policies a bit apart with every version equal (OPENBLAS_CORETYPE=Prescott shows it on one machine).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from functools import cache
from importlib.metadata import version

import gymnasium
import mujoco
import numpy as np

from workers.contract import wire
from workers.contract.environment import Environment, Fingerprint
from workers.contract.tasks import TaskSpec
from workers.simulation.tasks import Task

FINGERPRINT_STEPS = 50


@cache
def fingerprint(spec: TaskSpec) -> Fingerprint:
    task = Task(spec)
    env, info = task.env, task.info
    middle, half = (info.act_high + info.act_low) / 2, (info.act_high - info.act_low) / 2
    digest = hashlib.sha256()
    obs, _ = env.reset(seed=0)
    for t in range(FINGERPRINT_STEPS):
        action = middle + 0.5 * half * np.sin(0.3 * t + np.arange(info.act_dim))
        obs, reward, terminated, truncated, _ = task.step(action)
        digest.update(np.asarray(obs, dtype=np.float64).tobytes())
        digest.update(np.float64(reward).tobytes())
        if terminated or truncated:
            obs, _ = env.reset(seed=t + 1)
    env.close()
    return Fingerprint(task=task.task_id, digest=digest.hexdigest())


@cache
def numerics() -> str:
    rng = np.random.default_rng(0)
    values = rng.normal(size=1000)
    digest = hashlib.sha256()
    for rows, cols in ((1, 4), (3, 11), (6, 17), (64, 64)):  # linear policies' shapes, and an MLP's
        matrix = rng.normal(size=(rows, cols))
        digest.update((matrix @ rng.normal(size=cols)).tobytes())
        digest.update((matrix @ matrix.T).tobytes())
    square = rng.normal(size=(36, 36))
    digest.update(np.linalg.eigh(square @ square.T)[0].tobytes())  # pycma's covariance update
    for function in (np.sin, np.cos, np.exp, np.tanh, np.sqrt, np.log):
        digest.update(function(np.abs(values)).tobytes())
    digest.update(np.array([values.sum(), values.mean(), values.std()]).tobytes())
    return digest.hexdigest()


def describe(tasks: Iterable[TaskSpec]) -> Environment:
    return Environment(
        choreograph=version("choreograph"),
        protocol=wire.VERSION,
        mujoco=mujoco.__version__,
        gymnasium=gymnasium.__version__,
        numpy=np.__version__,
        numerics=numerics(),
        physics=tuple(fingerprint(spec) for spec in tasks),
    )
