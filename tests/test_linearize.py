"""The `linearize` request: one control step of a task linearized by finite differences, what LQR
and iLQR plan with."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from tests.test_motion import humanoid_task
from workers.contract import wire
from workers.contract.planning import Linearize, Linearized
from workers.contract.policies.linear import LinearPolicy
from workers.simulation.handlers import JobRunner
from workers.simulation.linearize import linearize
from workers.simulation.tasks import STATE_SPEC, Task


def run(task: str, *requests: Linearize) -> tuple[bool, bytes]:
    job = wire.Job(job_id="t/lin", task=task, policy=LinearPolicy(), requests=requests)
    return JobRunner("here").handle(wire.encode(job))


def state_of(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = qpos, qvel
    state = np.empty(mujoco.mj_stateSize(model, STATE_SPEC))
    mujoco.mj_getState(model, data, state, STATE_SPEC)
    return state


def positions(model: mujoco.MjModel, state: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, state, STATE_SPEC)
    return np.concatenate([data.qpos, data.qvel])


@pytest.mark.parametrize("task_id", ["InvertedPendulum-v5", "InvertedDoublePendulum-v5"])
def test_a_linearization_job_predicts_the_control_step_to_first_order(task_id):
    """Through the wire and a worker's runner, on gymnasium's RK4 pendulums (2 and 5 physics steps
    a control step): a perturbed state and action step to where A dx + B du says, up to second order."""
    model = Task(task_id).env.model
    rng = np.random.default_rng(0)
    qpos, qvel, action = rng.normal(scale=0.05, size=model.nq), rng.normal(scale=0.1, size=model.nv), np.array([0.3])
    ok, payload = run(task_id, Linearize(start=state_of(model, qpos, qvel), action=action, centered=True))
    assert ok, payload
    [result] = wire.decode(payload, wire.Reply, Linearize).results
    assert isinstance(result, Linearized) and result.A.shape == (2 * model.nv, 2 * model.nv)
    for scale in (1e-2, 1e-3):
        dx, du = scale * rng.normal(size=2 * model.nv), scale * np.array([1.0])
        data = mujoco.MjData(model)
        mujoco.mj_setState(model, data, state_of(model, qpos + dx[: model.nv], qvel + dx[model.nv :]), STATE_SPEC)
        data.ctrl[:] = action + du
        mujoco.mj_step(model, data, nstep=Task(task_id).substeps)
        change = result.A @ dx + result.B @ du
        error = np.abs(np.concatenate([data.qpos, data.qvel]) - positions(model, result.end) - change).max()
        # first order: what is left is a small part of the change, the smaller the smaller the step
        assert error < 0.02 * scale * np.abs(change).max() / 1e-2, (scale, error, np.abs(change).max())


def test_it_agrees_with_mjd_transitionFD_chained_over_the_substeps():
    """On the humanoid (Euler, which mjd_transitionFD differentiates): the same A and B as its
    derivatives of each physics step chained over the control step."""
    env = humanoid_task("walk")
    task = Task.__new__(Task)  # a task around this very environment
    task.env, task.reference, task.substeps = env, env, env.substeps
    env.reset(seed=0, options={"time": 0.2})
    start = np.empty(mujoco.mj_stateSize(env.model, STATE_SPEC))
    mujoco.mj_getState(env.model, env.data, start, STATE_SPEC)
    got = linearize(task, Linearize(start=start, action=np.zeros(env.act_dim), centered=True))

    model, data = env.model, mujoco.MjData(env.model)
    mujoco.mj_setState(model, data, start, STATE_SPEC)
    data.ctrl[:] = env.targets(env.clip.pose(data.time + env.dt))
    n = 2 * model.nv
    step_a, step_b = np.empty((n, n)), np.empty((n, model.nu))
    A, B = np.eye(n), np.zeros((n, model.nu))
    for _ in range(env.substeps):
        mujoco.mjd_transitionFD(model, data, 1e-6, True, step_a, step_b, None, None)
        A, B = step_a @ A, step_a @ B + step_b
        mujoco.mj_step(model, data)
    assert np.abs(got.A - A).max() < 1e-4 * max(1.0, np.abs(A).max())
    assert np.abs(got.B - B).max() < 1e-4 * max(1.0, np.abs(B).max())

    env.reset(seed=0, options={"time": 0.2})
    env.step(np.zeros(env.act_dim))  # the unperturbed step is the task's own
    after = np.empty(len(start))
    mujoco.mj_getState(env.model, env.data, after, STATE_SPEC)
    np.testing.assert_array_equal(got.end, after)


@pytest.mark.parametrize(
    "request_, expected",
    [
        (Linearize(start=np.zeros(0), action=np.zeros(3)), "needs actions of 1"),
        (Linearize(start=np.zeros(5), action=np.zeros(1)), "needs 28-long physics states"),
    ],
)
def test_a_linearization_that_does_not_fit_its_task_is_a_job_error(request_, expected):
    ok, payload = run("InvertedPendulum-v5", request_)
    assert not ok and expected in wire.decode(payload, wire.JobError).reason
