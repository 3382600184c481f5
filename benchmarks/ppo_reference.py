"""PPO beside CleanRL's ppo_continuous_action.py on Hopper-v5, on the same seeds and settings, both
evaluated the same way at the end: the final policy's mean action on seeded episodes.

    .venv/bin/python benchmarks/ppo_reference.py [--json FILE]        # make bench: 1 seed, 10 batches
    .venv/bin/python benchmarks/ppo_reference.py --seeds 5 --steps 999424 --eval-episodes 10 \
        --curves benchmarks/results/curves/ppo_reference_hopper.json  # docs/results.md's table, plot

Both sides: CleanRL's defaults (1 env x 2048 steps per batch, minibatches of 64, 10 epochs, Adam
3e-4 annealed to 0, gamma 0.99, lambda 0.95, clip 0.2, MLP 64x64 tanh, observation and reward
normalization clipped at 10); `--steps` is rounded down to whole batches, as CleanRL does. Ours:
`choreograph run --workers 1` of the code beside this script with `num_envs: 1`,
`frames_per_batch: 2048`, `minibatch_size: 64` (the rest are its defaults, CleanRL's) and
`eval_every` set to the number of iterations, so the last iteration evaluates the policy it
collects with. CleanRL: its script (benchmarks/cleanrl.py fetches and adapts it), with one more
change: after training it evaluates as ours does, on the same seeds (those of ours' last
iteration): the actor's mean, observations normalized by the training env's running statistics
(frozen) and clipped at 10, actions clipped to the action space, raw rewards summed. One
difference in what is evaluated: ours evaluates the policy before the last update, CleanRL's after
it, an update whose annealed learning rate is 1 / (steps / 2048) of the first's.

The two sides run at the same time (ours' trials one after another on one worker, CleanRL's seeds
one after another, one torch thread). Prints each seed's final evaluated return, the mean and
standard deviation over seeds on each side, and the training curves' last episodes.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml
from cleanrl import cleanrl_script  # benchmarks/cleanrl.py, beside this script
from report import Figures, arguments, describe  # benchmarks/report.py, beside this script

ROOT = Path(__file__).resolve().parents[1]
TASK = "Hopper-v5"
FRAMES_PER_BATCH, MINIBATCH = 2048, 64


def options(parser) -> None:
    parser.add_argument("--seeds", type=int, default=1, help="seeds 0 .. N-1 on both sides (default 1)")
    parser.add_argument(
        "--steps", type=int, default=10 * FRAMES_PER_BATCH, help="env steps per seed (default 20480; 1M: 999424)"
    )
    parser.add_argument("--eval-episodes", type=int, default=5, help="episodes of the final evaluation (default 5)")
    parser.add_argument(
        "--curves", type=Path, metavar="FILE", help="also write both sides' curves and evaluations (docs/results.py)"
    )


def evaluation(episodes: int) -> tuple[str, str, str, bool]:
    """The adaptation that evaluates CleanRL's final agent as choreograph's evaluation does."""
    code = f"""\
    # benchmark: evaluate as choreograph does, on the seeds of its last iteration's evaluation
    normalizer = envs.envs[0]
    while not isinstance(normalizer, gym.wrappers.NormalizeObservation):
        normalizer = normalizer.env
    obs_mean, obs_var = normalizer.obs_rms.mean, normalizer.obs_rms.var
    eval_env = gym.make(args.env_id)
    eval_seeds = np.random.SeedSequence([args.seed, num_updates - 1]).generate_state({episodes}).astype(np.int64)
    eval_returns = []
    for eval_seed in eval_seeds:
        eval_obs, _ = eval_env.reset(seed=int(eval_seed))
        eval_total, eval_done = 0.0, False
        while not eval_done:
            eval_x = torch.Tensor(np.clip((eval_obs - obs_mean) / np.sqrt(obs_var + 1e-8), -10, 10)).to(device)
            with torch.no_grad():
                eval_action = agent.actor_mean(eval_x[None])[0].cpu().numpy()
            eval_action = np.clip(eval_action, eval_env.action_space.low, eval_env.action_space.high)
            eval_obs, eval_reward, eval_terminated, eval_truncated, _ = eval_env.step(eval_action)
            eval_total += float(eval_reward)
            eval_done = eval_terminated or eval_truncated
        eval_returns.append(eval_total)
    print("EVAL:", " ".join(repr(r) for r in eval_returns))
    envs.close()
    writer.close()
