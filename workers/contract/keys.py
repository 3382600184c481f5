"""Zenoh key expressions and session settings: where the coordinator and its workers meet."""

from __future__ import annotations

import json
import re
from collections.abc import Sequence

import zenoh

NAMESPACE = "choreograph"
WORKER_TOKENS = f"{NAMESPACE}/worker/*"
# A frozen peer (SIGSTOP, host crash, partition) is noticed only when its lease runs out.
LEASE_MS = 3000


def worker_token(worker_id: str) -> str:
    return f"{NAMESPACE}/worker/{worker_id}"


def job_key(worker_id: str) -> str:
    return f"{NAMESPACE}/worker/{worker_id}/job"


def worker_id_of(token_key: str) -> str:
    return token_key.rsplit("/", 1)[-1]


_ENDPOINT = re.compile(r"^(tcp|tls|udp|quic)/[A-Za-z0-9_.:\[\]-]+:[0-9]{1,5}$")


def check_endpoint(endpoint: str) -> str:
    if not _ENDPOINT.match(endpoint):
        raise ValueError(f"endpoint {endpoint!r} must look like tcp/HOST:PORT")
    return endpoint


def config(mode: str, *, listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return conf
