"""PPO throughput on Hopper-v5, frames/s including updates: choreograph vs torchrl's own loop.

    .venv/bin/python benchmarks/ppo_throughput.py     # about 2.5 minutes on 2 cores

(a) `choreograph run --workers 2`, one seed, MLP 64x64, frames_per_batch 2048, minibatch 64,
    10 epochs. Frames/s over the window from the first to the last metrics.jsonl row (wall_time;
    frames = env_steps difference), so start-up and the first iteration (first collection, first
    update) are left out; "whole" is env_steps / the last row's elapsed_s (from the trial's start).
(b) The same PPO settings with torchrl's Collector (torchrl >= 0.12's name for SyncDataCollector),
    ProbabilisticActor (TanhNormal), ValueOperator, GAE, ClipPPOLoss and Adam, in this process with
    one torch thread. "window" is timed like (a): from the end of the first update to the end of
    the last; "whole" from the collector's first step.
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
from report import describe  # noqa: E402  (benchmarks/report.py, beside this script)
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
# Reference figures from shared/knowledge/anchors.md, not measured here (Hopper-v5, one thread).
CLEANRL = (1050, 1200)
TORCHRL_SOTA = (420, 470)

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
    command = [str(Path(sys.executable).with_name("choreograph")), "run", str(sweep), "--workers", str(WORKERS)]
    proc = subprocess.run(
        [*command, "--run-dir", str(run_dir)], env=_CLI_ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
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


def main() -> None:
    began = time.perf_counter()
    torch.set_num_threads(1)
    print(f"machine: {describe({'torch': torch.__version__, 'torchrl': torchrl.__version__})}")
    runs, bares = [], []
    with tempfile.TemporaryDirectory(prefix="ppo-throughput-") as tmp:
        sweep = Path(tmp) / "sweep.yaml"
        sweep.write_text(SWEEP)
        for repeat in range(REPEATS):
            # Alternate the order so drifting load hits both alike.
            if repeat % 2 == 0:
                runs.append(choreograph(sweep, Path(tmp) / f"run{repeat}"))
                bares.append(torchrl_ppo(repeat))
            else:
                bares.append(torchrl_ppo(repeat))
                runs.append(choreograph(sweep, Path(tmp) / f"run{repeat}"))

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
    print(
        f"\n{TASK}, MLP {HIDDEN}, frames_per_batch {FRAMES_PER_BATCH}, minibatch {MINIBATCH}, epochs {EPOCHS}, "
        f"{FRAMES:,} frames per run ((a) {runs[0]['frames']:,}, (b) {bares[0]['frames']:,}); frames/s incl. updates"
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

    a = medians["(a) window"]
    print(f"\nmeasured: (a)/(b) (median of the repeats' window ratios) {medians['(a)/(b)']:.2f}   target >= 3")
    print("reference figures NOT measured by this script (shared/knowledge/anchors.md, Hopper-v5, one thread):")
    for name, (low, high), target in (("torchrl sota PPO", TORCHRL_SOTA, 3.0), ("CleanRL PPO", CLEANRL, 1.5)):
        print(
            f"  {name:<17} {f'{low:,}-{high:,}':>11} frames/s   (a)/it {a / high:.2f}-{a / low:.2f}   "
            f"target >= {target}x, i.e. (a) >= {target * high:,.0f} frames/s"
        )
    print(f"total time {time.perf_counter() - began:.0f} s")


if __name__ == "__main__":
    main()
