"""`choreograph certs init DIR --hosts ...`: a CA, certificates and Zenoh configs for runs across hosts.

Three identities, told apart by their certificates' common names:
- the coordinator and routers (`choreograph-coordinator`, `choreograph-router`) listen: their
  certificates name the given hosts (and localhost, for local workers) and may serve and connect;
- workers (`choreograph-worker`) only connect: their certificate cannot serve (client use only).

Every config holds its certificates inline (base64), so one file per role is all a host needs.
Links are mutual TLS against the CA. Access control is on, default deny, within the namespace:
the coordinator and routers may exchange anything under `NAMESPACE/**`; a worker may only declare
its job and environment queryables and its liveliness token, and reply to queries on them. It
cannot query (submit jobs), subscribe (read others' replies) or put, nor act in another namespace.
The CA's private key lives only in memory while this runs: to add a host, make a new folder.
"""

from __future__ import annotations

import base64
import datetime
import ipaddress
import json
import os
import re
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from orchestrator.errors import UserError

COMMON_NAMES = {role: f"choreograph-{role}" for role in ("coordinator", "router", "worker")}
CA_DAYS, LEAF_DAYS = 3650, 825
_HOST = re.compile(
    r"^(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$"
)
ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        if not _HOST.match(host):
            raise UserError(f"--hosts: {host!r} is neither a host name nor an IP address") from None
        return x509.DNSName(host)


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _certificate(
    subject: str, key: ec.EllipticCurvePrivateKey, issuer: x509.Certificate | None, signer: ec.EllipticCurvePrivateKey
) -> x509.CertificateBuilder:
    now = datetime.datetime.now(datetime.UTC)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)])
    return (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(issuer.subject if issuer is not None else name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=LEAF_DAYS if issuer is not None else CA_DAYS))
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(signer.public_key()), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
    )


def _ca() -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key = _key()
    usage = dict.fromkeys(
        (
            "content_commitment",
            "key_encipherment",
            "data_encipherment",
            "key_agreement",
            "encipher_only",
            "decipher_only",
        ),
        False,
    )
    cert = (
        _certificate("choreograph CA", key, None, key)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, **usage), critical=True)
        .sign(key, hashes.SHA256())
    )
    return key, cert


def _leaf(
    role: str, hosts: list[str], ca_key: ec.EllipticCurvePrivateKey, ca: x509.Certificate
) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key = _key()
    builder = _certificate(COMMON_NAMES[role], key, ca, ca_key).add_extension(
        x509.BasicConstraints(ca=False, path_length=None), critical=True
    )
    if role == "worker":
        builder = builder.add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
    else:
        names = list(dict.fromkeys([*hosts, "localhost", "127.0.0.1"]))
        builder = builder.add_extension(x509.SubjectAlternativeName([_san(h) for h in names]), critical=False)
        builder = builder.add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False
        )
    return key, builder.sign(ca_key, hashes.SHA256())


def _pem(item: x509.Certificate | ec.EllipticCurvePrivateKey) -> bytes:
    if isinstance(item, x509.Certificate):
        return item.public_bytes(serialization.Encoding.PEM)
    return item.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _acl(namespace: str, role: str) -> dict[str, Any]:
    trusted = [COMMON_NAMES["coordinator"], COMMON_NAMES["router"]]
    rules: list[dict[str, Any]] = [
        {
            "id": "trusted",
            "messages": ALL_MESSAGES,
            "flows": ["ingress", "egress"],
            "permission": "allow",
            "key_exprs": [f"{namespace}/**"],
        },
    ]
    subjects: list[dict[str, Any]] = [{"id": "trusted", "cert_common_names": trusted}]
    policies: list[dict[str, Any]] = [{"id": "trusted", "rules": ["trusted"], "subjects": ["trusted"]}]
    if role != "worker":  # where workers connect: what a worker may do, and nothing else
        served = [f"{namespace}/worker/*/job", f"{namespace}/worker/*/environment"]
        rules += [
            {"id": "worker-declares", "messages": ["declare_queryable", "reply"], "flows": ["ingress"],
             "permission": "allow", "key_exprs": served},
            {"id": "worker-token", "messages": ["liveliness_token"], "flows": ["ingress"], "permission": "allow",
             "key_exprs": [f"{namespace}/worker/*"]},
            {"id": "worker-queried", "messages": ["query"], "flows": ["egress"], "permission": "allow",
             "key_exprs": served},
        ]  # fmt: skip
        subjects.append({"id": "workers", "cert_common_names": [COMMON_NAMES["worker"]]})
        policies.append(
            {"id": "workers", "rules": ["worker-declares", "worker-token", "worker-queried"], "subjects": ["workers"]}
        )
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _config(
    role: str, namespace: str, ca: x509.Certificate, key: ec.EllipticCurvePrivateKey, cert: x509.Certificate
) -> dict:
    def b64(item: x509.Certificate | ec.EllipticCurvePrivateKey) -> str:
        return base64.b64encode(_pem(item)).decode()

    tls: dict[str, Any] = {
        "root_ca_certificate_base64": b64(ca),
        "connect_certificate_base64": b64(cert),
        "connect_private_key_base64": b64(key),
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }
    if role != "worker":
        tls |= {"listen_certificate_base64": b64(cert), "listen_private_key_base64": b64(key)}
    return {"transport": {"link": {"tls": tls}}, "access_control": _acl(namespace, role)}


def _write(path: Path, data: bytes, secret: bool) -> Path:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600 if secret else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    return path


def init(folder: Path, hosts: list[str], namespace: str) -> list[Path]:
    """Write the CA certificate, each role's certificate and key, and each role's Zenoh config to
    the new folder `folder`; return the files written."""
    if not hosts:
        raise UserError("--hosts: give at least one host name or address that the coordinator or a router listens on")
    for host in hosts:  # every host checked before anything is written
        _san(host)
    try:
        folder.mkdir(parents=True, mode=0o700)
    except FileExistsError:
        raise UserError(f"{folder}: already exists; certs init never overwrites (choose a new folder)") from None
    ca_key, ca = _ca()
    written = [_write(folder / "ca.pem", _pem(ca), secret=False)]
    for role in COMMON_NAMES:
        key, cert = _leaf(role, hosts, ca_key, ca)
        header = (
            f"// choreograph certs init: the {role}'s Zenoh config (namespace {namespace}); it holds a private key\n"
        )
        config = header + json.dumps(_config(role, namespace, ca, key, cert), indent=2) + "\n"
        written += [
            _write(folder / f"{role}.pem", _pem(cert), secret=False),
            _write(folder / f"{role}.key", _pem(key), secret=True),
            _write(folder / f"{role}.json5", config.encode(), secret=True),
        ]
    return written
