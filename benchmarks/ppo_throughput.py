"""PPO throughput on Hopper-v5, frames/s including updates: choreograph vs torchrl's own loop and
CleanRL's ppo_continuous_action.py, all three in the same invocation.

    .venv/bin/python benchmarks/ppo_throughput.py [--json FILE]     # about 5 minutes on 2 cores

(a) `choreograph run --workers 2` (this checkout's code: `python -m orchestrator.cli` with the
    checkout first on PYTHONPATH), one seed, MLP 64x64, frames_per_batch 2048, minibatch 64,
    10 epochs. Frames/s over the window from the first to the last metrics.jsonl row (wall_time;
    frames = env_steps difference), so start-up and the first iteration (first collection, first
    update) are left out; "whole" is env_steps / the last row's elapsed_s (from the trial's start).
(b) The same PPO settings with torchrl's Collector (torchrl >= 0.12's name for SyncDataCollector),
    ProbabilisticActor (TanhNormal), ValueOperator, GAE, ClipPPOLoss and Adam, in this process with
    one torch thread. "window" is timed like (a): from the end of the first update to the end of
    the last; "whole" from the collector's first step.
(c) CleanRL's ppo_continuous_action.py (cleanrl 1.2.0, MIT), fetched with `pip download --no-deps`
    into a temporary folder (never into the repo), unpacked from the wheel or sdist, adapted there to
    gymnasium 1.x (benchmarks/cleanrl.py; every change printed as a diff) and run from there as a
    subprocess on the CPU with one torch thread: 1 env x 2048 steps per batch, 32 minibatches (of
    64), 10 epochs, the same number of batches; everything else its defaults. "window" is timed like
    (a): the parent stamps each "SPS:" line it reads (the script prints one at the end of every
    iteration, unbuffered), and the window runs from the first stamp to the last; "whole" is the
    script's own last SPS figure (global_step over the time since its start_time, after the envs are
    made). Where the file cannot be had (no network, no such release), the script says so and
    prints only the torchrl ratio.
"""

import os

_CLI_ENV = dict(os.environ)  # the CLI runs as a user would start it, not with this process's settings

import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402
import torchrl  # noqa: E402
from cleanrl import cleanrl_script  # noqa: E402  (benchmarks/cleanrl.py, beside this script)
from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)
from tensordict.nn import TensorDictModule  # noqa: E402
from tensordict.nn.distributions import AddStateIndependentNormalScale  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.data import LazyTensorStorage, ReplayBuffer  # noqa: E402
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement  # noqa: E402
from torchrl.envs import Compose, DoubleToFloat, GymEnv, StepCounter, TransformedEnv  # noqa: E402
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator  # noqa: E402
from torchrl.objectives import ClipPPOLoss  # noqa: E402
from torchrl.objectives.value import GAE  # noqa: E402

TASK = "Hopper-v5"
FRAMES_PER_BATCH, MINIBATCH, EPOCHS, HIDDEN = 2048, 64, 10, [64, 64]
BATCHES = 8
FRAMES = BATCHES * FRAMES_PER_BATCH
WORKERS = 2
REPEATS = 3
TARGET_TORCHRL, TARGET_CLEANRL = 4.0, 1.6  # (a)/(b), (a)/(c)
ROOT = Path(__file__).resolve().parents[1]  # this checkout: the CLI imports its code, not an installed copy
# Reference figures from shared/knowledge/anchors.md, not measured here (Hopper-v5, one thread).
CLEANRL_ANCHOR = (1050, 1200)
TORCHRL_SOTA = (420, 470)
# ppo_continuous_action.py's own options, set to the settings of (a) and (b); the rest are its defaults.
CLEANRL_ARGS = {
    "--env-id": TASK,
    "--total-timesteps": FRAMES,
    "--num-envs": 1,
    "--num-steps": FRAMES_PER_BATCH,
    "--num-minibatches": FRAMES_PER_BATCH // MINIBATCH,
    "--update-epochs": EPOCHS,
    "--cuda": "False",
    "--track": "False",
    "--capture-video": "False",
}

