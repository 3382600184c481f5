"""README.md's `params` tables, made from the algorithms' params models (names, defaults,
descriptions): `python docs/params_tables.py` rewrites them; tests/test_docs.py checks they match.

Each table sits between `<!-- params: NAME -->` and `<!-- /params -->` in README.md.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

from pydantic import BaseModel

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import algorithms  # noqa: E402

README = ROOT / "README.md"
_SECTION = re.compile(r"(<!-- params: (\w+) -->\n)(.*?)(<!-- /params -->)", re.S)


def _default(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return str(value).lower()
    return repr(value)


def table(model: type[BaseModel]) -> str:
    lines = ["| key | default | meaning |", "|---|---|---|"]
    for name, field in model.model_fields.items():
        if not field.description:
            raise ValueError(f"{model.__name__}.{name} has no description")
        lines.append(f"| `{name}` | {_default(field.default)} | {field.description} |")
    return "\n".join(lines) + "\n"


def render(text: str) -> str:
    """`text` with every params table made anew."""
    return _SECTION.sub(lambda m: m[1] + table(algorithms.get(m[2]).params) + m[4], text)


def sections(text: str) -> list[str]:
    return [m[2] for m in _SECTION.finditer(text)]


if __name__ == "__main__":
    README.write_text(render(README.read_text()))
    print(f"{README}: tables for {', '.join(sections(README.read_text()))}")
