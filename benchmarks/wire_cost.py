"""What the wire costs per job: building, encoding and decoding a job and its reply, as the trial
loop and a worker do it, for the job shapes the algorithms send, as a share of the 50 ms a job is
batched to last at least (orchestrator/batching.py: JOB_TARGET_S).

    python benchmarks/wire_cost.py [--json FILE]

Per shape: microseconds for the four steps (coordinator: build and encode the job, decode the
reply; worker: decode the job, build and encode the reply), medians of 7 repeats of 200 rounds,
and their sum over 50 ms. The rows are real results, made once by the workers' own handlers.
"""

from __future__ import annotations

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

from report import Figures, arguments, describe  # noqa: E402  (benchmarks/report.py, beside this script)

from algorithms.ars import Ars, ArsParams  # noqa: E402
from algorithms.cma_es import CmaEs, CmaEsParams  # noqa: E402
from algorithms.common.interface import TrialShape  # noqa: E402
from algorithms.ppo import Ppo, PpoParams  # noqa: E402
from workers.contract import wire  # noqa: E402
from workers.contract.policies import PolicySpec, num_params  # noqa: E402
from workers.contract.policies.linear import LinearPolicy  # noqa: E402
from workers.contract.policies.mlp import MlpPolicy  # noqa: E402
from workers.simulation.handlers import JobRunner  # noqa: E402
from workers.simulation.tasks import task_info  # noqa: E402

TASK = "Hopper-v5"
JOB_S = 0.05
REPEATS, ROUNDS = 7, 200


def shape(policy: PolicySpec) -> TrialShape:
    info = task_info(TASK)
    return TrialShape(
        info.obs_dim,
        info.act_dim,
        policy,
        num_params(policy, info.obs_dim, info.act_dim),
        0,
        None,
        None,
        None,
        info.frame_dt,
        info.state,
    )


def cases() -> dict[str, tuple[PolicySpec, list[wire.Request]]]:
    linear, mlp = LinearPolicy(), MlpPolicy(hidden=[64, 64])
    cma = CmaEs(CmaEsParams(popsize=16), shape(linear).n_params, shape(linear).obs_dim, 0).ask()
    ars = Ars(ArsParams(directions=8), shape(linear)).ask()
    ppo = Ppo(PpoParams(frames_per_batch=512, num_envs=2), shape(mlp)).ask()
    return {
        "CMA-ES, 4 candidates (2 workers)": (linear, list(cma[:4])),
        "CMA-ES, 16 candidates (1 job)": (linear, list(cma)),
        "ARS, 2 directions (2 workers)": (linear, list(ars[:2])),
        "PPO 64x64, 2 slots x 256 steps": (mlp, list(ppo)),
    }


def median_us(step: Callable[[], object]) -> float:
    times = []
    for _ in range(REPEATS):
        started = time.perf_counter()
        for _ in range(ROUNDS):
            step()
        times.append((time.perf_counter() - started) / ROUNDS * 1e6)
    return statistics.median(times)


def measure(policy: PolicySpec, requests: list[wire.Request], runner: JobRunner) -> tuple[int, int, list[float]]:
    """(job bytes, reply bytes, microseconds of the four steps)."""

    def build() -> wire.Job:
        rows = tuple(type(r).model_validate(dict(r)) for r in requests)  # as the algorithm builds them
        return wire.Job(job_id="t/i0/0-1", task=TASK, policy=policy, requests=rows)

    job = build()
    payload = wire.encode(job)
    reply = runner.run(job)
    answer = wire.encode(reply)

    def build_reply() -> wire.Reply:
        results = tuple(type(r).model_validate(dict(r)) for r in reply.results)  # as a handler builds them
        return wire.Reply(job_id=reply.job_id, worker="w", seconds=0.0, results=results)

    steps = [
        median_us(lambda: wire.encode(build())),
        median_us(lambda: wire.decode(payload, wire.Job)),
        median_us(lambda: wire.encode(build_reply())),
        median_us(lambda: wire.decode(answer, wire.Reply, job.kind)),
    ]
    return len(payload), len(answer), steps


def main() -> None:
    args = arguments(__doc__)
    figures = Figures(describe({}))
    runner = JobRunner("bench")
    columns = (
        "rows",
        "job bytes",
        "reply bytes",
        "build+enc",
        "dec job",
        "enc reply",
        "dec reply",
        "sum us",
        "of 50 ms",
    )
    print(f"{'job':34s} " + " ".join(f"{c:>11s}" for c in columns))
    for name, (policy, requests) in cases().items():
        job_bytes, reply_bytes, steps = measure(policy, requests, runner)
        total = sum(steps)
        cells = [f"{len(requests):d}", f"{job_bytes:,d}", f"{reply_bytes:,d}", *(f"{s:.0f}" for s in steps)]
        cells += [f"{total:.0f}", f"{total / (JOB_S * 1e6):.2%}"]
        print(f"{name:34s} " + " ".join(f"{c:>11s}" for c in cells))
        figures.add(f"{name}: wire / {JOB_S * 1e3:.0f} ms job", total / (JOB_S * 1e6), "fraction")
        figures.add(f"{name}: wire", total, "us")
    figures.write(args.json)


if __name__ == "__main__":
    main()
