"""The wire format between coordinator and workers, derived from the kinds' own definitions.

A job is one kind of request, a batch of them, for one task and policy spec; its reply holds one
result per request, in order. Messages are
    b"CHOR" | u16 version | u32 header length | header (UTF-8 JSON) | array buffers
The header names the message and the kind, and holds every scalar field (of the envelope, of the
fields a kind shares across a job's requests, sent once, and of each row) and the shape of every
array. Dtypes and the order of the buffers are not sent: they follow from the kind's declaration,
so a kind's encoding is its definition. `decode` checks every byte count, shape and field, runs the
kinds' own validators on every row, and raises `ProtocolError` (and nothing else) on bad input.
Nothing is unpickled or executed.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Annotated, Any, ClassVar, TypeVar

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, TypeAdapter, ValidationError, model_validator

from workers.contract.motion import ImitateSpec
from workers.contract.policies import PolicySpec

MAGIC = b"CHOR"
VERSION = 6
MAX_MESSAGE_BYTES = 64 * 2**20
MAX_HEADER_BYTES = 2**20
MAX_ROWS = 1024
_PREFIX = struct.Struct("<4sHI")

JobId = Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9_.:/-]+$")


class ProtocolError(ValueError):
    """A message that is not a well-formed, valid choreograph message."""


@dataclass(frozen=True)
class Array:
    """How an array field travels: its little-endian dtype and number of dimensions."""

    dtype: str
    ndim: int

    @property
    def itemsize(self) -> int:
        return _ITEMSIZE[self.dtype]


_ITEMSIZE = {"<f8": 8, "<i8": 8, "|b1": 1}


def _coerce(spec: Array) -> Callable[[Any], np.ndarray]:
    def coerce(value: Any) -> np.ndarray:
        array = np.asarray(value)
        if array.ndim != spec.ndim:
            raise ValueError(f"expected an array of {spec.ndim} dimensions, got {array.ndim}")
        if spec.dtype == "|b1" and array.dtype != np.bool_:
            if array.size and (array.astype(np.uint8) > 1).any():
                raise ValueError("expected booleans (0 or 1)")
        return array.astype(spec.dtype, copy=False)

    return coerce


def _array(dtype: str, ndim: int) -> Any:
    spec = Array(dtype, ndim)
    return Annotated[np.ndarray, BeforeValidator(_coerce(spec)), spec]


Vector = _array("<f8", 1)
Matrix = _array("<f8", 2)
Tensor3 = _array("<f8", 3)
IntVector = _array("<i8", 1)
BoolVector = _array("|b1", 1)


class Part(BaseModel):
    """Data that travels: scalar fields in the header, `Array` fields as raw buffers, nested parts
    flattened into dotted names."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, arbitrary_types_allowed=True)


class Result(Part):
    """What a worker returns for one request."""


REQUESTS: dict[str, type[Request]] = {}


class Request(Part):
    """What an algorithm asks workers to do, once per row of a job. A subclass is a kind: it names
    itself (KIND) and its result type (RESULT), and lists the fields that are the same in every
    request of one job (SHARED), which travel once per job."""

    KIND: ClassVar[str]
    RESULT: ClassVar[type[Result]]
    SHARED: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        if cls.KIND in REQUESTS:
            raise TypeError(f"request kind {cls.KIND!r} is defined twice")
        REQUESTS[cls.KIND] = cls

    def check_shared(self) -> None:
        """Raise ValueError when the SHARED fields are not what a worker can run; checked once per
        job, for all its requests, rather than in each request's own validator."""

    def answered_by(self, result: Result) -> str | None:
        """Why `result` cannot be the answer to this request (None when it can)."""
        return None

    def batches_with(self, other: Request) -> bool:
        """Whether both can travel in one job: same kind, equal shared fields."""
        return type(other) is type(self) and all(_equal(getattr(self, f), getattr(other, f)) for f in self.SHARED)


def _equal(a: Any, b: Any) -> bool:
    # Requests of one iteration, and rows of a decoded job, hold the very same shared arrays.
    return a is b or (bool(np.array_equal(a, b)) if isinstance(a, np.ndarray) else a == b)


