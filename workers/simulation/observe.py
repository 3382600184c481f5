"""DAgger's perturbed copies of a labelled state: what the task's observation is at each."""

from __future__ import annotations

import numpy as np

from workers.contract.planning import Observe, Observed
from workers.simulation.tasks import Task


def observe(task: Task, request: Observe) -> Observed:
    obs = np.empty((len(request.moves), task.info.obs_dim))
    for i, dx in enumerate(request.moves):
        task.move_to(request.start, dx)
        obs[i] = task.observe()
    return Observed(obs=obs)
