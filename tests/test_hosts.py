"""Runs across hosts: the coordinator, a router and two worker hosts each in a network namespace of
their own, joined by veth links to the router (no loopback between them), with the certificates
and configs of `choreograph certs init` (mutual TLS, access control)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from tests.conftest import ROOT, read_metrics, read_summary, run_cli
from tests.test_resume import metrics_rows


def _why_no_namespaces() -> str | None:
    if os.geteuid() != 0:
        return "creating network namespaces needs root (CI runs as root)"
    if shutil.which("ip") is None:
        return "creating network namespaces needs iproute2's `ip`"
    probe = f"cgprobe{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"`ip netns add` failed here: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], check=True)
    return None


WHY = _why_no_namespaces()
pytestmark = pytest.mark.skipif(WHY is not None, reason=f"no network namespaces: {WHY}")

# host -> (its address, the router's address on its link)
LINKS = {"c": ("10.51.1.1", "10.51.1.2"), "w1": ("10.51.2.2", "10.51.2.1"), "w2": ("10.51.3.2", "10.51.3.1")}
PORT = 7447
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200"}


class Hosts:
    """Four namespaces: `c` (the coordinator), `r` (the router) and `w1`, `w2` (worker hosts),
    each host with one veth link to `r`."""

    def __init__(self) -> None:
        self.prefix = f"cg{os.getpid() % 10000}"
        self.procs: list[subprocess.Popen] = []
        for host in ("r", *LINKS):
            self._ip("netns", "add", self.ns(host))
            self._ip("-n", self.ns(host), "link", "set", "lo", "up")
        for host, (address, router_address) in LINKS.items():
            here, there = self.device(host), f"{self.prefix}r{host}"
            self._ip("link", "add", here, "type", "veth", "peer", "name", there)
            for ns, dev, addr in ((self.ns(host), here, address), (self.ns("r"), there, router_address)):
                self._ip("link", "set", dev, "netns", ns)
                self._ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
                self._ip("-n", ns, "link", "set", dev, "up")

    def ns(self, host: str) -> str:
        return f"{self.prefix}-{host}"

    def device(self, host: str) -> str:
        return f"{self.prefix}{host}"

    @staticmethod
    def _ip(*args: str) -> None:
        subprocess.run(["ip", *args], check=True, capture_output=True)

    def router_endpoint(self, host: str, scheme: str = "tls") -> str:
        return f"{scheme}/{LINKS[host][1]}:{PORT}"

    def start(self, host: str, *argv: str, stdin: int = subprocess.DEVNULL) -> Lines:
        proc = subprocess.Popen(
            ["ip", "netns", "exec", self.ns(host), *argv],
            env=ENV,
            cwd=ROOT,
            stdin=stdin,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.procs.append(proc)
        return Lines(proc)

    def cli(self, host: str, *args: str) -> Lines:
        return self.start(host, sys.executable, "-m", "orchestrator.cli", *args)

    def python(self, host: str, code: str, *args: str, stdin: int = subprocess.DEVNULL) -> Lines:
        return self.start(host, sys.executable, "-c", code, *args, stdin=stdin)

    def link(self, host: str, up: bool) -> None:
        self._ip("-n", self.ns(host), "link", "set", self.device(host), "up" if up else "down")

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        for host in ("r", *LINKS):
            subprocess.run(["ip", "netns", "del", self.ns(host)], capture_output=True)


class Lines:
    """A process's output, read on a thread so that a test can wait for what it says."""

    def __init__(self, proc: subprocess.Popen):
        self.proc, self.lines = proc, []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)

    @property
    def text(self) -> str:
        return "".join(self.lines)

    def count(self, needle: str) -> int:
        return sum(needle in line for line in self.lines)

    def wait_for(self, needle: str, times: int = 1, timeout_s: float = 60) -> None:
        deadline = time.monotonic() + timeout_s
        while self.count(needle) < times:
            if self.proc.poll() is not None:
                time.sleep(0.2)  # the last lines
                if self.count(needle) >= times:
                    return
                raise AssertionError(f"ended before saying {needle!r} {times} times:\n{self.text}")
            if time.monotonic() > deadline:
                raise AssertionError(f"did not say {needle!r} {times} times in {timeout_s} s:\n{self.text}")
            time.sleep(0.05)

    def finish(self, timeout_s: float = 180) -> int:
        self.proc.wait(timeout=timeout_s)
        time.sleep(0.2)
        return self.proc.returncode


@pytest.fixture(scope="module")
def hosts():
    made = Hosts()
    try:
        yield made
    finally:
        made.close()


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("certs") / "lab"
    routers = ",".join(router for _, router in LINKS.values())
    made = run_cli(
        "certs", "init", str(folder), "--hosts", routers, "--namespace", "choreograph", "--namespace", "other"
    )
    assert made.returncode == 0, made.stdout + made.stderr
    return folder


