"""The tracking task's step against the physics it runs: env steps/s of `Imitation.step` (zero
actions, walk on the humanoid, early termination off so every episode is the same length) and of
`mj_step(nstep=substeps)` on the same model from the same start states. Prints both and their
ratio, medians of alternated repeats.

    .venv/bin/python benchmarks/imitate_step.py [--json FILE]     # or: make bench   (about 30 s)
"""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import statistics  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from orchestrator.motion import ImitateConfig, resolve  # noqa: E402
from workers.simulation.motion.imitate import Imitation  # noqa: E402
from workers.simulation.tasks import Task  # noqa: E402

STEPS, REPEATS = 600, 5


def task_rate(env: Imitation) -> float:
    zero = np.zeros(env.act_dim)
    env.reset(seed=0)
    started = time.perf_counter()
    for _ in range(STEPS):
        env.step(zero)
    return STEPS / (time.perf_counter() - started)


def physics_rate(env: Imitation) -> float:
    env.reset(seed=0)
    env.data.ctrl[:] = env.targets(env.clip.pose(env.data.time))
    started = time.perf_counter()
    for _ in range(STEPS):
        mujoco.mj_step(env.model, env.data, nstep=env.substeps)
    return STEPS / (time.perf_counter() - started)


def main() -> None:
    args = arguments(__doc__)
    spec = resolve(ImitateConfig(imitate="walk", early_termination=False, episode_seconds=STEPS / 30))
    env = Task(spec).env
    assert isinstance(env, Imitation)
    figures = Figures(describe({"mujoco": mujoco.__version__, "numpy": np.__version__}))
    task, physics = [], []
    for _ in range(REPEATS):
        task.append(task_rate(env))
        physics.append(physics_rate(env))
    t, p = statistics.median(task), statistics.median(physics)
    print(f"tracking task (walk, humanoid, {env.substeps} substeps): {t:,.0f} env steps/s")
    print(f"mj_step(nstep={env.substeps}) alone:                      {p:,.0f} env steps/s")
    print(f"task / physics: {t / p:.2f}   (medians of {REPEATS} alternated repeats of {STEPS} steps)")
    figures.add("task / physics", t / p, "ratio")
    figures.add("tracking task", t, "env steps/s", None, {f"mj_step(nstep={env.substeps})": p})
    figures.write(args.json)


if __name__ == "__main__":
    main()
