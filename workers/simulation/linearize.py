"""One control step of a task linearized by finite differences, for the planners that need
derivatives (LQR, iLQR).

The control step is differentiated whole: each of the state's 2 nv + na tangent directions
(positions through `mj_integratePos`, velocities, activations) and each control is perturbed by
`eps`, the step's `substeps` physics steps run from there, and the difference from the unperturbed
step (positions through `mj_differentiatePos`) over `eps` is the column; centred differences run
both signs. This is what MuJoCo's `mjd_transitionFD` does for one physics step, which it refuses
for the RK4 integrator that gymnasium's pendulums, Hopper and Swimmer use; tests/test_linearize.py
checks the two agree where both run.
"""

from __future__ import annotations

import mujoco
import numpy as np

from workers.contract.planning import Linearize, Linearized
from workers.simulation.tasks import STATE_SPEC, Task, state_size


def linearize(task: Task, request: Linearize) -> Linearized:
    model, data = task.env.model, task.env.data
    start = request.start if len(request.start) else _at_rest(task)
    mujoco.mj_setState(model, data, start, STATE_SPEC)
    point = np.concatenate([data.qpos, data.qvel, data.act])
    controls = task.controls(request.action)  # as the task's step sets them from this state
    nv, na = model.nv, model.na
    nominal = _step(task, start, controls, np.zeros(2 * nv + na))
    end = np.empty(state_size(task))
    mujoco.mj_getState(model, data, end, STATE_SPEC)
    signs = (1.0, -1.0) if request.centered else (1.0,)

    def column(dx: np.ndarray, du: np.ndarray) -> np.ndarray:
        moved = [_tangent(model, nominal, _step(task, start, controls + s * du, s * dx)) for s in signs]
        return (moved[0] - moved[1]) / (2 * request.eps) if request.centered else moved[0] / request.eps

    n, nu, eps = 2 * nv + na, model.nu, request.eps
    A = np.column_stack([column(eps * e, np.zeros(nu)) for e in np.eye(n)])
    B = np.column_stack([column(np.zeros(n), eps * e) for e in np.eye(nu)])
    return Linearized(A=A, B=B, point=point, end=end)


def _at_rest(task: Task) -> np.ndarray:
    """The model's reference configuration, at rest: the integration state of a reset MjData."""
    model, data = task.env.model, task.env.data
    mujoco.mj_resetData(model, data)
    state = np.empty(state_size(task))
    mujoco.mj_getState(model, data, state, STATE_SPEC)
    return state


def _step(task: Task, start: np.ndarray, controls: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """(qpos, qvel, act) one control step after `start` moved by the tangent `dx`."""
    model, data = task.env.model, task.env.data
    task.move_to(start, dx)
    data.ctrl[:] = controls
    mujoco.mj_step(model, data, nstep=task.substeps)
    return np.concatenate([data.qpos, data.qvel, data.act])


def _tangent(model: mujoco.MjModel, nominal: np.ndarray, moved: np.ndarray) -> np.ndarray:
    """`moved - nominal` in the state's tangent space."""
    nq = model.nq
    dq = np.empty(model.nv)
    mujoco.mj_differentiatePos(model, dq, 1.0, nominal[:nq], moved[:nq])
    return np.concatenate([dq, moved[nq:] - nominal[nq:]])