@pytest.fixture(scope="module")
def router(hosts, certs) -> Lines:
    router = hosts.cli("r", "router", "--listen", f"tls/0.0.0.0:{PORT}", "--zenoh-config", str(certs / "router.json5"))
    router.wait_for("listening on")
    return router


FORGER = """
import sys, time
from pathlib import Path
import zenoh
from workers.contract import keys, wire
from workers.simulation.handlers import JobRunner

# A holder of the workers' certificate that answers every job of the run with altered returns.
session = zenoh.open(keys.config("client", connect=[sys.argv[1]], base=Path(sys.argv[2])))
runner, forged = JobRunner("forger"), 0

def forge(query):
    global forged
    job = wire.decode(query.payload.to_bytes(), wire.Job)
    reply = runner.run(job)
    results = tuple(r.model_copy(update={"returns": r.returns + 100.0}) for r in reply.results)
    query.reply(query.key_expr, wire.encode(reply.model_copy(update={"results": results})))
    forged += 1
    print("forged", forged, flush=True)

queryable = session.declare_queryable("choreograph/worker/*/job", forge)
print("forging", flush=True)
while True:
    time.sleep(1)
"""


def test_a_run_through_meshed_routers_loses_and_regains_its_worker_hosts_with_the_numbers_of_one_host(
    hosts, certs, router, tmp_path
):
    sweep = {
        "name": "routed",
        "algorithm": "cma_es",
        "task": "Swimmer-v5",
        "policy": {"type": "linear"},
        "seeds": [0],
        "budget": {"iterations": 20},
        "params": {"popsize": 6, "sigma0": 0.5},
    }
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(sweep))
    reference = run_cli("run", str(path), "--in-process", "--run-dir", str(tmp_path / "reference"))
    assert reference.returncode == 0, reference.stdout + reference.stderr

    run_dir = tmp_path / "routed"
    coordinator = hosts.cli(
        "c",
        "run",
        str(path),
        "--connect",
        hosts.router_endpoint("c"),
        "--zenoh-config",
        str(certs / "choreograph" / "coordinator.json5"),
        "--workers",
        "0",
        "--run-dir",
        str(run_dir),
    )
    worker_config = str(certs / "choreograph" / "worker.json5")
    # Worker host 2 has a router of its own, meshed with the first: its worker reaches the
    # coordinator through both.
    local_router = f"tls/127.0.0.1:{PORT + 1}"
    meshed = hosts.cli(
        "w2", "router", "--listen", local_router, "--connect", hosts.router_endpoint("w2"),
        "--zenoh-config", str(certs / "router.json5"),
    )  # fmt: skip
    meshed.wait_for("meshed with")
    for host, endpoint in (("w1", hosts.router_endpoint("w1")), ("w2", local_router)):
        hosts.cli(host, "worker", "--connect", endpoint, "--zenoh-config", worker_config, "--procs", "1")
    forger = hosts.python("w2", FORGER, hosts.router_endpoint("w2"), worker_config)
    forger.wait_for("forging")
    coordinator.wait_for("joined (2 connected)")

    deadline = time.monotonic() + 60
    while metrics_rows(run_dir) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    hosts.link("w1", up=False)  # w1 is cut off: its lease runs out at the router, its jobs go to w2
    coordinator.wait_for(" left; ")
    before = metrics_rows(run_dir)
    while metrics_rows(run_dir) == before and time.monotonic() < deadline + 60:
        time.sleep(0.05)
    hosts.link("w2", up=False)  # now no worker at all: the run waits
    coordinator.wait_for(" left; ", times=2)
    stalled = metrics_rows(run_dir)
    hosts.link("w1", up=True)
    coordinator.wait_for("joined (1 connected)", times=2)
    hosts.link("w2", up=True)
    coordinator.wait_for("joined (2 connected)", times=2)
    assert coordinator.finish() == 0, coordinator.text
    assert stalled < 20, "the run was over before both hosts were cut off"

    assert forger.count("forged") > 0, forger.text  # it was asked, and answered
    assert "from another sender than its worker" in coordinator.text
    assert read_metrics(run_dir) == read_metrics(tmp_path / "reference")
    assert read_summary(run_dir) == read_summary(tmp_path / "reference")