class Job(BaseModel):
    """Requests of one kind for one task and policy spec, sent to one worker."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, arbitrary_types_allowed=True)
    job_id: str = JobId
    task: Annotated[str, Field(max_length=100)] | ImitateSpec
    policy: PolicySpec
    requests: tuple[Request, ...]

    @model_validator(mode="after")
    def _one_kind(self) -> Job:
        if not 1 <= len(self.requests) <= MAX_ROWS:
            raise ValueError(f"a job holds 1 to {MAX_ROWS} requests, got {len(self.requests)}")
        first = self.requests[0]
        if not all(first.batches_with(r) for r in self.requests[1:]):
            raise ValueError(f"a job's requests must be of one kind and agree on {', '.join(first.SHARED)}")
        first.check_shared()
        return self

    @property
    def kind(self) -> type[Request]:
        return type(self.requests[0])

    def accepts(self, reply: Reply) -> str | None:
        """Why `reply`'s results do not answer this job's requests (None when they do)."""
        if len(reply.results) != len(self.requests):
            return f"{len(reply.results)} results for {len(self.requests)} requests"
        for i, (request, result) in enumerate(zip(self.requests, reply.results)):
            if not isinstance(result, request.RESULT):
                return f"result {i} is a {type(result).__name__}, not a {request.RESULT.__name__}"
            problem = request.answered_by(result)
            if problem is not None:
                return f"result {i}: {problem}"
        return None


class Reply(BaseModel):
    """A job's results, in request order."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, arbitrary_types_allowed=True)
    job_id: str = JobId
    worker: str = Field(max_length=200)
    seconds: float = Field(ge=0)
    results: tuple[Result, ...] = Field(min_length=1, max_length=MAX_ROWS)


