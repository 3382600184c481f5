"""The wire format: round trips, and malformed input rejected with ProtocolError, never anything else."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from pydantic import BaseModel

from workers.contract import wire
from workers.contract.kinds import Collect, Evaluate, Evaluated
from workers.contract.policies.linear import LinearPolicy
from workers.contract.policies.mlp import MlpPolicy

finite = st.floats(-1e6, 1e6, allow_nan=False)


@st.composite
def jobs(draw) -> wire.Job:
    rows, n_params, obs_dim = draw(st.integers(1, 4)), draw(st.integers(1, 40)), draw(st.integers(1, 12))
    obs_mean = draw(hnp.arrays(np.float64, obs_dim, elements=finite))
    obs_std = draw(hnp.arrays(np.float64, obs_dim, elements=st.floats(1e-6, 1e3)))
    requests = tuple(
        Evaluate(
            params=draw(hnp.arrays(np.float64, n_params, elements=finite)),
            obs_mean=obs_mean,
            obs_std=obs_std,
            seeds=draw(hnp.arrays(np.int64, draw(st.integers(1, 3)), elements=st.integers(0, 2**31))),
        )
        for _ in range(rows)
    )
    return wire.Job(
        job_id=draw(st.from_regex(r"\A[A-Za-z0-9_.:/-]{1,40}\Z")),
        task=draw(st.sampled_from(["Hopper-v5", "Swimmer-v5"])),
        policy=draw(st.sampled_from([LinearPolicy(), MlpPolicy(hidden=[8]), MlpPolicy(hidden=[4, 3])])),
        requests=requests,
    )


@st.composite
def replies(draw) -> wire.Reply:
    rows, obs_dim = draw(st.integers(1, 4)), draw(st.integers(1, 12))
    results = []
    for _ in range(rows):
        episodes = draw(st.integers(1, 3))
        lengths = draw(hnp.arrays(np.int64, episodes, elements=st.integers(1, 1000)))
        results.append(
            Evaluated(
                returns=draw(hnp.arrays(np.float64, episodes, elements=finite)),
                lengths=lengths,
                obs_count=int(lengths.sum()),
                obs_mean=draw(hnp.arrays(np.float64, obs_dim, elements=finite)),
                obs_m2=draw(hnp.arrays(np.float64, obs_dim, elements=st.floats(0, 1e6))),
            )
        )
    return wire.Reply(
        job_id="t/i0/0", worker=draw(st.text(max_size=20)), seconds=draw(st.floats(0, 100)), results=tuple(results)
    )


def assert_same(a, b) -> None:
    assert type(a) is type(b)
    if isinstance(a, tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_same(x, y)
        return
    if not isinstance(a, BaseModel):
        assert a == b
        return
    for name in type(a).model_fields:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y)
        elif isinstance(x, tuple | wire.Part):
            assert_same(x, y)
        else:
            assert x == y


@given(jobs())
def test_a_job_round_trips(job):
    assert_same(wire.decode(wire.encode(job), wire.Job), job)


@given(replies())
def test_a_reply_round_trips(reply):
    assert_same(wire.decode(wire.encode(reply), wire.Reply, Evaluate), reply)


@given(st.builds(wire.JobError, job_id=st.text(max_size=50), reason=st.text(max_size=500)))
def test_a_job_error_round_trips(error):
    assert_same(wire.decode(wire.encode(error), wire.JobError), error)


def test_shared_fields_travel_once_and_a_job_of_mixed_values_is_refused():
    job = _job(rows=8)
    one = len(wire.encode(_job(rows=1)))
    # Per request: params (36 floats) and a seed; the normalizer goes once.
    assert len(wire.encode(job)) - one < 7 * (36 * 8 + 8 + 200)
    other = job.requests[0].model_copy(update={"obs_std": np.full(11, 2.0)})
    with pytest.raises(ValueError, match="agree on obs_mean, obs_std, obs_clip"):
        wire.Job(job_id="x", task="Hopper-v5", policy=LinearPolicy(), requests=(job.requests[0], other))


@settings(max_examples=300)
@given(jobs(), st.data())
def test_corrupted_bytes_raise_protocol_error_or_decode_validly(job, data):
    raw = bytearray(wire.encode(job))
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(raw)))
    for candidate in (bytes(raw), bytes(raw[:cut]), bytes(raw) + b"\0"):
        try:
            decoded = wire.decode(candidate, wire.Job)
        except wire.ProtocolError:
            continue
        assert isinstance(decoded, wire.Job)  # a flip inside an array can leave a valid job


@given(st.binary(max_size=200))
def test_random_bytes_are_rejected(blob):
    for expected in (wire.Job, wire.Reply, wire.JobError):
        with pytest.raises(wire.ProtocolError):
            wire.decode(blob, expected)


def _job(rows: int = 1, **changes) -> wire.Job:
    fields = dict(params=np.zeros(36), obs_mean=np.zeros(11), obs_std=np.ones(11), seeds=np.zeros(1, dtype=np.int64))
    requests = tuple(Evaluate(**{**fields, **changes}) for _ in range(rows))
    return wire.Job(job_id="t/i0/0", task="Hopper-v5", policy=LinearPolicy(), requests=requests)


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
    "newer version": lambda raw: raw[:4] + struct.pack("<H", wire.VERSION + 1) + raw[6:],
    "truncated": lambda raw: raw[:-3],
    "trailing bytes": lambda raw: raw + b"\0" * 8,
    "header not json": lambda raw: raw[:10] + b"\xff" + raw[11:],
    "header length past end": lambda raw: raw[:6] + struct.pack("<I", 2**20) + raw[10:],
    "shape too big": lambda raw: _with_header(raw, lambda h: _set(h, ["shapes", 2], [10**6])),
    "negative shape": lambda raw: _with_header(raw, lambda h: _set(h, ["shapes", 2], [-1])),
    "wrong ndim": lambda raw: _with_header(raw, lambda h: _set(h, ["shapes", 2], [6, 6])),
    "shape missing": lambda raw: _with_header(raw, lambda h: h["shapes"].pop()),
    "shape added": lambda raw: _with_header(raw, lambda h: h["shapes"].append([0])),
    "unknown kind": lambda raw: _with_header(raw, lambda h: _set(h, ["kind"], "exec")),
    "a reply where a job is expected": lambda raw: _with_header(raw, lambda h: _set(h, ["message"], "reply")),
    "extra envelope field": lambda raw: _with_header(raw, lambda h: _set(h, ["envelope", "command"], "rm -rf /")),
    "extra row field": lambda raw: _with_header(raw, lambda h: _set(h, ["rows", 0, "eval"], "1")),
    "a row field missing": lambda raw: _with_header(raw, lambda h: h["shared"].pop("obs_clip")),
    "wrong field type": lambda raw: _with_header(raw, lambda h: _set(h, ["envelope", "task"], 5)),
    "bad job id": lambda raw: _with_header(raw, lambda h: _set(h, ["envelope", "job_id"], "a b;c")),
    "unknown policy": lambda raw: _with_header(raw, lambda h: _set(h, ["envelope", "policy"], {"type": "eval"})),
    "no rows": lambda raw: _with_header(raw, lambda h: _set(h, ["rows"], [])),
    "oversized": lambda raw: raw + b"\0" * wire.MAX_MESSAGE_BYTES,
}


@pytest.mark.parametrize("name", MALFORMED)
def test_malformed_messages_are_rejected(name):
    with pytest.raises(wire.ProtocolError):
        wire.decode(MALFORMED[name](wire.encode(_job())), wire.Job)


@pytest.mark.parametrize(
    "changes",
    [
        {"params": np.full(36, np.nan)},
        {"obs_std": np.zeros(11)},
        {"seeds": np.zeros(0, dtype=np.int64)},
        {"seeds": -np.ones(1, dtype=np.int64)},
        {"obs_mean": np.zeros(3)},
        {"params": np.zeros((2, 36))},
    ],
)
def test_inconsistent_requests_are_rejected(changes):
    with pytest.raises(ValueError):
        _job(**changes)


def test_a_job_error_is_not_accepted_where_a_reply_is_expected():
    error = wire.JobError(job_id="x", reason="r")
    with pytest.raises(wire.ProtocolError, match="unexpected message 'job_error'"):
        wire.decode(wire.encode(error), wire.Reply, Evaluate)


def test_inconsistent_trajectories_are_rejected():
    from tests.test_collect import collect_job
    from workers.simulation.handlers import JobRunner

    job = collect_job("t", [0], 200)
    good = JobRunner("here").run(job)
    assert wire.decode(wire.encode(good), wire.Reply, type(job.requests[0])).results[0].final_steps.size > 0
    [slot] = good.results
    ended = np.flatnonzero(slot.terminated | slot.truncated)
    bad_versions = {
        "an episode end is not listed": {"final_steps": ended[:-1], "final_obs": slot.final_obs[:-1]},
        "steps both terminated and truncated": {"truncated": slot.terminated.copy()},
        "a NaN observation": {"obs": np.where(slot.obs == slot.obs[0, 0], np.nan, slot.obs)},
        "a step short": {"rewards": slot.rewards[:-1]},
    }
    for name, changes in bad_versions.items():
        forged = good.model_copy(update={"results": (slot.model_copy(update=changes),)})  # skips validation
        try:
            wire.decode(wire.encode(forged), wire.Reply, type(job.requests[0]))
        except wire.ProtocolError:
            continue
        pytest.fail(f"accepted trajectories where {name}")


def _forged(rows: np.ndarray, at: tuple, value: float) -> np.ndarray:
    rows = rows.copy()
    rows[at] = value
    return rows


def test_tracking_rows_round_trip_and_malformed_ones_are_rejected():
    """On a tracking task the results that ran episodes carry tracking rows: per episode (Evaluated,
    Collected, with the running sums in the slot's state) and per frame (Recorded). A reply whose
    rows do not fit its episodes or frames, are of another width, or hold a value out of range is
    refused."""
    from orchestrator.motion import ImitateConfig, resolve
    from tests.test_collect import collect_job
    from workers.contract.kinds import WIDTH, Record
    from workers.contract.motion import REWARD_TERMS, TRACKING_ERRORS
    from workers.simulation.handlers import JobRunner

    terms = slice(len(TRACKING_ERRORS), len(TRACKING_ERRORS) + len(REWARD_TERMS))
    walk = resolve(ImitateConfig(imitate="walk", episode_seconds=0.5))  # 15 steps
    normalizer = {"obs_mean": np.zeros(225), "obs_std": np.ones(225)}
    params = np.zeros(225 * 28 + 28)
    jobs = [
        wire.Job(
            job_id="t/e",
            task=walk,
            policy=LinearPolicy(),
            requests=(Evaluate(params=params, **normalizer, seeds=np.arange(2)),),
        ),
        collect_job("t/c", [0], 20, task=walk),
        wire.Job(
            job_id="t/r", task=walk, policy=LinearPolicy(), requests=(Record(params=params, **normalizer, seed=3),)
        ),
    ]
    runner = JobRunner("here")
    for job, rows in zip(jobs, (2, 1, 16)):  # episodes; one ended in 20 steps; the reset and 15 steps
        reply = runner.run(job)
        assert_same(wire.decode(wire.encode(reply), wire.Reply, job.kind), reply)
        [result] = reply.results
        good = result.tracking
        assert good.shape == (rows, WIDTH) and (good[:, terms] > 0).all(), good
        bad = {
            "a row missing": good[:-1],
            "another width": good[:, :-1],
            "a NaN": _forged(good, (0, 1), np.nan),
            "a negative error": _forged(good, (0, 2), -0.1),
            "a reward term above 1": _forged(good, (0, terms.start), 1.5),
            "failed neither 0 nor 1": _forged(good, (0, -1), 0.5),
        }
        if job.kind is Collect:
            bad["sums of another width"] = result.end.model_copy(update={"tracking": np.zeros(3)})
        for name, changed in bad.items():
            update = {"end": changed} if name.startswith("sums") else {"tracking": changed}
            forged = reply.model_copy(update={"results": (result.model_copy(update=update),)})  # skips validation
            with pytest.raises(wire.ProtocolError):
                wire.decode(wire.encode(forged), wire.Reply, job.kind)
