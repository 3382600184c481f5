"""Where a sweep file's problem is, said for people: the line of every key path in the YAML, and one
line per validation error naming the file, the line (or the -o flag or swept key that set the
value), the key path, what was expected and, for a misspelled key, the likely intended name."""

from __future__ import annotations

import difflib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from orchestrator.errors import UserError
from orchestrator.sweep_schema import KeyPath, SweepFile
from workers.contract.policies import TYPES

Origins = dict[KeyPath, tuple[str, int | None]]  # key path -> (what set it, its line)


def short(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True, width=1000).strip().removesuffix("...").strip()


def load_yaml(text: str, path: Path) -> tuple[dict, dict[KeyPath, int]]:
    """The document as plain data, and the line of every key path in it."""
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            raise UserError(f"{path}: the sweep file is empty")
        lines: dict[KeyPath, int] = {}
        _walk(node, (), lines)
        data = loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f":{mark.line + 1}" if mark else ""
        raise UserError(f"{path}{where}: not valid YAML: {getattr(exc, 'problem', None) or exc}") from None
    finally:
        loader.dispose()
    if not isinstance(data, dict):
        raise UserError(f"{path}: a sweep file must be a mapping of keys (name, algorithm, task, ...)")
    return data, lines


def _walk(node: yaml.Node, at: KeyPath, lines: dict[KeyPath, int]) -> None:
    lines[at] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        for key, value in node.value:
            child = (*at, key.value if isinstance(key, yaml.ScalarNode) else str(key))
            _walk(value, child, lines)
            lines[child] = key.start_mark.line + 1
    elif isinstance(node, yaml.SequenceNode):
        for i, value in enumerate(node.value):
            _walk(value, (*at, i), lines)


@dataclass
class Report:
    path: Path
    lines: dict[KeyPath, int]

    def lines_of(
        self,
        exc: ValidationError,
        prefix: KeyPath,
        origins: Origins,
        params: type[BaseModel] | None = None,
    ) -> list[str]:
        """One line per problem: where it came from, the key path, what was expected (`params`: the
        trial's algorithm's params model, whose keys a misspelled params key is offered)."""
        out = []
        for err in exc.errors():
            loc = (*prefix, *_clean_loc(err["loc"]))
            key = ".".join(map(str, loc)) or "(top level)"
            out.append(f"{self.where(loc, origins)}: {key}: {self._explain(err, loc, params)}")
        return out

    def where(self, loc: KeyPath, origins: Origins) -> str:
        for n in range(len(loc), 0, -1):
            if loc[:n] in origins:
                what, line = origins[loc[:n]]
                return f"{self.path}{f':{line}' if line else ''} ({what})"
        for n in range(len(loc), -1, -1):
            if loc[:n] in self.lines:
                return f"{self.path}:{self.lines[loc[:n]]}"
        return str(self.path)

    def _explain(self, err: Any, loc: KeyPath, params: type[BaseModel] | None) -> str:
        if err["type"] == "extra_forbidden":
            allowed = _allowed_keys(loc[:-1], params)
            hint = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
            guess = f"; did you mean {hint[0]!r}?" if hint else ""
            return f"unknown key; expected one of: {', '.join(allowed)}{guess}"
        if err["type"] == "missing":
            return "required key is missing"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] in ("value_error", "assertion_error"):
            return msg
        return f"{msg} (got {short(err.get('input'))})"


_UNION_TAGS = {
    "policy": set(TYPES),
    "task": {"id", "imitate"},
    "character": {"humanoid", "file"},
    "schedule": {"successive_halving", "hyperband", "pbt"},
}


_DISTRIBUTION_TAGS = ("uniform", "log_uniform", "int_uniform", "choice")


def _clean_loc(loc: tuple) -> KeyPath:
    """Drop the union tags pydantic puts in the path of an error (policy.mlp.hidden,
    search.space.KEY.uniform.uniform)."""
    return tuple(
        p
        for i, p in enumerate(loc)
        if not (i and p in _UNION_TAGS.get(str(loc[i - 1]), ()))
        and not (p in _DISTRIBUTION_TAGS and i + 1 < len(loc) and loc[i + 1] == p)
    )


def _allowed_keys(parent: KeyPath, params: type[BaseModel] | None) -> list[str]:
    """Keys a mapping at `parent` accepts, for suggestions."""
    models: list[type[BaseModel]] = [SweepFile]
    if parent[:1] == ("params",) and params is not None:
        models, parent = [params], parent[1:]
    for part in parent:
        models = [
            m for model in models if part in model.model_fields for m in _models_in(model.model_fields[part].annotation)
        ]
    return sorted({name for model in models for name in model.model_fields})


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) in (typing.Union, types.UnionType, typing.Annotated) or args:
        return [m for arg in args for m in _models_in(arg)]
    return []