class JobError(BaseModel):
    """A job the worker could not run (bad job, or a failure inside it)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)
    job_id: str = Field(max_length=200)
    reason: str = Field(max_length=4000)


Message = Job | Reply | JobError


# -- the layout of a part, from its declaration ---------------------------------------------------


@dataclass(frozen=True)
class _Layout:
    scalars: tuple[str, ...]  # dotted names
    arrays: tuple[tuple[str, Array], ...]


@cache
def _layout(part: type[Part], only: tuple[str, ...] | None = None, skip: tuple[str, ...] = ()) -> _Layout:
    """The scalar and array fields of `part`, nested parts flattened (`start.physics`); `only` or
    `skip` select top-level fields."""
    scalars: list[str] = []
    arrays: list[tuple[str, Array]] = []
    for name, info in part.model_fields.items():
        if (only is not None and name not in only) or name in skip:
            continue
        spec = next((m for m in info.metadata if isinstance(m, Array)), None)
        nested = info.annotation if isinstance(info.annotation, type) and issubclass(info.annotation, Part) else None
        if spec is not None:
            arrays.append((name, spec))
        elif nested is not None:
            inner = _layout(nested)
            scalars += [f"{name}.{s}" for s in inner.scalars]
            arrays += [(f"{name}.{a}", s) for a, s in inner.arrays]
        else:
            scalars.append(name)
    return _Layout(tuple(scalars), tuple(arrays))


def _get(part: Part, dotted: str) -> Any:
    value: Any = part
    for name in dotted.split("."):
        value = getattr(value, name)
    return value


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for dotted, value in flat.items():
        node = out
        *parents, leaf = dotted.split(".")
        for name in parents:
            node = node.setdefault(name, {})
        node[leaf] = value
    return out


def _scalar(value: Any) -> Any:
    return value.model_dump(mode="json") if isinstance(value, BaseModel) else value


# -- encode ----------------------------------------------------------------------------------------


def encode(message: Message) -> bytes:
    buffers: list[bytes] = []
    shapes: list[list[int]] = []

    def take(part: Part, layout: _Layout) -> dict[str, Any]:
        for name, spec in layout.arrays:
            array = np.ascontiguousarray(_get(part, name), dtype=spec.dtype)
            shapes.append(list(array.shape))
            buffers.append(array.tobytes())
        return {name: _scalar(_get(part, name)) for name in layout.scalars}

    if isinstance(message, JobError):
        header: dict[str, Any] = {"message": "job_error", "kind": "", "envelope": message.model_dump(mode="json")}
        header |= {"shared": {}, "rows": []}
    elif isinstance(message, Job):
        kind = message.kind
        shared = take(message.requests[0], _layout(kind, only=kind.SHARED))
        rows = [take(r, _layout(kind, skip=kind.SHARED)) for r in message.requests]
        envelope = message.model_dump(mode="json", exclude={"requests"})
        header = {"message": "job", "kind": kind.KIND, "envelope": envelope, "shared": shared, "rows": rows}
    else:
        kind_name = _result_kind(type(message.results[0]))
        if any(type(r) is not type(message.results[0]) for r in message.results):
            raise ValueError("a reply's results must be of one kind")
        rows = [take(r, _layout(type(r))) for r in message.results]
        envelope = message.model_dump(mode="json", exclude={"results"})
        header = {"message": "reply", "kind": kind_name, "envelope": envelope, "shared": {}, "rows": rows}
    header["shapes"] = shapes
    data = json.dumps(header, allow_nan=False).encode()
    return b"".join([_PREFIX.pack(MAGIC, VERSION, len(data)), data, *buffers])


def _result_kind(result: type[Result]) -> str:
    for kind in REQUESTS.values():
        if kind.RESULT is result:
            return kind.KIND
    raise ValueError(f"{result.__name__} is no request kind's result")


# -- decode ----------------------------------------------------------------------------------------


M = TypeVar("M", Job, Reply, JobError)


def decode(data: bytes, expected: type[M], kind: type[Request] | None = None) -> M:
    """Parse and validate one message of type `expected` (a reply: to requests of `kind`)."""
    header, offset = _header(data)
    message = header["message"]
    want = {Job: "job", Reply: "reply", JobError: "job_error"}[expected]
    if message != want:
        raise ProtocolError(f"unexpected message {message!r}; expected {want!r}")
    if expected is JobError:
        if header["kind"] or header["shared"] or header["rows"] or header["shapes"]:
            raise ProtocolError("a job_error carries no kind, rows or arrays")
        return _validate(JobError, header["envelope"], "job_error")
    named = REQUESTS.get(header["kind"]) if isinstance(header["kind"], str) else None
    if named is None or (kind is not None and named is not kind):
        wanted = kind.KIND if kind is not None else ", ".join(REQUESTS)
        raise ProtocolError(f"unexpected kind {header['kind']!r}; expected {wanted}")
    rows = header["rows"]
    if not isinstance(rows, list) or not 1 <= len(rows) <= MAX_ROWS:
        raise ProtocolError(f"rows must be a list of 1 to {MAX_ROWS} entries")
    if not isinstance(header["envelope"], dict) or not isinstance(header["shared"], dict):
        raise ProtocolError("envelope and shared must be objects")
    reader = _Buffers(data, offset, header["shapes"])
    if expected is Job:
        shared_layout, row_layout = _layout(named, only=named.SHARED), _layout(named, skip=named.SHARED)
        shared = reader.part(header["shared"], shared_layout, "shared")
        parts = _validate_rows(
            named, [_nest(shared | reader.part(row, row_layout, f"row {i}")) for i, row in enumerate(rows)]
        )
        if header["envelope"].keys() & {"requests"}:
            raise ProtocolError("the envelope must not hold the rows")
        reader.done()
        return _validate(Job, {**header["envelope"], "requests": tuple(parts)}, "job")
    if header["shared"]:
        raise ProtocolError("a reply shares no fields")
    result = named.RESULT
    layout = _layout(result)
    parts = _validate_rows(result, [_nest(reader.part(row, layout, f"row {i}")) for i, row in enumerate(rows)])
    if header["envelope"].keys() & {"results"}:
        raise ProtocolError("the envelope must not hold the rows")
    reader.done()
    return _validate(Reply, {**header["envelope"], "results": tuple(parts)}, "reply")


def _header(data: bytes) -> tuple[dict[str, Any], int]:
    if len(data) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message of {len(data)} bytes exceeds the {MAX_MESSAGE_BYTES}-byte limit")
    if len(data) < _PREFIX.size:
        raise ProtocolError(f"message of {len(data)} bytes is shorter than the {_PREFIX.size}-byte prefix")
    magic, version, header_len = _PREFIX.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError("not a choreograph message (bad magic bytes)")
    if version != VERSION:
        raise ProtocolError(f"protocol version {version}, this side speaks {VERSION}")
    if header_len > MAX_HEADER_BYTES or _PREFIX.size + header_len > len(data):
        raise ProtocolError(f"header length {header_len} is out of bounds")
    try:
        header = json.loads(data[_PREFIX.size : _PREFIX.size + header_len])
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ProtocolError(f"header is not UTF-8 JSON: {exc}") from None
    keys = {"message", "kind", "envelope", "shared", "rows", "shapes"}
    if not isinstance(header, dict) or set(header) != keys:
        raise ProtocolError(f"header must be an object with exactly: {', '.join(sorted(keys))}")
    return header, _PREFIX.size + header_len


class _Buffers:
    """The arrays after the header, read in declaration order against the header's shapes."""

    def __init__(self, data: bytes, offset: int, shapes: Any):
        if not isinstance(shapes, list):
            raise ProtocolError("shapes must be a list")
        self.data, self.offset, self.shapes, self.next = data, offset, shapes, 0

    def part(self, scalars: Any, layout: _Layout, where: str) -> dict[str, Any]:
        if not isinstance(scalars, dict) or set(scalars) != set(layout.scalars):
            raise ProtocolError(f"{where}: fields must be exactly: {', '.join(layout.scalars) or 'none'}")
        values = dict(scalars)
        for name, spec in layout.arrays:
            values[name] = self._array(name, spec, where)
        return values

    def _array(self, name: str, spec: Array, where: str) -> np.ndarray:
        if self.next >= len(self.shapes):
            raise ProtocolError(f"{where}: no shape for array {name}")
        shape = self.shapes[self.next]
        self.next += 1
        dims = shape if type(shape) is list and len(shape) == spec.ndim else None
        if dims is None or not all(type(n) is int and 0 <= n < 2**31 for n in dims):
            raise ProtocolError(f"{where}: array {name} shape {shape!r} must be {spec.ndim} non-negative integers")
        count = math.prod(shape)
        nbytes = count * spec.itemsize
        if self.offset + nbytes > len(self.data):
            raise ProtocolError(f"{where}: array {name} needs {nbytes} bytes, {len(self.data) - self.offset} remain")
        if spec.dtype == "|b1":
            raw = np.frombuffer(self.data, dtype=np.uint8, count=count, offset=self.offset)
            if (raw > 1).any():
                raise ProtocolError(f"{where}: array {name} must hold booleans (0 or 1)")
        array = np.frombuffer(self.data, dtype=spec.dtype, count=count, offset=self.offset).reshape(shape)
        self.offset += nbytes
        return array

    def done(self) -> None:
        if self.next != len(self.shapes):
            raise ProtocolError(f"{len(self.shapes) - self.next} shapes more than the arrays declared")
        if self.offset != len(self.data):
            raise ProtocolError(f"{len(self.data) - self.offset} trailing bytes after the arrays")


