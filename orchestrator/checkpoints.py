"""Checkpoint files: a trial's whole state in a form that loads without running any code.

A checkpoint is
    b"CHORCKPT" | u16 version | sha256 of everything after it | u32 header length |
    header (UTF-8 JSON) | array buffers
The header holds `meta` (trial id, iteration, ...) and the state as a tree whose containers are
tagged objects: {"d": [[key, value], ...]} (keys str or int), {"l": [...]}, {"t": [...]}, and
arrays by index into the buffer table: {"a": i} (numpy), {"s": i} (numpy scalar), {"T": i} (torch
tensor). Strings, numbers, booleans and null are themselves. Unlike a pickle, nothing in the file
names a class to construct or a function to call: the worst a forged file can do is fail to load.
"""

from __future__ import annotations

import hashlib
import json
import struct
import sys
from typing import Any

import numpy as np

MAGIC = b"CHORCKPT"
VERSION = 1
_HEAD = struct.Struct("<8sH32s")  # magic, version, sha256 of the tail
# Everything the algorithms' state holds: floats, integers, booleans, and torch's generator bytes.
_DTYPES = {"<f4", "<f8", "<i4", "<i8", "<u4", "<u8", "|u1", "|i1", "|b1"}


class CheckpointError(ValueError):
    """A file that is not an intact checkpoint."""


class CheckpointVersionError(CheckpointError):
    """An intact checkpoint of a format version this choreograph does not read."""


def encode(meta: dict[str, Any], state: Any) -> bytes:
    arrays: list[np.ndarray] = []
    tree = _encode(state, arrays)
    table, offset = [], 0
    for array in arrays:
        table.append({"dtype": array.dtype.str, "shape": list(array.shape), "offset": offset})
        offset += array.nbytes
    header = json.dumps({"meta": meta, "tree": tree, "arrays": table}).encode()
    tail = struct.pack("<I", len(header)) + header + b"".join(a.tobytes() for a in arrays)
    return _HEAD.pack(MAGIC, VERSION, hashlib.sha256(tail).digest()) + tail


def decode(data: bytes) -> tuple[dict[str, Any], Any]:
    """(meta, state); raises CheckpointError, and nothing else, on a damaged or forged file."""
    if len(data) < _HEAD.size + 4:
        raise CheckpointError(f"{len(data)} bytes: too short to be a checkpoint (truncated?)")
    magic, version, digest = _HEAD.unpack_from(data)
    if magic != MAGIC:
        raise CheckpointError("not a choreograph checkpoint (bad magic)")
    if version != VERSION:
        raise CheckpointVersionError(f"checkpoint format version {version}; this choreograph reads {VERSION}")
    tail = memoryview(data)[_HEAD.size :]
    if hashlib.sha256(tail).digest() != digest:
        raise CheckpointError("checksum mismatch (truncated or corrupted)")
    try:
        [header_len] = struct.unpack_from("<I", tail)
        header = json.loads(bytes(tail[4 : 4 + header_len]))
        buffers = tail[4 + header_len :]
        arrays = [_array(entry, buffers) for entry in header["arrays"]]
        return header["meta"], _decode(header["tree"], arrays)
    except CheckpointError:
        raise
    except (ValueError, TypeError, KeyError, IndexError, RecursionError) as exc:
        raise CheckpointError(f"malformed contents: {type(exc).__name__}: {exc}") from None


def _encode(value: Any, arrays: list[np.ndarray]) -> Any:
    if isinstance(value, np.ndarray | np.generic):  # first: np.float64 is also a float
        return {"a" if isinstance(value, np.ndarray) else "s": _add(np.asarray(value), arrays)}
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, dict):
        return {"d": [[_key(k), _encode(v, arrays)] for k, v in value.items()]}
    if isinstance(value, list | tuple):
        return {"l" if isinstance(value, list) else "t": [_encode(v, arrays) for v in value]}
    torch = sys.modules.get("torch")  # a tensor can only exist once torch is imported
    if torch is not None and isinstance(value, torch.Tensor):
        return {"T": _add(value.detach().cpu().numpy(), arrays)}
    raise TypeError(f"cannot checkpoint a {type(value).__name__}: algorithms' state must be plain data")


def _key(key: Any) -> str | int:
    if isinstance(key, bool) or not isinstance(key, str | int):
        raise TypeError(f"cannot checkpoint a dict key of type {type(key).__name__}")
    return key


def _add(array: np.ndarray, arrays: list[np.ndarray]) -> int:
    array = np.asarray(array, dtype=array.dtype.newbyteorder("<"), order="C")  # keeps 0-d arrays 0-d
    if array.dtype.str not in _DTYPES:
        raise TypeError(f"cannot checkpoint an array of dtype {array.dtype}")
    arrays.append(array)
    return len(arrays) - 1


def _array(entry: dict, buffers: memoryview) -> np.ndarray:
    dtype, shape, offset = entry["dtype"], entry["shape"], entry["offset"]
    if dtype not in _DTYPES:
        raise CheckpointError(f"array dtype {dtype!r} is not one a checkpoint holds")
    if not (isinstance(shape, list) and all(isinstance(n, int) and n >= 0 for n in shape)):
        raise CheckpointError(f"bad array shape {shape!r}")
    nbytes = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    if not (isinstance(offset, int) and 0 <= offset and offset + nbytes <= len(buffers)):
        raise CheckpointError(f"array of {nbytes} bytes at {offset!r} lies outside the file")
    return np.frombuffer(buffers[offset : offset + nbytes], dtype=dtype).reshape(shape).copy()


def _decode(node: Any, arrays: list[np.ndarray]) -> Any:
    if node is None or isinstance(node, bool | int | float | str):
        return node
    if not (isinstance(node, dict) and len(node) == 1):
        raise CheckpointError(f"unexpected node {str(node)[:80]}")
    [(tag, body)] = node.items()
    if tag == "d":
        out = {}
        for key, value in body:
            if isinstance(key, bool) or not isinstance(key, str | int):
                raise CheckpointError(f"bad dict key {key!r}")
            out[key] = _decode(value, arrays)
        return out
    if tag in ("l", "t"):
        items = [_decode(v, arrays) for v in body]
        return items if tag == "l" else tuple(items)
    if tag in ("a", "s", "T"):
        if isinstance(body, bool) or not isinstance(body, int) or not 0 <= body < len(arrays):
            raise CheckpointError(f"bad array reference {body!r}")
        array = arrays[body]
        if tag == "a":
            return array
        if tag == "s":
            return array[()]
        import torch

        return torch.from_numpy(array)
    raise CheckpointError(f"unknown tag {tag!r}")
