"""The checkpoint format: exact round trips of both algorithms' state, and damaged or forged files
rejected with CheckpointError, never anything else."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from algorithms.cma_es import CmaEs, CmaEsParams
from orchestrator import checkpoints
from orchestrator.rundir import latest_checkpoint
from workers.contract.kinds import Evaluated


def same(a, b) -> bool:
    if isinstance(a, np.ndarray | np.generic):
        return type(a) is type(b) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, dict):
        return type(b) is dict and list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return type(a) is type(b) and len(a) == len(b) and all(map(same, a, b))
    return type(a) is type(b) and (a == b or (a != a and b != b))


def test_a_tree_of_every_kind_of_value_comes_back_exactly():
    state = {
        "ints": {0: 1, 1: -(2**100)},  # pycma/numpy generator states hold 128-bit integers
        "floats": [0.1, float("inf"), float("nan")],
        "tuple": (True, None, "text"),
        "arrays": [np.arange(6, dtype=np.float32).reshape(2, 3), np.zeros(0, dtype=np.int64), np.array(True)],
        "scalar": np.float64(2.5),
        "tensors": [torch.ones(2, 2), torch.tensor(3.0), torch.Generator().manual_seed(1).get_state()],
    }
    meta, back = checkpoints.decode(checkpoints.encode({"iteration": 3}, state))
    assert meta == {"iteration": 3} and same(state, back)


def test_cma_es_continues_from_its_state_exactly():
    """pycma's state travels as the fitness values told, replayed on load."""

    def run(iterations: int, reload_at: int | None = None) -> list[dict]:
        algo, rng, rows = CmaEs(CmaEsParams(popsize=6), 12, 3, seed=7), np.random.default_rng(0), []
        for i in range(iterations):
            if i == reload_at:
                _, state = checkpoints.decode(checkpoints.encode({}, algo.state_dict()))
                algo = CmaEs(CmaEsParams(popsize=6), 12, 3, seed=7)
                algo.load_state_dict(state)
            requests = algo.ask()
            results = [
                Evaluated(
                    returns=np.array([-float(np.sum((r.params - 1) ** 2))]),
                    lengths=np.array([5]),
                    obs_count=5,
                    obs_mean=rng.normal(size=3),
                    obs_m2=np.ones(3),
                )
                for r in requests
            ]
            rows.append(algo.tell(results))
        return rows

    assert run(12, reload_at=7) == run(12)


def test_a_state_that_does_not_replay_is_refused():
    algo = CmaEs(CmaEsParams(popsize=6), 12, 3, seed=7)
    state = algo.state_dict() | {"es_mean": np.ones(12)}
    with pytest.raises(ValueError, match="does not rebuild"):
        CmaEs(CmaEsParams(popsize=6), 12, 3, seed=7).load_state_dict(state)


def test_only_plain_data_can_be_checkpointed():
    with pytest.raises(TypeError, match="plain data"):
        checkpoints.encode({}, {"object": object()})


GOOD = checkpoints.encode({"iteration": 1}, {"a": np.arange(4.0), "t": torch.zeros(3)})


@pytest.mark.parametrize(
    "damage",
    [lambda b: b[:-1], lambda b: b[:30], lambda b: b[:20] + bytes([b[20] ^ 1]) + b[21:], lambda b: b"PK" + b[2:]],
    ids=["truncated by a byte", "cut short", "one bit flipped", "another format"],
)
def test_a_damaged_file_is_detected(damage):
    with pytest.raises(checkpoints.CheckpointError):
        checkpoints.decode(damage(GOOD))


def _forge(header: object, buffers: bytes = b"") -> bytes:
    """A file with a valid checksum around contents of our choosing."""
    import hashlib

    body = json.dumps(header).encode()
    tail = struct.pack("<I", len(body)) + body + buffers
    return struct.pack("<8sH", b"CHORCKPT", 1) + hashlib.sha256(tail).digest() + tail


@pytest.mark.parametrize(
    "header",
    [
        {"meta": {}, "tree": {"a": 0}, "arrays": [{"dtype": "<f8", "shape": [100], "offset": 0}]},
        {"meta": {}, "tree": {"a": 0}, "arrays": [{"dtype": "|O", "shape": [1], "offset": 0}]},
        {"meta": {}, "tree": {"a": 5}, "arrays": []},
        {"meta": {}, "tree": {"pickle": "cos\nsystem\n"}, "arrays": []},
        {"meta": {}, "tree": {"d": [[[1], 2]]}, "arrays": []},
        {"meta": {}, "tree": {"a": 0}, "arrays": [{"dtype": "<f8", "shape": [-1], "offset": 0}]},
        [1, 2],
    ],
    ids=[
        "array past the end",
        "object dtype",
        "dangling reference",
        "unknown tag",
        "list as key",
        "bad shape",
        "not a header",
    ],
)
def test_a_forged_file_with_a_valid_checksum_is_refused(header):
    with pytest.raises(checkpoints.CheckpointError):
        checkpoints.decode(_forge(header, b"\0" * 16))


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), st.integers(0, len(GOOD) - 1))
def test_random_damage_raises_only_checkpoint_error(noise, at):
    for data in (noise, GOOD[:at] + noise + GOOD[at + len(noise) :]):
        try:
            checkpoints.decode(data)
        except checkpoints.CheckpointError:
            pass


def test_the_newest_intact_checkpoint_is_used_and_damaged_ones_named(tmp_path):
    for iteration in (2, 4, 6):
        (tmp_path / f"{iteration:08d}.ckpt").write_bytes(checkpoints.encode({"iteration": iteration}, {}))
    (tmp_path / ".00000008.ckpt.tmp").write_bytes(GOOD[:10])  # a write that never finished
    newest = tmp_path / "00000006.ckpt"
    newest.write_bytes(newest.read_bytes()[:-3])
    warnings = []
    meta, _ = latest_checkpoint(tmp_path, warnings.append)
    assert meta["iteration"] == 4
    assert len(warnings) == 1 and str(newest) in warnings[0] and "checksum" in warnings[0]