SWEEP = f"""\
name: ppo-throughput
algorithm: ppo
task: {TASK}
policy: {{type: mlp, hidden: {HIDDEN}}}
seeds: [0]
budget: {{env_steps: {FRAMES}}}
params: {{frames_per_batch: {FRAMES_PER_BATCH}, minibatch_size: {MINIBATCH}, epochs: {EPOCHS}}}
"""


def choreograph(sweep: Path, run_dir: Path) -> dict:
    command = [sys.executable, "-m", "orchestrator.cli", "run", str(sweep), "--workers", str(WORKERS)]
    path = os.pathsep.join([str(ROOT), *filter(None, [_CLI_ENV.get("PYTHONPATH")])])
    proc = subprocess.run(
        [*command, "--run-dir", str(run_dir)],
        env=_CLI_ENV | {"PYTHONPATH": path},  # workers inherit it
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    if proc.returncode != 0:
        log = run_dir / "workers.log"  # gone with the temporary directory once this exits
        workers = f"\nworkers.log:\n{log.read_text()[-3000:]}" if log.exists() else ""
        sys.exit(f"choreograph run failed ({proc.returncode}):\n{proc.stdout[-4000:]}{workers}")
    (trial,) = json.loads((run_dir / "summary.json").read_text())["trials"]
    rows = [json.loads(line) for line in (run_dir / "trials" / trial["id"] / "metrics.jsonl").read_text().splitlines()]
    first, last = rows[0], rows[-1]
    return {
        "frames": trial["env_steps"],
        "window": (last["env_steps"] - first["env_steps"]) / (last["wall_time"] - first["wall_time"]),
        "whole": trial["env_steps"] / last["elapsed_s"],
        "update_fps": statistics.median(r["update_fps"] for r in rows),
    }


def torchrl_ppo(seed: int) -> dict:
    torch.manual_seed(seed)
    env = TransformedEnv(GymEnv(TASK), Compose(DoubleToFloat(), StepCounter()))
    env.set_seed(seed)
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.action_spec.shape[-1]
    mean = MLP(in_features=obs_dim, out_features=act_dim, num_cells=HIDDEN, activation_class=torch.nn.Tanh)
    actor = ProbabilisticActor(
        TensorDictModule(
            torch.nn.Sequential(mean, AddStateIndependentNormalScale(act_dim)), ["observation"], ["loc", "scale"]
        ),
        in_keys=["loc", "scale"],
        spec=env.action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": env.action_spec.space.low, "high": env.action_spec.space.high},
        return_log_prob=True,
    )
    value = MLP(in_features=obs_dim, out_features=1, num_cells=HIDDEN, activation_class=torch.nn.Tanh)
    critic = ValueOperator(value, in_keys=["observation"])
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.0, critic_coeff=0.5, normalize_advantage=True)
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=False)
    optimizer = torch.optim.Adam(loss.parameters(), lr=3e-4, eps=1e-5)
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(FRAMES_PER_BATCH), sampler=SamplerWithoutReplacement(), batch_size=MINIBATCH
    )
    collector = Collector(
        env, actor, frames_per_batch=FRAMES_PER_BATCH, total_frames=FRAMES, auto_register_policy_transforms=False
    )

    collect_s, update_s, ends = [], [], []
    started = mark = time.perf_counter()
    for batch in collector:
        collected = time.perf_counter()
        with torch.no_grad():  # once per batch, as CleanRL and choreograph do
            gae(batch)
        buffer.extend(batch.reshape(-1))  # overwrites the previous batch: the storage holds one
        for _ in range(EPOCHS * FRAMES_PER_BATCH // MINIBATCH):
            losses = loss(buffer.sample())
            total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
            optimizer.zero_grad()
            total.backward()
            torch.nn.utils.clip_grad_norm_(loss.parameters(), 0.5)
            optimizer.step()
        collector.update_policy_weights_()
        ends.append(time.perf_counter())
        collect_s.append(collected - mark)
        update_s.append(ends[-1] - collected)
        mark = ends[-1]
    collector.shutdown()
    frames = len(ends) * FRAMES_PER_BATCH
    return {
        "frames": frames,
        "window": (frames - FRAMES_PER_BATCH) / (ends[-1] - ends[0]),
        "whole": frames / (ends[-1] - started),
        "collect_s": statistics.median(collect_s[1:]),
        "update_s": statistics.median(update_s[1:]),
    }


def cleanrl_ppo(script: Path, seed: int) -> dict:
    options = [str(x) for pair in CLEANRL_ARGS.items() for x in pair]
    command = [sys.executable, "-u", str(script), "--seed", str(seed), *options]
    threads = {var: "1" for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}  # 1 torch thread
    env = _CLI_ENV | threads | {"CUDA_VISIBLE_DEVICES": "", "PYTHONWARNINGS": "ignore::DeprecationWarning"}
    stamps: list[float] = []
    sps: list[int] = []
    tail: list[str] = []
    with subprocess.Popen(
        command, cwd=script.parent, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
    ) as proc:
        assert proc.stdout is not None
        for line in proc.stdout:
            now = time.perf_counter()  # the end of an iteration, give or take a pipe's latency
            if line.startswith("SPS:"):
                stamps.append(now)
                sps.append(int(line.split()[1]))
            tail = [*tail[-40:], line]
    if proc.returncode != 0 or len(stamps) != BATCHES:
        sys.exit(f"CleanRL's script failed ({proc.returncode}, {len(stamps)} iterations):\n{''.join(tail)}")
    return {
        "frames": len(stamps) * FRAMES_PER_BATCH,
        "window": (len(stamps) - 1) * FRAMES_PER_BATCH / (stamps[-1] - stamps[0]),
        "whole": sps[-1],
    }


def main() -> None:
    args = arguments(__doc__)
    began = time.perf_counter()
    torch.set_num_threads(1)
    import gymnasium

    versions = {"torch": torch.__version__, "torchrl": torchrl.__version__, "gymnasium": gymnasium.__version__}
    figures = Figures(describe(versions))
    runs: list[dict] = []
    bares: list[dict] = []
    cleans: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="ppo-throughput-") as tmp:
        script, source = cleanrl_script(Path(tmp) / "cleanrl", "(c)")
        if script is None:
            print(f"(c) CleanRL: {source}; so no CleanRL figures, only the torchrl ratio")
        sweep = Path(tmp) / "sweep.yaml"
        sweep.write_text(SWEEP)
        for repeat in range(REPEATS):
            sides = [
                lambda r=repeat: runs.append(choreograph(sweep, Path(tmp) / f"run{r}")),
                lambda r=repeat: bares.append(torchrl_ppo(r)),
                *([lambda r=repeat: cleans.append(cleanrl_ppo(script, r))] if script is not None else []),
            ]
            # Alternate the order so drifting load hits all alike.
            for side in sides if repeat % 2 == 0 else sides[::-1]:
                side()

    columns = {
        "(a) window": ([r["window"] for r in runs], ",.0f"),
        "(a) whole": ([r["whole"] for r in runs], ",.0f"),
        "(a) upd fps": ([r["update_fps"] for r in runs], ",.0f"),
        "(b) window": ([b["window"] for b in bares], ",.0f"),
        "(b) whole": ([b["whole"] for b in bares], ",.0f"),
        "(b) coll s": ([b["collect_s"] for b in bares], ".2f"),
        "(b) upd s": ([b["update_s"] for b in bares], ".2f"),
        "(a)/(b)": ([r["window"] / b["window"] for r, b in zip(runs, bares)], ".2f"),
    }
    if cleans:
        columns |= {
            "(c) window": ([c["window"] for c in cleans], ",.0f"),
            "(c) whole": ([c["whole"] for c in cleans], ",.0f"),
            "(a)/(c)": ([r["window"] / c["window"] for r, c in zip(runs, cleans)], ".2f"),
        }
    done = f"(a) {runs[0]['frames']:,}, (b) {bares[0]['frames']:,}"
    done += f", (c) {cleans[0]['frames']:,}" if cleans else ""
    print(
        f"\n{TASK}, MLP {HIDDEN}, frames_per_batch {FRAMES_PER_BATCH}, minibatch {MINIBATCH}, epochs {EPOCHS}, "
        f"{FRAMES:,} frames per run ({done}); frames/s incl. updates"
    )
    print("  ".join(f"{h:>11}" for h in ["repeat", *columns]))
    for i in range(REPEATS):
        print("  ".join([f"{i + 1:>11}", *(f"{values[i]:>11{f}}" for values, f in columns.values())]))
    medians = {h: statistics.median(values) for h, (values, _) in columns.items()}
    print("  ".join(["median".rjust(11), *(f"{medians[h]:>11{f}}" for h, (_, f) in columns.items())]))
    print(
        f"  (a) choreograph run --workers {WORKERS}; window: first to last metrics row; whole: from the trial's start;"
        "\n      upd fps: median per-iteration update_fps from metrics.jsonl"
        "\n  (b) torchrl Collector loop in this process, 1 torch thread; window timed like (a);"
        "\n      coll s / upd s: median per batch, first batch left out"
    )
    if cleans:
        print(
            f"  (c) CleanRL ppo_continuous_action.py ({source}, adapted), a subprocess with 1 torch thread;"
            "\n      window: first to last of its per-iteration SPS lines, as they arrive; whole: its own last SPS"
        )

    a = medians["(a) window"]
    print(
        f"\nmeasured: (a)/(b) (median of the repeats' window ratios) {medians['(a)/(b)']:.2f}   "
        f"target >= {TARGET_TORCHRL}"
    )
    if cleans:
        print(
            f"measured: (a)/(c) (median of the repeats' window ratios) {medians['(a)/(c)']:.2f}   "
            f"target >= {TARGET_CLEANRL}"
        )
        print(
            f"  (c)'s whole loop {medians['(c) whole']:,.0f} steps/s beside CleanRL's figure in "
            f"shared/knowledge/anchors.md: {CLEANRL_ANCHOR[0]:,}-{CLEANRL_ANCHOR[1]:,}"
        )
    else:
        print(f"not measured: (a)/(c), CleanRL ({source})")
    low, high = TORCHRL_SOTA
    print(
        f"reference, NOT measured here: torchrl's sota PPO {low:,}-{high:,} frames/s (shared/knowledge/anchors.md), "
        f"(a)/it {a / high:.2f}-{a / low:.2f}"
    )

    peers = {"torchrl Collector loop": medians["(b) window"]}
    whole_peers = {"torchrl Collector loop": medians["(b) whole"]}
    if cleans:
        peers["CleanRL ppo_continuous_action"] = medians["(c) window"]
        whole_peers["CleanRL ppo_continuous_action"] = medians["(c) whole"]
    figures.add("choreograph PPO window", a, "frames/s", None, peers)
    figures.add("choreograph PPO whole", medians["(a) whole"], "frames/s", None, whole_peers)
    figures.add("choreograph update_fps", medians["(a) upd fps"], "frames/s")
    figures.add("torchrl collect per batch", medians["(b) coll s"], "s")
    figures.add("torchrl update per batch", medians["(b) upd s"], "s")
    figures.add("choreograph / torchrl Collector loop", medians["(a)/(b)"], "ratio", TARGET_TORCHRL)
    if cleans:
        figures.add("choreograph / CleanRL ppo_continuous_action", medians["(a)/(c)"], "ratio", TARGET_CLEANRL)
    print(f"total time {time.perf_counter() - began:.0f} s")
    figures.write(args.json)


if __name__ == "__main__":
    main()
