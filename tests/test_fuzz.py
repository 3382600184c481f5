"""Fuzzing every decoder that bytes from the network reach, 10,000 cases each.

Workers decode jobs and environment probes; coordinators decode replies (of every request kind),
job errors and environments. Each case mutates a real message (bytes flipped, inserted, deleted,
cut, chunks repeated, or a header value replaced by arbitrary JSON) and decodes it: the result must
be a valid message of the expected type or the decoder's own ProtocolError. The process's address
space is capped meanwhile, so a decoder that allocated for huge declared arrays before refusing
them would raise MemoryError and fail.
"""

from __future__ import annotations

import json
import random
import resource
import struct
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from orchestrator.motion import ImitateConfig, resolve
from tests.test_collect import collect_job
from tests.test_tracking_methods import WALK
from workers.contract import environment, wire
from workers.contract.environment import Environment, Probe
from workers.contract.kinds import Evaluate, Perturb, Ping, Record, Visit
from workers.contract.planning import Follow, Linearize, Observe, Simulate
from workers.contract.policies.linear import LinearPolicy
from workers.contract.policies.open_loop import OpenLoopPolicy
from workers.contract.policies.time_varying import TimeVaryingPolicy
from workers.simulation.environment import describe
from workers.simulation.handlers import JobRunner
from workers.simulation.tasks import Task, state_size

CASES, CASES_PER_EXAMPLE = 10_000, 10
# Decoding a message may map at most this much more memory (4 times the largest message allowed).
MEMORY_BYTES = 4 * wire.MAX_MESSAGE_BYTES


def _messages() -> dict[str, tuple[bytes, object]]:
    """name -> (a real encoded message, how to decode it)."""
    runner, linear = JobRunner("fuzz"), LinearPolicy()
    normalizer = {"obs_mean": np.zeros(4), "obs_std": np.ones(4)}
    params = np.full(5, 0.1)
    walk = resolve(ImitateConfig(**WALK))
    jobs = {
        "evaluate": wire.Job(
            job_id="t/i0/0",
            task="InvertedPendulum-v5",
            policy=linear,
            requests=tuple(Evaluate(params=params * k, seeds=np.arange(2), **normalizer) for k in range(3)),
        ),
        "perturb": wire.Job(
            job_id="t/i0/1",
            task="InvertedPendulum-v5",
            policy=linear,
            requests=(Perturb(params=params, noise=0.1, seeds=np.arange(2), direction_seed=7, **normalizer),),
        ),
        "record": wire.Job(
            job_id="t/i0/2",
            task="InvertedPendulum-v5",
            policy=linear,
            requests=(Record(params=params, seed=1, **normalizer),),
        ),
        "collect": collect_job("t/i0/3", [0, 1], 16, task="InvertedPendulum-v5"),
        "simulate": wire.Job(
            job_id="t/i0/4",
            task=walk,
            policy=OpenLoopPolicy(steps=3),
            requests=(Simulate(start=np.zeros(0), offsets=np.zeros((3, 28)), sigma=0.1, noise_seed=5),),
        ),
        "ping": wire.Job(job_id="t/i0/5", task="InvertedPendulum-v5", policy=linear, requests=(Ping(), Ping())),
        "linearize": wire.Job(
            job_id="t/i0/6",
            task="InvertedPendulum-v5",
            policy=linear,
            requests=tuple(Linearize(start=np.zeros(0), action=np.full(1, a)) for a in (0.0, 1.0)),
        ),
        "visit": wire.Job(
            job_id="t/i0/8",
            task="InvertedPendulum-v5",
            policy=linear,
            requests=(Visit(params=params, seeds=np.array([1, 2]), every=3, **normalizer),),
        ),
        "observe": wire.Job(
            job_id="t/i0/9",
            task="InvertedPendulum-v5",
            policy=linear,
            requests=(Observe(start=np.zeros(state_size(Task("InvertedPendulum-v5"))), moves=np.full((2, 4), 0.1)),),
        ),
        "follow": wire.Job(
            job_id="t/i0/7",
            task="InvertedPendulum-v5",
            policy=TimeVaryingPolicy(steps=3, nq=2, nv=2, na=0),
            requests=tuple(
                Follow(
                    start=np.zeros(0),
                    seed=3,
                    actions=np.full((3, 1), a),
                    gains=np.zeros((3, 1, 4)),
                    states=np.zeros((3, 4)),
                )
                for a in (0.0, 0.5)
            ),
        ),
    }
    assert set(jobs) == set(wire.REQUESTS), "every request kind is fuzzed"  # a new kind joins here
    out: dict[str, tuple[bytes, object]] = {}
    for name, job in jobs.items():
        out[f"job ({name})"] = (wire.encode(job), lambda data: wire.decode(data, wire.Job))
        kind = job.kind
        out[f"reply ({name})"] = (
            wire.encode(runner.run(job)),
            lambda data, kind=kind: wire.decode(data, wire.Reply, kind),
        )
    out["job error"] = (
        wire.encode(wire.JobError(job_id="t/i0/0", reason="ValueError: no")),
        lambda data: wire.decode(data, wire.JobError),
    )
    probe = Probe(tasks=("InvertedPendulum-v5", walk))
    out["probe"] = (environment.encode(probe), lambda data: environment.decode(data, Probe))
    out["environment"] = (
        environment.encode(describe(["InvertedPendulum-v5"])),
        lambda data: environment.decode(data, Environment),
    )
    return out