def _validate(model: type[BaseModel], values: Any, where: str) -> Any:
    try:
        return model.model_validate(values)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or where}: {e['msg']}" for e in exc.errors())
        raise ProtocolError(f"invalid {where}: {problems}") from None
    except (TypeError, ValueError) as exc:  # a validator that met a value of another type
        raise ProtocolError(f"invalid {where}: {exc}") from None


@cache
def _rows(model: type[Part]) -> TypeAdapter:
    return TypeAdapter(tuple[model, ...])  # type: ignore[valid-type]


def _validate_rows(model: type[Part], values: list[dict[str, Any]]) -> tuple[Any, ...]:
    """All of a message's rows in one call: pydantic's per-call overhead once per message instead of
    once per row, 15-45% of decoding a row (a coordinator at 1,000 workers decodes ~10^5 rows a
    second, benchmarks/scale.py)."""
    try:
        return _rows(model).validate_python(values)
    except ValidationError as exc:
        problems = "; ".join(
            f"row {e['loc'][0]}: {'.'.join(map(str, e['loc'][1:])) or model.__name__}: {e['msg']}" for e in exc.errors()
        )
        raise ProtocolError(f"invalid rows: {problems}") from None
    except (TypeError, ValueError) as exc:  # a validator that met a value of another type
        raise ProtocolError(f"invalid rows: {exc}") from None


def check_normalizer(obs_mean: np.ndarray, obs_std: np.ndarray) -> None:
    """What a request's observation normalizer must be for a worker to run it."""
    if obs_mean.shape != obs_std.shape:
        raise ValueError(f"obs_mean {obs_mean.shape} and obs_std {obs_std.shape} differ in shape")
    if not np.isfinite(obs_mean).all():
        raise ValueError("obs_mean must be finite")
    if not (np.isfinite(obs_std).all() and (obs_std > 0).all()):
        raise ValueError("obs_std must be finite and positive")


def all_finite(*arrays: np.ndarray) -> bool:
    joined = arrays[0] if len(arrays) == 1 else np.concatenate([a.ravel() for a in arrays])
    return bool(np.isfinite(joined).all())