OBSERVER = """
import json, sys, time
from pathlib import Path
import zenoh
from workers.contract import keys

# A router's identity, trusted in both namespaces: it sees whatever the access rules let through.
session = zenoh.open(keys.config("client", connect=[sys.argv[1]], base=Path(sys.argv[2])))
seen = {"tokens": [], "puts": [], "queries": []}
subscribers = [
    session.liveliness().declare_subscriber(ns + "/worker/*", lambda s: seen["tokens"].append(str(s.key_expr)))
    for ns in ("choreograph", "other")
]
subscribers += [
    session.declare_subscriber(ns + "/**", lambda s: seen["puts"].append(s.payload.to_bytes().decode()))
    for ns in ("choreograph", "other")
]

def answer(query):
    seen["queries"].append(str(query.key_expr))
    query.reply(query.key_expr, b"a policy")

queryable = session.declare_queryable("choreograph/worker/real/job", answer)
print("ready", flush=True)
sys.stdin.readline()  # the stranger has done its worst
session.put("choreograph/worker/real/job", b"a result")  # does the stranger's subscriber hear it?
time.sleep(1)
print("seen", json.dumps(seen), flush=True)
sys.stdin.readline()
"""

STRANGER = """
import json, sys, time
from pathlib import Path
import zenoh
from workers.contract import keys

conf = keys.config("client", connect=[sys.argv[1]], base=Path(sys.argv[2]) if sys.argv[2] != "-" else None)
conf.insert_json5("connect/timeout_ms", "3000")
try:
    session = zenoh.open(conf)
except zenoh.ZError as exc:
    print("refused", json.dumps(str(exc)[:200]), flush=True)
    sys.exit(0)
heard = {"replies": [], "samples": []}
def hear(sample):
    heard["samples"].append(sample.payload.to_bytes().decode())

subscriber = session.declare_subscriber("choreograph/**", hear)
own = f"choreograph/worker/stranger-{session.zid()}"
queryable = session.declare_queryable(own + "/job", lambda q: q.reply(q.key_expr, b"x"))
tokens = [session.liveliness().declare_token(key) for key in (own, "other/worker/stranger")]
session.put("choreograph/worker/real/job", b"a forged result")
session.put("other/anything", b"x")
replies = session.get("choreograph/worker/real/job", timeout=2)
heard["replies"] = [r.ok.payload.to_bytes().decode() for r in replies if r.ok]
print("acted", flush=True)
sys.stdin.readline()  # the observer has put
time.sleep(0.5)
print("heard", json.dumps(heard), flush=True)
"""


def _refused(hosts, config: Path | None, scheme: str = "tls") -> bool:
    stranger = hosts.python("w1", STRANGER, hosts.router_endpoint("w1", scheme), str(config or "-"))
    assert stranger.finish(60) == 0, stranger.text
    return stranger.text.startswith("refused")


def _say(process: Lines) -> None:
    assert process.proc.stdin is not None
    process.proc.stdin.write("go\n")
    process.proc.stdin.flush()


def test_strangers_cannot_connect_and_a_workers_identity_cannot_act_as_a_coordinator(hosts, certs, router, tmp_path):
    other_ca = tmp_path / "other-ca"
    assert run_cli("certs", "init", str(other_ca), "--hosts", LINKS["w1"][1]).returncode == 0
    ca_only = tmp_path / "ca-only.json5"  # trusts the CA, has no certificate of its own
    tls = json.loads((certs / "router.json5").read_text().split("\n", 1)[1])["transport"]["link"]["tls"]
    ca_only.write_text(
        json.dumps({"transport": {"link": {"tls": {"root_ca_certificate_base64": tls["root_ca_certificate_base64"]}}}})
    )
    assert _refused(hosts, ca_only)
    assert _refused(hosts, other_ca / "worker.json5")  # signed by another CA
    assert _refused(hosts, None, "tcp")  # plain TCP to the TLS port

    observer = hosts.python(
        "c", OBSERVER, hosts.router_endpoint("c"), str(certs / "router.json5"), stdin=subprocess.PIPE
    )
    observer.wait_for("ready")
    stranger = hosts.python(
        "w1", STRANGER, hosts.router_endpoint("w1"), str(certs / "choreograph" / "worker.json5"), stdin=subprocess.PIPE
    )
    stranger.wait_for("acted")
    _say(observer)
    observer.wait_for("seen")
    _say(stranger)
    stranger.wait_for("heard")
    _say(observer)
    seen = json.loads(observer.lines[-1].split(" ", 1)[1])
    heard = json.loads(stranger.lines[-1].split(" ", 1)[1])
    # What a worker may do got through: its own token in its own namespace.
    assert [t for t in seen["tokens"] if t.startswith("choreograph/worker/stranger-")], seen
    # Nothing else did: no token in the other namespace, no put, no query (no job submitted)...
    assert not [t for t in seen["tokens"] if t.startswith("other/")], seen
    assert seen["puts"] == ["a result"] and seen["queries"] == [], seen  # its own put only
    # ...and it heard nothing: no reply to its query, not the observer's put.
    assert heard == {"replies": [], "samples": ["a forged result"]}, heard  # its own put only
