"""`choreograph certs init`, and the checks on Zenoh configs, endpoints and namespaces."""

from __future__ import annotations

import base64
import json
import stat

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from orchestrator.coordinator import free_loopback_endpoint
from tests.conftest import run_cli
from workers.contract import keys


def _cert(path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def _config(path) -> dict:
    return json.loads(path.read_text().split("\n", 1)[1])  # after the comment line


def test_certs_init_writes_identities_keys_private_and_never_overwrites(tmp_path):
    folder = tmp_path / "certs"
    made = run_cli("certs", "init", str(folder), "--hosts", "head.lab,10.0.0.5")
    assert made.returncode == 0, made.stdout + made.stderr
    names = {p.name for p in folder.iterdir()}
    assert names == {
        f"{role}.{ext}" for role in ("coordinator", "worker", "router") for ext in ("pem", "key", "json5")
    } | {"ca.pem"}
    for path in folder.iterdir():
        secret = path.suffix in (".key", ".json5")  # the configs hold their keys inline
        assert stat.S_IMODE(path.stat().st_mode) == (0o600 if secret else 0o644), path
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700

    ca = _cert(folder / "ca.pem")
    for role, name in (
        ("coordinator", "coordinator@choreograph"),
        ("router", "router"),
        ("worker", "worker@choreograph"),
    ):
        cert = _cert(folder / f"{role}.pem")
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        assert cert.issuer == ca.subject
        usages = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        if role == "worker":  # it cannot pose as a coordinator or router: no server use, no host names
            assert list(usages) == [ExtendedKeyUsageOID.CLIENT_AUTH]
            with pytest.raises(x509.ExtensionNotFound):
                cert.extensions.get_extension_for_class(x509.SubjectAlternativeName)
        else:
            assert ExtendedKeyUsageOID.SERVER_AUTH in usages
            sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
            assert {"head.lab", "localhost"} <= set(sans.get_values_for_type(x509.DNSName))
            assert {"10.0.0.5", "127.0.0.1"} <= {str(ip) for ip in sans.get_values_for_type(x509.IPAddress)}
        config = _config(folder / f"{role}.json5")
        assert config["transport"]["link"]["tls"]["enable_mtls"] is True
        assert config["access_control"]["enabled"] is True and config["access_control"]["default_permission"] == "deny"
        keys.load_config(folder / f"{role}.json5")  # Zenoh reads it

    again = run_cli("certs", "init", str(folder), "--hosts", "head.lab")
    assert again.returncode == 2 and "never overwrites" in again.stdout
    assert _cert(folder / "ca.pem") == ca


@pytest.mark.parametrize(
    "args, message",
    [
        (["--hosts", "head lab"], "neither a host name nor an IP address"),
        (["--hosts", ","], "at least one host"),
        (["--hosts", "h", "--namespace", "a/b"], "--namespace: namespace 'a/b' must be"),
    ],
)
def test_certs_init_refuses_bad_input_and_writes_nothing(tmp_path, args, message):
    result = run_cli("certs", "init", str(tmp_path / "certs"), *args)
    assert result.returncode == 2 and message in " ".join(result.stdout.split()), result.stdout
    assert not (tmp_path / "certs").exists()


CONFIGS = {"missing.json5": None, "colour.json5": '{colour: "blue"}', "broken.json5": "{mode: "}
CASES = [
    ("run", ["--listen", "udp/127.0.0.1:7447"], "the scheme must be one of tcp, tls, quic"),
    ("run", ["--listen", "tcp/127.0.0.1:99999"], "the port must be from 1 to 65535"),
    ("run", ["--listen", "127.0.0.1:7447"], "must look like tcp/HOST:PORT"),
    ("run", ["--listen", "tls/127.0.0.1:7447"], "TLS needs certificates: --zenoh-config FILE"),
    ("run", ["--connect", "quic/10.0.0.1:7447"], "TLS needs certificates"),
    ("run", ["--namespace", "a*"], "--namespace: namespace 'a*' must be"),
    ("run", ["--zenoh-config", "missing.json5"], "No such file or directory"),
    ("run", ["--zenoh-config", "colour.json5"], "unknown field `colour`"),
    ("run", ["--zenoh-config", "broken.json5"], "expected array, boolean"),
    ("resume", ["--zenoh-config", "colour.json5"], "unknown field `colour`"),
    ("resume", ["--connect", "udp/h:1"], "the scheme must be one of"),
    ("worker", ["--connect", "tcp/127.0.0.1:7447", "--zenoh-config", "colour.json5"], "unknown field `colour`"),
    ("worker", ["--connect", "tls/h:7447"], "TLS needs certificates"),
    ("worker", ["--connect", "tcp/h:1", "--namespace", "x y"], "--namespace: namespace 'x y' must be"),
    ("router", ["--listen", "tcp/127.0.0.1:7447", "--zenoh-config", "colour.json5"], "unknown field `colour`"),
    ("router", ["--listen", "tcp/127.0.0.1:7447", "--connect", "ws/h:1"], "the scheme must be one of"),
]


@pytest.mark.parametrize("what, flags, message", CASES)
def test_bad_endpoints_namespaces_and_zenoh_configs_are_exit_2_with_the_reason(
    tmp_path, sweep_file, what, flags, message
):
    for name, text in CONFIGS.items():
        if text is not None:
            (tmp_path / name).write_text(text)
    flags = [str(tmp_path / flag) if flag in CONFIGS else flag for flag in flags]
    lead = {"run": ["run", str(sweep_file())], "resume": ["resume", str(tmp_path)]}.get(what, [what])
    result = run_cli(*lead, *flags, timeout=60)
    assert result.returncode == 2, result.stdout + result.stderr
    assert message in " ".join(result.stdout.split()), result.stdout
    assert "Traceback" not in result.stdout + result.stderr


def test_listening_beyond_this_host_without_tls_warns_and_names_certs_init(sweep_file, tmp_path):
    port = free_loopback_endpoint().rsplit(":", 1)[1]
    result = run_cli(
        "run",
        str(sweep_file(seeds=[0])),
        "--listen",
        f"tcp/0.0.0.0:{port}",
        "--workers",
        "1",
        "--run-dir",
        str(tmp_path / "r"),
    )
    assert result.returncode == 0, result.stdout + result.stderr
    text = " ".join(result.stdout.split())
    assert "anyone who reaches this port can join as a worker" in text and "choreograph certs init" in text, text


def test_a_listener_with_the_workers_key_is_refused_by_workers(tmp_path):
    """A stolen worker key cannot pose as a coordinator: its certificate names no host and is for
    client use only, so a worker connecting to such a listener refuses it."""
    folder = tmp_path / "certs"
    assert run_cli("certs", "init", str(folder), "--hosts", "127.0.0.1").returncode == 0
    endpoint = free_loopback_endpoint().replace("tcp/", "tls/")
    impostor = _config(folder / "worker.json5")
    tls = impostor["transport"]["link"]["tls"]
    for name in ("certificate", "private_key"):
        tls[f"listen_{name}_base64"] = tls[f"connect_{name}_base64"]
    (tmp_path / "impostor.json5").write_text(json.dumps(impostor))
    genuine = _config(folder / "coordinator.json5")
    (tmp_path / "genuine.json5").write_text(json.dumps(genuine))
    assert base64.b64decode(tls["listen_certificate_base64"]) == (folder / "worker.pem").read_bytes()

    for listener, refused in (("impostor.json5", True), ("genuine.json5", False)):
        server = zenoh.open(keys.config("peer", listen=[endpoint], base=tmp_path / listener))
        try:
            client_conf = keys.config("client", connect=[endpoint], base=folder / "worker.json5")
            client_conf.insert_json5("connect/timeout_ms", "2000")
            try:
                zenoh.open(client_conf).close()
                connected = True
            except zenoh.ZError:
                connected = False
        finally:
            server.close()
        assert connected is not refused, listener