MESSAGES = _messages()


def _json_value(rng: random.Random, depth: int = 0) -> Any:
    pick = rng.randrange(9 if depth < 3 else 6)
    if pick == 0:
        return None
    if pick == 1:
        return rng.random() < 0.5
    if pick == 2:
        return rng.choice([0, -1, 1, 2**31, -(2**63), 2**64, 10**12, rng.randrange(-1000, 1000)])
    if pick == 3:
        return rng.choice([0.0, -0.0, 1e308, float("inf"), float("nan"), rng.uniform(-1e6, 1e6)])
    if pick == 4:
        return "".join(rng.choice("ab/:.-_ \x00\u00e9\U0001f600") for _ in range(rng.randrange(12)))
    if pick == 5:
        return rng.choice(["", "evaluate", "reply", "job", "linear", "Hopper-v5", "<f8", "x" * 300])
    if pick == 6:
        return [_json_value(rng, depth + 1) for _ in range(rng.randrange(4))]
    if pick == 7:
        return [rng.randrange(-2, 10**7) for _ in range(rng.randrange(4))]  # shapes
    return {
        rng.choice(["type", "kind", "shape", "rows", "x"]): _json_value(rng, depth + 1) for _ in range(rng.randrange(3))
    }


def _edit_header(raw: bytes, rng: random.Random) -> bytes:
    """Replace one value somewhere in a wire message's JSON header (or anywhere in a JSON message)."""
    wired = raw[:4] == wire.MAGIC
    if wired:
        n = struct.unpack_from("<I", raw, 6)[0]
        header, rest = json.loads(raw[10 : 10 + n]), raw[10 + n :]
    else:
        header, rest = json.loads(raw), b""
    node = header
    for _ in range(rng.randrange(5)):
        children = list(node.values()) if isinstance(node, dict) else node if isinstance(node, list) else []
        children = [c for c in children if isinstance(c, dict | list) and c]
        if not children:
            break
        node = rng.choice(children)
    if isinstance(node, dict) and node:
        node[rng.choice(sorted(node))] = _json_value(rng)
    elif isinstance(node, list) and node:
        node[rng.randrange(len(node))] = _json_value(rng)
    encoded = json.dumps(header).encode()
    return raw[:6] + struct.pack("<I", len(encoded)) + encoded + rest if wired else encoded


def _mutate(raw: bytes, rng: random.Random) -> bytes:
    out = bytearray(raw)
    for _ in range(rng.randrange(1, 7)):
        op = rng.choice(["flip", "insert", "delete", "cut", "repeat", "header", "header"])
        at = rng.randrange(max(len(out), 1))
        if op == "flip" and out:
            out[at] ^= 1 << rng.randrange(8)
        elif op == "insert":
            out[at:at] = rng.randbytes(rng.randrange(1, 17))
        elif op == "delete":
            del out[at : at + rng.randrange(1, 65)]
        elif op == "cut":
            del out[at:]
        elif op == "repeat":
            out[at:at] = out[at : at + rng.randrange(1, 257)]
        elif op == "header":
            try:
                out = bytearray(_edit_header(bytes(out), rng))
            except (ValueError, UnicodeDecodeError, struct.error):
                pass  # an earlier mutation broke the header already
    return bytes(out)


@contextmanager
def _address_space_capped(extra_bytes: int):
    """Any allocation beyond `extra_bytes` more than this process has mapped fails (MemoryError)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    mapped = int(Path("/proc/self/statm").read_text().split()[0]) * resource.getpagesize()
    resource.setrlimit(resource.RLIMIT_AS, (mapped + extra_bytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


@pytest.mark.parametrize("name", MESSAGES)
def test_a_decoder_reachable_from_the_network_only_raises_its_own_error_and_stays_within_its_limits(name):
    raw, decode = MESSAGES[name]
    expected = type(decode(raw))  # the seed itself decodes
    outcomes = {"decoded": 0, "refused": 0}

    # Hypothesis draws a seed per example, and the example's cases are drawn from it: drawing each
    # mutation from Hypothesis costs ~0.4 ms a case, too much for 10,000 cases of 15 decoders.
    @settings(
        max_examples=CASES // CASES_PER_EXAMPLE, deadline=None, database=None, suppress_health_check=list(HealthCheck)
    )
    @given(st.integers(0, 2**64))
    def fuzz(seed):
        rng = random.Random(seed)
        for _ in range(CASES_PER_EXAMPLE):
            mutated = _mutate(raw, rng)
            try:
                decoded = decode(mutated)
            except wire.ProtocolError:
                outcomes["refused"] += 1
                continue
            assert isinstance(decoded, expected), mutated[:200]
            outcomes["decoded"] += 1

    with _address_space_capped(MEMORY_BYTES):
        fuzz()
    assert sum(outcomes.values()) == CASES and outcomes["refused"] > CASES / 4, outcomes  # they reach the checks
