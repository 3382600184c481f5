"""`choreograph certs init DIR --hosts ...`: a CA, certificates and Zenoh configs for runs across hosts.

Identities are told apart by their certificates' common names:
- routers (`router`) and each namespace's coordinator (`coordinator@NAMESPACE`) listen: their
  certificates name the given hosts (and localhost, for local workers) and may serve and connect;
- each namespace's workers (`worker@NAMESPACE`) only connect: their certificate cannot serve.

Every config holds its certificates inline (base64), so one file per role is all a host needs.
Links are mutual TLS against the CA. Access control is on, default deny. A namespace's coordinator
may exchange anything under `NAMESPACE/**`, routers under every namespace's; a worker may only
declare its job and environment queryables and its liveliness token in its own namespace, and
reply to queries on them. It cannot query (submit jobs), subscribe (read others' replies), put, or
act in another namespace. The CA's private key lives only in memory while this runs: to add a
host or a namespace, make a new folder.

Layout: DIR/ca.pem, DIR/router.{pem,key,json5}, and each namespace's coordinator and worker files
in DIR (one namespace) or in DIR/NAMESPACE/ (several).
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

ROUTER = "router"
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


def common_name(role: str, namespace: str) -> str:
    return f"{role}@{namespace}"


def _leaf(
    name: str, serves: bool, hosts: list[str], ca_key: ec.EllipticCurvePrivateKey, ca: x509.Certificate
) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key = _key()
    builder = _certificate(name, key, ca, ca_key).add_extension(
        x509.BasicConstraints(ca=False, path_length=None), critical=True
    )
    if serves:
        names = list(dict.fromkeys([*hosts, "localhost", "127.0.0.1"]))
        builder = builder.add_extension(x509.SubjectAlternativeName([_san(h) for h in names]), critical=False)
        builder = builder.add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False
        )
    else:
        builder = builder.add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
    return key, builder.sign(ca_key, hashes.SHA256())


def _pem(item: x509.Certificate | ec.EllipticCurvePrivateKey) -> bytes:
    if isinstance(item, x509.Certificate):
        return item.public_bytes(serialization.Encoding.PEM)
    return item.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _acl(namespaces: list[str], workers_connect: bool) -> dict[str, Any]:
    """Per namespace: its coordinator and the routers may do anything in it; where workers connect
    (`workers_connect`), its workers may serve their own keys in it and do nothing else."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = [{"id": ROUTER, "cert_common_names": [ROUTER]}]
    policies: list[dict[str, Any]] = []
    for ns in namespaces:
        served = [f"{ns}/worker/*/job", f"{ns}/worker/*/environment"]
        rules.append(
            {"id": f"all {ns}", "messages": ALL_MESSAGES, "flows": ["ingress", "egress"], "permission": "allow",
             "key_exprs": [f"{ns}/**"]}
        )  # fmt: skip
        subjects.append({"id": f"coordinator {ns}", "cert_common_names": [common_name("coordinator", ns)]})
        policies.append({"id": f"trusted {ns}", "rules": [f"all {ns}"], "subjects": [ROUTER, f"coordinator {ns}"]})
        if workers_connect:
            rules += [
                {"id": f"worker serves {ns}", "messages": ["declare_queryable", "reply"], "flows": ["ingress"],
                 "permission": "allow", "key_exprs": served},
                {"id": f"worker token {ns}", "messages": ["liveliness_token"], "flows": ["ingress"],
                 "permission": "allow", "key_exprs": [f"{ns}/worker/*"]},
                {"id": f"worker queried {ns}", "messages": ["query"], "flows": ["egress"], "permission": "allow",
                 "key_exprs": served},
            ]  # fmt: skip
            subjects.append({"id": f"workers {ns}", "cert_common_names": [common_name("worker", ns)]})
            policies.append(
                {
                    "id": f"workers {ns}",
                    "rules": [f"worker serves {ns}", f"worker token {ns}", f"worker queried {ns}"],
                    "subjects": [f"workers {ns}"],
                }
            )
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _config(
    serves: bool, acl: dict[str, Any], ca: x509.Certificate, key: ec.EllipticCurvePrivateKey, cert: x509.Certificate
) -> dict[str, Any]:
    def b64(item: x509.Certificate | ec.EllipticCurvePrivateKey) -> str:
        return base64.b64encode(_pem(item)).decode()

    tls: dict[str, Any] = {
        "root_ca_certificate_base64": b64(ca),
        "connect_certificate_base64": b64(cert),
        "connect_private_key_base64": b64(key),
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }
    if serves:
        tls |= {"listen_certificate_base64": b64(cert), "listen_private_key_base64": b64(key)}
    return {"transport": {"link": {"tls": tls}}, "access_control": acl}


def _write(path: Path, data: bytes, secret: bool) -> Path:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600 if secret else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    return path


def folder_of(folder: Path, namespace: str, namespaces: list[str]) -> Path:
    """Where a namespace's coordinator and worker files are."""
    return folder if len(namespaces) == 1 else folder / namespace


def init(folder: Path, hosts: list[str], namespaces: list[str]) -> list[Path]:
    """Write the CA certificate, and each identity's certificate, key and Zenoh config, to the new
    folder `folder`; return the files written."""
    if not hosts:
        raise UserError("--hosts: give at least one host name or address that the coordinator or a router listens on")
    for host in hosts:  # every host checked before anything is written
        _san(host)
    namespaces = list(dict.fromkeys(namespaces))
    try:
        folder.mkdir(parents=True, mode=0o700)
    except FileExistsError:
        raise UserError(f"{folder}: already exists; certs init never overwrites (choose a new folder)") from None
    ca_key, ca = _ca()
    written = [_write(folder / "ca.pem", _pem(ca), secret=False)]

    def identity(home: Path, role: str, name: str, serves: bool, acl: dict[str, Any], what: str) -> None:
        key, cert = _leaf(name, serves, hosts, ca_key, ca)
        header = f"// choreograph certs init: {what}'s Zenoh config (identity {name}); it holds a private key\n"
        config = header + json.dumps(_config(serves, acl, ca, key, cert), indent=2) + "\n"
        written.extend(
            [
                _write(home / f"{role}.pem", _pem(cert), secret=False),
                _write(home / f"{role}.key", _pem(key), secret=True),
                _write(home / f"{role}.json5", config.encode(), secret=True),
            ]
        )

    identity(folder, ROUTER, ROUTER, True, _acl(namespaces, workers_connect=True), "a router")
    for ns in namespaces:
        home = folder_of(folder, ns, namespaces)
        home.mkdir(mode=0o700, exist_ok=True)
        for role, serves in (("coordinator", True), ("worker", False)):
            acl = _acl([ns], workers_connect=serves)  # workers connect to coordinators, never to workers
            identity(home, role, common_name(role, ns), serves, acl, f"namespace {ns}'s {role}")
    return written
