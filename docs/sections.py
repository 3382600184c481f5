"""Generated documents made of sections, each remade on its own: a section sits between
`<!-- section: KEY -->` and `<!-- /section -->`, and a run of a document's script replaces the
sections its inputs make and keeps the others, so one comparison is remade without rerunning the
rest (docs/results.py)."""

from __future__ import annotations

import re

_SECTION = re.compile(r"<!-- section: (\S+) -->\n(.*?)<!-- /section -->\n", re.S)


def read(text: str) -> dict[str, str]:
    """The document's sections by key, in the order they appear."""
    return dict(_SECTION.findall(text))


def merged(header: str, old: str, made: dict[str, str]) -> str:
    """`old` (a document's text, "" for none) with the sections in `made` replaced, or added at the
    end, under `header`."""
    sections = read(old) | made
    return header + "".join(f"<!-- section: {key} -->\n{text}<!-- /section -->\n" for key, text in sections.items())
