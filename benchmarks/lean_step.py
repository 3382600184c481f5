"""The lean step against gymnasium's, side by side: rollout env-steps/s over raw mj_step.

    .venv/bin/python benchmarks/lean_step.py [--json FILE]     # about 2 minutes on 2 cores

For Hopper-v5 and Walker2d-v5, the same episodes (a random linear policy, seeds 0, 1, ... up to
20,000 env steps) three ways, alternated REPEATS times in one process:
- lean: `workers.simulation.rollout.run_episode`, as workers run it (the task's lean step, workers/simulation/lean.py);
- gymnasium: the same loop with gymnasium's `env.step` in its place;
- raw: `mj_step(nstep=frame_skip)` replaying the recorded actions from the same resets.
All three end every episode in the same state (checked). Prints medians of rollout/raw for both
steps (target for the lean one: >= 0.85) and lean over gymnasium.
"""

import importlib.metadata
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # cma_throughput's loops, beside this script

import cma_throughput  # noqa: E402
import numpy as np  # noqa: E402
from cma_throughput import alternate, raw_loop, record_episodes, rollout_loop  # noqa: E402
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from workers.contract.policies import num_params, unflatten  # noqa: E402
from workers.contract.policies.dense import NumpyPolicy  # noqa: E402
from workers.contract.policies.linear import LinearPolicy  # noqa: E402
from workers.simulation.tasks import Task  # noqa: E402

TASKS = ("Hopper-v5", "Walker2d-v5")
REPEATS = 5
TARGET = 0.85  # the lean step's rollout/raw
cma_throughput.RAW_STEPS = 20_000  # env steps of each loop


def compare(task_id: str, figures: Figures) -> None:
    task = Task(task_id)
    info = task.info
    params = np.random.default_rng(1).normal(scale=0.3, size=num_params(LinearPolicy(), info.obs_dim, info.act_dim))
    arrays = unflatten(LinearPolicy(), info.obs_dim, info.act_dim, params)
    policy = NumpyPolicy(arrays, np.zeros(info.obs_dim), np.ones(info.obs_dim), info.act_low, info.act_high)
    seeds, actions, finals = record_episodes(task, policy)
    lean, gymnasium = task.step, task.env.step
    ratios: dict[str, list[float]] = {"lean": [], "gymnasium": [], "lean/gymnasium": []}

    def rollout(step):
        task.step = step
        seconds, lengths = rollout_loop(task, policy, seeds)
        assert lengths == [len(a) for a in actions]
        return seconds

    def raw():
        seconds, ends = raw_loop(task, seeds, actions)
        assert all(np.array_equal(a, b) for a, b in zip(ends, finals))
        return seconds

    for repeat in range(REPEATS):
        lean_s, gym_s, raw_s = alternate(repeat, lambda: rollout(lean), lambda: rollout(gymnasium), raw)
        ratios["lean"].append(raw_s / lean_s)
        ratios["gymnasium"].append(raw_s / gym_s)
        ratios["lean/gymnasium"].append(gym_s / lean_s)
    steps = sum(len(a) for a in actions)
    print(f"\n{task_id}: {len(seeds)} episodes, {steps:,} env steps, medians of {REPEATS} alternated repeats")
    print(f"  rollout/raw, lean step:       {statistics.median(ratios['lean']):.3f}   target >= {TARGET}")
    print(f"  rollout/raw, gymnasium step:  {statistics.median(ratios['gymnasium']):.3f}")
    print(f"  lean over gymnasium:          {statistics.median(ratios['lean/gymnasium']):.2f}x")
    figures.add(
        f"{task_id} rollout/raw, lean step",
        statistics.median(ratios["lean"]),
        "ratio",
        TARGET,
        {"gymnasium step": statistics.median(ratios["gymnasium"])},
    )
    figures.add(f"{task_id} lean over gymnasium", statistics.median(ratios["lean/gymnasium"]), "ratio")


def main() -> None:
    args = arguments(__doc__)
    figures = Figures(describe({"mujoco": importlib.metadata.version("mujoco"), "numpy": np.__version__}))
    for task_id in TASKS:
        compare(task_id, figures)
    figures.write(args.json)


if __name__ == "__main__":
    main()
