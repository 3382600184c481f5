"""The floor plan, read from the source: which room imports which, and how large a module or a
function may grow (docs/architecture.md draws it)."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.conftest import ROOT

PACKAGES = ("orchestrator", "workers", "algorithms")
MAX_FILE_LINES = 500
MAX_FUNCTION_LINES = 80


def room(module: str) -> str:
    """The room a module of ours is in."""
    for prefix, name in (
        ("workers.contract", "contract"),
        ("workers.simulation", "simulation"),
        ("workers", "worker process"),
        ("algorithms.common", "algorithms' common"),
        ("algorithms", "algorithms"),
        ("orchestrator", "orchestrator"),
    ):
        if module == prefix or module.startswith(prefix + "."):
            return name
    raise ValueError(module)


# What each room may import of ours besides itself: only rooms below it.
MAY_IMPORT = {
    "contract": set(),
    "simulation": {"contract"},
    "worker process": {"contract", "simulation"},
    "algorithms' common": {"contract"},
    "algorithms": {"contract", "algorithms' common"},
    "orchestrator": {"contract", "simulation", "algorithms", "algorithms' common"},
}


def modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imports_of(module: str, path: Path) -> set[str]:
    """Modules of ours that `module` imports anywhere in its file (lazy imports too)."""
    found = set()
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + [base]).strip(".")
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names}
    known = modules()
    return {name for name in found if name in known and name != module}


def test_each_room_imports_only_the_rooms_below_it():
    wrong = []
    for module, path in modules().items():
        for imported in imports_of(module, path):
            if room(imported) != room(module) and room(imported) not in MAY_IMPORT[room(module)]:
                wrong.append(f"{module} ({room(module)}) imports {imported} ({room(imported)})")
    assert not wrong, "\n".join(wrong)


def test_no_module_imports_itself_round_a_circle():
    graph = {module: imports_of(module, path) for module, path in modules().items()}
    # A package's __init__ importing its own modules is how registries find them, not a circle.
    graph = {m: {i for i in d if not m.startswith(i + ".") and not i.startswith(m + ".")} for m, d in graph.items()}
    done: set[str] = set()

    def visit(module: str, trail: list[str]) -> None:
        if module in trail:
            raise AssertionError("import circle: " + " -> ".join(trail[trail.index(module) :] + [module]))
        if module in done:
            return
        for imported in sorted(graph[module]):
            visit(imported, [*trail, module])
        done.add(module)

    for module in sorted(graph):
        visit(module, [])


def test_no_product_file_or_function_is_too_long_to_read():
    long = []
    for path in modules().values():
        text = path.read_text()
        if len(text.splitlines()) > MAX_FILE_LINES:
            long.append(f"{path.relative_to(ROOT)}: {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = (node.end_lineno or node.lineno) - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {length} lines")
    assert not long, "\n".join(long)


def test_the_reader_finds_a_module_s_imports():
    """The rules above are only as good as the reader: it finds a module's imports of ours."""
    assert room("workers.contract.kinds") == "contract" and room("workers.simulation.tasks") == "simulation"
    found = imports_of("workers.simulation.tasks", modules()["workers.simulation.tasks"])
    assert "workers.contract.motion" in found and "workers.simulation.lean" in found
