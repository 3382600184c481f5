"""Zenoh key expressions and session settings: where the coordinator and its workers meet.

Every key starts with the run's namespace (`--namespace`, default "choreograph"), so runs that
share routers stay apart; the access control rules of `choreograph certs init` name it too.
"""

from __future__ import annotations

import ipaddress
import json
import re
from collections.abc import Sequence
from pathlib import Path

import zenoh

DEFAULT_NAMESPACE = "choreograph"
# A frozen peer (SIGSTOP, host crash, partition) is noticed only when its lease runs out.
LEASE_MS = 3000
SCHEMES = ("tcp", "tls", "quic")  # reliable links; quic and tls need certificates (--zenoh-config)
SECURE_SCHEMES = ("tls", "quic")

_NAMESPACE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_ENDPOINT = re.compile(r"^(?P<scheme>[a-z0-9]+)/(?P<host>[A-Za-z0-9_.-]+|\[[0-9A-Fa-f:.]+\]):(?P<port>[0-9]{1,5})$")


def check_namespace(namespace: str) -> str:
    if not _NAMESPACE.match(namespace):
        raise ValueError(f"namespace {namespace!r} must be 1 to 64 letters, digits, '-' or '_'")
    return namespace


def worker_tokens(namespace: str) -> str:
    return f"{namespace}/worker/*"


def worker_token(namespace: str, worker_id: str) -> str:
    return f"{namespace}/worker/{worker_id}"


def job_key(namespace: str, worker_id: str) -> str:
    return f"{namespace}/worker/{worker_id}/job"


def environment_key(namespace: str, worker_id: str) -> str:
    return f"{namespace}/worker/{worker_id}/environment"


def worker_id_of(token_key: str) -> str:
    return token_key.rsplit("/", 1)[-1]


def zid_of(worker_id: str) -> str:
    """Worker ids end in their session's Zenoh id, so a reply's sender can be checked against them."""
    return worker_id.rsplit("-", 1)[-1]


def check_endpoint(endpoint: str) -> str:
    match = _ENDPOINT.match(endpoint)
    if not match:
        raise ValueError(f"endpoint {endpoint!r} must look like tcp/HOST:PORT or tls/HOST:PORT")
    if match["scheme"] not in SCHEMES:
        raise ValueError(f"endpoint {endpoint!r}: the scheme must be one of {', '.join(SCHEMES)}")
    if not 1 <= int(match["port"]) <= 65535:
        raise ValueError(f"endpoint {endpoint!r}: the port must be from 1 to 65535")
    return endpoint


def is_secure(endpoint: str) -> bool:
    return endpoint.split("/", 1)[0] in SECURE_SCHEMES


def is_loopback(endpoint: str) -> bool:
    host = endpoint.split("/", 1)[1].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to any address


class ConfigError(ValueError):
    """A Zenoh config file that Zenoh refuses; the message is Zenoh's reason."""


def _reason(exc: Exception) -> str:
    # Zenoh appends the Rust source location (" at /root/.cargo/...rs:86."): not the user's concern.
    return re.sub(r" at \S+\.rs:\d+\.?$", "", str(exc)).strip()


def load_config(path: Path | None) -> zenoh.Config:
    if path is None:
        return zenoh.Config()
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ConfigError(f"{path}: {_reason(exc)}") from None


def config(
    mode: str, *, listen: Sequence[str] = (), connect: Sequence[str] = (), base: Path | None = None
) -> zenoh.Config:
    """The config file `base` as it is (certificates, access control), with choreograph's own
    settings on top."""
    conf = load_config(base)
    try:
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    except zenoh.ZError as exc:
        raise ConfigError(f"{base}: {_reason(exc)}") from None
    return conf


def open_session(conf: zenoh.Config, where: str) -> zenoh.Session:
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise ConfigError(f"{where}: {_reason(exc)}") from None
