"""iLQR's rollout: a trajectory under time-varying linear feedback, each state measured against the
task's target."""

from __future__ import annotations

import mujoco
import numpy as np

from workers.contract.kinds import WIDTH
from workers.contract.motion import FROM_CLIP_START
from workers.contract.planning import Follow, Followed
from workers.simulation.tasks import STATE_SPEC, Task, state_size


def follow(task: Task, request: Follow) -> Followed:
    env, info, reference = task.env, task.info, task.reference
    model, data = env.model, env.data
    if len(request.start):
        mujoco.mj_setState(model, data, request.start, STATE_SPEC)
        mujoco.mj_forward(model, data)
        if reference is not None:  # the ghost and the errors of the state it starts in
            reference.set_reference(reference.ghost, data.time)
            reference.reward()
    else:
        env.reset(seed=request.seed, options=None if reference is None else FROM_CLIP_START)
    steps = len(request.actions)
    states, points = np.empty((steps + 1, state_size(task))), np.empty((steps + 1, model.nq + model.nv + model.na))
    residuals = np.empty((steps + 1, 2 * model.nv + model.na))
    actions = np.empty_like(request.actions)
    tracking = np.zeros((steps if reference is not None else 0, WIDTH))
    rewards = np.zeros(steps)
    observed = [task.observe()] if request.observe else []
    ended: tuple[int, bool] | None = None  # the step that ended the episode, and whether it fell
    diverged = False

    def measure(t: int) -> None:
        mujoco.mj_getState(model, data, states[t], STATE_SPEC)
        points[t] = np.concatenate([data.qpos, data.qvel, data.act])
        residuals[t] = task.deviation_from(task.target())

    measure(0)
    for t in range(steps):
        action = request.actions[t]
        if len(request.gains):
            action = action + request.gains[t] @ task.deviation_from(request.states[t])
        actions[t] = np.clip(action, info.act_low, info.act_high)
        obs, r, terminated, truncated, _ = task.step(actions[t])
        if not np.isfinite(data.qpos).all() or not np.isfinite(data.qvel).all():
            # the rest stays where the trajectory was last finite, a fall; its cost is infinite
            diverged, ended = True, ended or (t + 1, True)
            for rows in (states, points, residuals, actions):
                rows[t + 1 :] = rows[t]
            observed += observed[-1:] * (steps - t)
            break
        if reference is not None:
            tracking[t] = reference.tracking
        rewards[t] = r
        if ended is None and (terminated or truncated):
            ended = (t + 1, bool(terminated))
        measure(t + 1)
        if request.observe:
            observed.append(obs)
    length, fell = ended or (steps, False)
    return Followed(
        states=states,
        points=points,
        actions=actions,
        residuals=residuals,
        rewards=rewards,
        length=length,
        terminated=fell,
        diverged=diverged,
        tracking=tracking,
        obs=np.array(observed) if observed else np.zeros((0, 0)),
    )
