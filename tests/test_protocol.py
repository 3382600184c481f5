"""The wire format: round trips, and malformed input rejected with ProtocolError, never anything else."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from workers import protocol
from workers.policies import LinearPolicy, MlpPolicy

finite = st.floats(-1e6, 1e6, allow_nan=False)


@st.composite
def rollout_jobs(draw) -> protocol.RolloutJob:
    rows, n_params, obs_dim = draw(st.integers(1, 4)), draw(st.integers(1, 40)), draw(st.integers(1, 12))
    return protocol.RolloutJob(
        job_id=draw(st.from_regex(r"\A[A-Za-z0-9_.:/-]{1,40}\Z")),
        task=draw(st.sampled_from(["Hopper-v5", "Swimmer-v5"])),
        policy=draw(st.sampled_from([LinearPolicy(), MlpPolicy(hidden=[8]), MlpPolicy(hidden=[4, 3])])),
        params=draw(hnp.arrays(np.float64, (rows, n_params), elements=finite)),
        obs_mean=draw(hnp.arrays(np.float64, obs_dim, elements=finite)),
        obs_std=draw(hnp.arrays(np.float64, obs_dim, elements=st.floats(1e-6, 1e3))),
        seeds=draw(hnp.arrays(np.int64, (rows, draw(st.integers(1, 3))), elements=st.integers(0, 2**31))),
    )


@st.composite
def rollout_results(draw) -> protocol.RolloutResult:
    rows, episodes, obs_dim = draw(st.integers(1, 4)), draw(st.integers(1, 3)), draw(st.integers(1, 12))
    lengths = draw(hnp.arrays(np.int64, (rows, episodes), elements=st.integers(1, 1000)))
    return protocol.RolloutResult(
        job_id="t/i0/0",
        worker=draw(st.text(max_size=20)),
        seconds=draw(st.floats(0, 100)),
        returns=draw(hnp.arrays(np.float64, (rows, episodes), elements=finite)),
        lengths=lengths,
        obs_count=lengths.sum(axis=1),
        obs_mean=draw(hnp.arrays(np.float64, (rows, obs_dim), elements=finite)),
        obs_m2=draw(hnp.arrays(np.float64, (rows, obs_dim), elements=st.floats(0, 1e6))),
    )


def assert_same(a: protocol.Message, b: protocol.Message) -> None:
    assert type(a) is type(b)
    for name in type(a).model_fields:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y)
        else:
            assert x == y


@given(
    st.one_of(
        rollout_jobs(),
        rollout_results(),
        st.builds(protocol.JobError, job_id=st.text(max_size=50), reason=st.text(max_size=500)),
    )
)
def test_round_trip(message):
    assert_same(protocol.decode(protocol.encode(message)), message)


@settings(max_examples=300)
@given(rollout_jobs(), st.data())
def test_corrupted_bytes_raise_protocol_error_or_decode_validly(job, data):
    raw = bytearray(protocol.encode(job))
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(raw)))
    for candidate in (bytes(raw), bytes(raw[:cut]), bytes(raw) + b"\0"):
        try:
            decoded = protocol.decode(candidate, protocol.RolloutJob)
        except protocol.ProtocolError:
            continue
        assert isinstance(decoded, protocol.RolloutJob)  # a flip inside an array can leave a valid job


@given(st.binary(max_size=200))
def test_random_bytes_are_rejected(blob):
    with pytest.raises(protocol.ProtocolError):
        protocol.decode(blob)


def _job(**changes) -> protocol.RolloutJob:
    fields = dict(
        job_id="t/i0/0",
        task="Hopper-v5",
        policy=LinearPolicy(),
        params=np.zeros((1, 36)),
        obs_mean=np.zeros(11),
        obs_std=np.ones(11),
        seeds=np.zeros((1, 1), dtype=np.int64),
    )
    return protocol.RolloutJob(**{**fields, **changes})


def _with_header(raw: bytes, edit) -> bytes:
    _, _, n = struct.unpack_from("<4sHI", raw)
    header = json.loads(raw[10 : 10 + n])
    edit(header)
    encoded = json.dumps(header).encode()
    return raw[:6] + struct.pack("<I", len(encoded)) + encoded + raw[10 + n :]


def _set(header, path, value):
    node = header
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


MALFORMED = {
    "wrong magic": lambda raw: b"PKL\x80" + raw[4:],
    "newer version": lambda raw: raw[:4] + struct.pack("<H", 2) + raw[6:],
    "truncated": lambda raw: raw[:-3],
    "trailing bytes": lambda raw: raw + b"\0" * 8,
    "header not json": lambda raw: raw[:10] + b"\xff" + raw[11:],
    "header length past end": lambda raw: raw[:6] + struct.pack("<I", 2**20) + raw[10:],
    "dtype swapped": lambda raw: _with_header(raw, lambda h: _set(h, ["arrays", 0, 1], "<f4")),
    "pickle dtype": lambda raw: _with_header(raw, lambda h: _set(h, ["arrays", 0, 1], "|O")),
    "shape too big": lambda raw: _with_header(raw, lambda h: _set(h, ["arrays", 0, 2], [1, 10**6])),
    "negative shape": lambda raw: _with_header(raw, lambda h: _set(h, ["arrays", 0, 2], [-1, 36])),
    "arrays reordered": lambda raw: _with_header(raw, lambda h: h["arrays"].reverse()),
    "unknown kind": lambda raw: _with_header(raw, lambda h: _set(h, ["kind"], "exec")),
    "extra field": lambda raw: _with_header(raw, lambda h: _set(h, ["fields", "command"], "rm -rf /")),
    "wrong field type": lambda raw: _with_header(raw, lambda h: _set(h, ["fields", "task"], 5)),
    "bad job id": lambda raw: _with_header(raw, lambda h: _set(h, ["fields", "job_id"], "a b;c")),
    "unknown policy": lambda raw: _with_header(raw, lambda h: _set(h, ["fields", "policy"], {"type": "eval"})),
    "oversized": lambda raw: raw + b"\0" * protocol.MAX_MESSAGE_BYTES,
}


@pytest.mark.parametrize("name", MALFORMED)
def test_malformed_messages_are_rejected(name):
    with pytest.raises(protocol.ProtocolError):
        protocol.decode(MALFORMED[name](protocol.encode(_job())), protocol.RolloutJob)


@pytest.mark.parametrize(
    "changes",
    [
        {"params": np.full((1, 36), np.nan)},
        {"obs_std": np.zeros(11)},
        {"seeds": np.zeros((2, 1), dtype=np.int64)},
        {"seeds": -np.ones((1, 1), dtype=np.int64)},
        {"obs_mean": np.zeros(3)},
    ],
)
def test_inconsistent_jobs_are_rejected(changes):
    with pytest.raises(ValueError):
        _job(**changes)


def test_a_result_is_not_accepted_where_a_job_is_expected():
    result = protocol.JobError(job_id="x", reason="r")
    with pytest.raises(protocol.ProtocolError, match="unexpected message kind 'job_error'"):
        protocol.decode(protocol.encode(result), protocol.RolloutJob)


def test_inconsistent_trajectories_are_rejected():
    from tests.test_collect import collect_job
    from workers.worker import JobRunner

    good = JobRunner("here").collect(collect_job("t", [0], 200))
    assert protocol.decode(protocol.encode(good), protocol.Trajectories).final_at.shape[1] == 2
    ended = np.argwhere(good.terminated | good.truncated)
    bad_versions = {
        "an episode end is not listed": {"final_at": ended[:-1], "final_obs": good.final_obs[:-1]},
        "steps both terminated and truncated": {"truncated": good.terminated.copy()},
        "a NaN observation": {"obs": np.where(good.obs == good.obs[0, 0, 0], np.nan, good.obs)},
        "end state of the wrong slot count": {"end_steps": np.zeros(2, dtype=np.int64)},
    }
    for name, changes in bad_versions.items():
        raw = protocol.encode(good.model_copy(update=changes))  # model_copy skips validation: as a forger would
        try:
            protocol.decode(raw, protocol.Trajectories)
        except protocol.ProtocolError:
            continue
        pytest.fail(f"accepted trajectories where {name}")
