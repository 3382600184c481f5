"""Generated documents made of sections, each remade on its own: a section sits between
`<!-- section: KEY -->` and `<!-- /section -->`, and a run of a document's script replaces the
sections its inputs make and keeps the others, so one comparison is remade without rerunning the
rest (docs/results.py). Within a remade section, `with_kept_rows` keeps the table rows of sweep files
the run does not remake (docs/tracking_results.py)."""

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


def with_kept_rows(old: str, new: str, remade: set[str]) -> str:
    """A section's new text with the rows of its old tables from sweep files not `remade` (a row names
    its sweep file), in their places, the old pictures it lacks, and all their runs in its command:
    one sweep's rows are remade without the others' runs."""
    lines, old_lines = new.split("\n"), old.split("\n")
    for header in [line for line in lines if _table_rows(lines, line)]:
        rows, old_rows = _table_rows(lines, header), _table_rows(old_lines, header) or []
        merged, placed = [], set()
        for row in old_rows:
            sweep = _sweep(row)
            if sweep is None:  # a table not by sweep file (PPO's): the new one stands
                continue
            if sweep not in remade:
                merged.append(row)
            elif sweep not in placed:
                placed.add(sweep)
                merged += [r for r in rows if _sweep(r) == sweep]
        merged += [r for r in rows if _sweep(r) not in placed]
        start = lines.index(header) + 2
        lines[start : start + len(rows)] = merged
    pictures = [i for i, line in enumerate(lines) if line.startswith("![")]
    lacking = [line for line in old_lines if line.startswith("![") and line not in lines]
    if pictures and lacking:
        lines[pictures[-1] + 1 : pictures[-1] + 1] = [part for line in lacking for part in ("", line)]
    commands = [_COMMAND.search(text) for text in (old, new)]
    runs = dict.fromkeys(run for found in commands if found for run in found.group(2).split())
    script = next((found.group(1) for found in commands[::-1] if found), "")
    return _COMMAND.sub(lambda _: f"Made by `python {script} {' '.join(runs)}`.", "\n".join(lines), count=1)


_COMMAND = re.compile(r"Made by `python (\S+\.py) ([^`]*)`\.")
_SWEEP_CELL = re.compile(r"^\| (?:[^|]*\| )?`experiments/([^`]+)\.yaml` \|")


def _table_rows(lines: list[str], header: str) -> list[str] | None:
    """The rows of the table under `header` (a line of `lines`), None when it heads no table."""
    at = lines.index(header) if header in lines else -1
    if at < 0 or not header.startswith("| ") or not lines[at + 1 : at + 2] or not lines[at + 1].startswith("|---"):
        return None
    rows = []
    for line in lines[at + 2 :]:
        if not line.startswith("| "):
            break
        rows.append(line)
    return rows


def _sweep(row: str) -> str | None:
    """The sweep file's name a table row gives in its first or second cell."""
    found = _SWEEP_CELL.match(row)
    return found.group(1) if found else None
