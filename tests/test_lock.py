"""The lock: every distribution choreograph's dev install needs is pinned, and installed as pinned."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, distribution

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from tests.conftest import ROOT


def _pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[canonicalize_name(name)] = version
    return pins


def _needed(root: str, extras: set[str]) -> dict[str, str]:
    """Installed name -> version of everything `root[extras]` requires, transitively."""
    found: dict[str, str] = {}
    todo = [(root, frozenset(extras))]
    seen = set()
    while todo:
        name, wanted = todo.pop()
        if (canonicalize_name(name), wanted) in seen:
            continue
        seen.add((canonicalize_name(name), wanted))
        try:
            dist = distribution(name)
        except PackageNotFoundError:
            continue  # a requirement whose marker does not apply here (another platform's)
        found[canonicalize_name(dist.metadata["Name"])] = dist.version
        for text in dist.requires or []:
            req = Requirement(text)
            if req.marker is None or any(req.marker.evaluate({"extra": e}) for e in wanted or {""}):
                todo.append((req.name, frozenset(req.extras)))
    return found


def test_every_needed_distribution_is_pinned_and_installed_as_pinned():
    pins = _pins()
    needed = _needed("choreograph", {"dev"})
    needed.pop("choreograph")
    assert {"torch", "torchrl", "tensordict", "mujoco", "gymnasium", "cma", "eclipse-zenoh"} <= set(needed)
    unpinned = sorted(set(needed) - set(pins))
    assert not unpinned, f"not in constraints.txt (run make lock): {unpinned}"
    differ = {name: (version, pins[name]) for name, version in needed.items() if version != pins[name]}
    assert not differ, f"installed (left) differs from constraints.txt (right): {differ}"