"""
    return ("the final agent evaluated as choreograph evaluates", "    envs.close()\n    writer.close()\n", code, True)


def ours(args, seeds: list[int], scratch: Path, out: dict) -> None:
    iterations = args.steps // FRAMES_PER_BATCH
    sweep = {
        "name": "ppo-reference",
        "algorithm": "ppo",
        "task": TASK,
        "policy": {"type": "mlp", "hidden": [64, 64]},
        "seeds": seeds,
        "budget": {"env_steps": iterations * FRAMES_PER_BATCH},
        "params": {
            "num_envs": 1,
            "frames_per_batch": FRAMES_PER_BATCH,
            "minibatch_size": MINIBATCH,
            "eval_every": iterations,
            "eval_episodes": args.eval_episodes,
        },
        "dashboard": {"motion_every": 0},
    }
    path, run_dir = scratch / "ours.yaml", scratch / "ours"
    path.write_text(yaml.safe_dump(sweep))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    command = [sys.executable, "-m", "orchestrator.cli", "run", str(path), "--workers", "1", "--run-dir", str(run_dir)]
    started = time.perf_counter()
    result = subprocess.run(command, env=env, capture_output=True, text=True)
    out["seconds"] = time.perf_counter() - started
    if result.returncode != 0:
        out["error"] = f"choreograph run failed ({result.returncode}):\n{result.stdout[-3000:]}{result.stderr[-3000:]}"
        return
    for trial in json.loads((run_dir / "summary.json").read_text())["trials"]:
        rows = [json.loads(line) for line in (run_dir / "trials" / trial["id"] / "metrics.jsonl").open()]
        out[trial["seed"]] = {
            "eval_return": rows[-1]["eval_return"],
            "curve": [(r["env_steps"], r["mean_return"]) for r in rows if r["mean_return"] is not None],
        }


def cleanrl(args, script: Path, seed: int) -> dict:
    options = {
        "--env-id": TASK,
        "--seed": seed,
        "--total-timesteps": args.steps,
        "--num-envs": 1,
        "--num-steps": FRAMES_PER_BATCH,
        "--num-minibatches": FRAMES_PER_BATCH // MINIBATCH,
        "--cuda": "False",
        "--track": "False",
        "--capture-video": "False",
    }
    command = [sys.executable, "-u", str(script), *(str(x) for pair in options.items() for x in pair)]
    threads = {var: "1" for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}  # 1 torch thread
    env = os.environ | threads | {"CUDA_VISIBLE_DEVICES": "", "PYTHONWARNINGS": "ignore::DeprecationWarning"}
    proc = subprocess.run(command, cwd=script.parent, env=env, capture_output=True, text=True)
    lines = proc.stdout.splitlines()
    evaluated = [line for line in lines if line.startswith("EVAL:")]
    if proc.returncode != 0 or len(evaluated) != 1:
        sys.exit(f"CleanRL's script failed ({proc.returncode}):\n{proc.stdout[-3000:]}{proc.stderr[-3000:]}")
    curve = []
    for line in lines:  # "global_step=N, episodic_return=[R]"
        if line.startswith("global_step=") and "episodic_return=" in line:
            step, value = line.split(", episodic_return=")
            curve.append((int(step.removeprefix("global_step=")), float(value.strip("[] "))))
    returns = [float(x) for x in evaluated[0].split()[1:]]
    return {"eval_return": statistics.mean(returns), "curve": curve}


def summarize(name: str, sides: dict, seeds: list[int]) -> tuple[float, float]:
    finals = [sides[s]["eval_return"] for s in seeds]
    mean, std = statistics.mean(finals), statistics.stdev(finals) if len(finals) > 1 else 0.0
    last = [statistics.mean(v for _, v in sides[s]["curve"][-10:]) for s in seeds if sides[s]["curve"]]
    print(f"{name}:")
    for s, value in zip(seeds, finals):
        print(f"  seed {s}: final evaluated return {value:.1f}")
    print(
        f"  final evaluated return {mean:.1f} +- {std:.1f} (mean +- sd over {len(seeds)} seeds); "
        f"training episodes' return at the end (last 10 per seed) {statistics.mean(last):.1f}"
    )
    return mean, std


def main() -> None:
    args = arguments(__doc__, options)
    import gymnasium
    import torch

    figures = Figures(describe({"torch": torch.__version__, "gymnasium": gymnasium.__version__}))
    seeds = list(range(args.seeds))
    iterations = args.steps // FRAMES_PER_BATCH
    print(
        f"{TASK}, seeds {seeds}, {iterations} batches of {FRAMES_PER_BATCH} steps, {args.eval_episodes} eval episodes"
    )
    mine: dict = {}
    theirs: dict = {}
    with tempfile.TemporaryDirectory(prefix="ppo-reference-") as scratch:
        script, source = cleanrl_script(Path(scratch) / "cleanrl", "CleanRL:", [evaluation(args.eval_episodes)])
        side = threading.Thread(target=ours, args=(args, seeds, Path(scratch), mine))
        side.start()
        started = time.perf_counter()
        if script is None:
            print(f"CleanRL: {source}; so ours alone")
        else:
            for seed in seeds:
                theirs[seed] = cleanrl(args, script, seed)
        theirs_seconds = time.perf_counter() - started
        side.join()
    if "error" in mine:
        sys.exit(mine["error"])
    print(f"ours {mine['seconds']:.0f} s, CleanRL {theirs_seconds:.0f} s (at the same time, 2 sides on the machine)")
    mean, std = summarize("choreograph", mine, seeds)
    their_mean, their_std = summarize(f"CleanRL ({source})", theirs, seeds) if theirs else (None, None)
    figures.add(
        "hopper_ppo_final_eval_return_mean", mean, "return", peers={} if not theirs else {"cleanrl": their_mean}
    )
    figures.add("hopper_ppo_final_eval_return_sd", std, "return", peers={} if not theirs else {"cleanrl": their_std})
    if theirs:
        gap = (mean - their_mean) / their_std if their_std else float("nan")
        print(f"ours' mean minus CleanRL's, in CleanRL's standard deviations: {gap:+.2f} (target >= -1)")
        figures.add("hopper_ppo_mean_gap_in_cleanrl_sd", gap, "sd", target=-1.0)
    figures.write(args.json)
    if args.curves is not None:
        sides = {"choreograph": {s: mine[s] for s in seeds}} | ({"cleanrl": theirs} if theirs else {})
        settings = {
            "steps": iterations * FRAMES_PER_BATCH,
            "frames_per_batch": FRAMES_PER_BATCH,
            "eval_episodes": args.eval_episodes,
        }
        args.curves.write_text(json.dumps({"task": TASK, **settings, "sides": sides}) + "\n")
        print(f"curves written to {args.curves}")


if __name__ == "__main__":
    main()
