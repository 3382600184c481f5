"""Sweep files: schema, overrides, validation with precise messages, expansion into trials.

Trials are grid x zip x seeds, or, with `search`, the configurations a sampler draws while the run
goes (x seeds). Every trial's config is validated in full (including the algorithm's own params)
before anything runs (a search's: each distribution's ends, a point inside and every choice), and
every problem is reported with the file, the key path, the line it came from (or the -o flag that
set it), what was expected and, for a misspelled key, the likely intended name.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import itertools
import re
import types
import typing
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    NonNegativeInt,
    PositiveInt,
    Tag,
    ValidationError,
    field_validator,
    model_validator,
)

import algorithms
from orchestrator import imitation
from orchestrator.errors import UserError
from orchestrator.imitation import ImitateConfig
from orchestrator.schedule import Pbt, ScheduleSpec
from orchestrator.search import Choice, LogUniform, SearchSpec, Uniform
from workers.contract.motion import TRACKING_METRICS, ImitateSpec
from workers.contract.policies import TRACKING_ONLY, LinearPolicy, PolicySpec
from workers.contract.tasks import TaskSpec
from workers.simulation.tasks import task_ids

KeyPath = tuple[str | int, ...]


class Budget(BaseModel):
    """A trial stops at the first of these it reaches (checked after each iteration)."""

    model_config = ConfigDict(extra="forbid")
    episodes: PositiveInt | None = None
    env_steps: PositiveInt | None = None
    iterations: PositiveInt | None = None

    @model_validator(mode="after")
    def _at_least_one(self) -> Budget:
        if self.episodes is None and self.env_steps is None and self.iterations is None:
            raise ValueError("set at least one of episodes, env_steps, iterations")
        return self


class CheckpointSpec(BaseModel):
    """How often each trial's state is saved, and how many saves are kept (older ones are the
    fallback when the newest turns out damaged)."""

    model_config = ConfigDict(extra="forbid")
    every: PositiveInt = Field(10, description="iterations between checkpoints")
    keep: int = Field(3, ge=2, description="checkpoints kept per trial")


class DashboardSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    motion_every: NonNegativeInt = Field(
        25, description="record the motion of each trial's best policy every N iterations (0: never)"
    )


class VerifySpec(BaseModel):
    """Spot checks: this share of jobs also runs on a second worker, whose results must equal the
    first's bit for bit (orchestrator/scheduler.py)."""

    model_config = ConfigDict(extra="forbid")
    fraction: float = Field(0.0, ge=0, le=1, description="share of jobs run twice and compared (0: none)")


class SweepSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    zip: dict[str, list[Any]] = Field(default_factory=dict)

    @field_validator("grid", "zip")
    @classmethod
    def _non_empty(cls, axes: dict[str, list[Any]]) -> dict[str, list[Any]]:
        for key, values in axes.items():
            if not _DOTTED.match(key):
                raise ValueError(f"{key!r} is not a dotted key path such as params.sigma0")
            if key.split(".")[0] in ("sweep", "seeds", "name", "checkpoint", "dashboard"):
                raise ValueError(f"{key!r} cannot be swept")
            if not values:
                raise ValueError(f"{key!r} needs at least one value")
        return axes

    @field_validator("zip")
    @classmethod
    def _equal_lengths(cls, axes: dict[str, list[Any]]) -> dict[str, list[Any]]:
        lengths = {key: len(values) for key, values in axes.items()}
        if len(set(lengths.values())) > 1:
            listed = ", ".join(f"{key} has {n}" for key, n in lengths.items())
            raise ValueError(f"zip lists must have equal lengths: {listed}")
        return axes


# A task is a gymnasium env id or a tracking task (a mapping with `imitate`).
TaskConfig = Annotated[
    Annotated[str, Tag("id")] | Annotated[ImitateConfig, Tag("imitate")],
    Discriminator(lambda value: "id" if isinstance(value, str) else "imitate"),
]


class TrialConfig(BaseModel):
    """What one trial runs: everything in a sweep file but the seeds list and the sweep."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,79}$")
    algorithm: str
    task: TaskConfig
    policy: PolicySpec = Field(default_factory=LinearPolicy)
    budget: Budget
    params: dict[str, Any] = Field(default_factory=dict)

    @field_validator("algorithm")
    @classmethod
    def _known_algorithm(cls, name: str) -> str:
        return _one_of(name, list(algorithms.names()), "algorithm")

    @field_validator("task")
    @classmethod
    def _known_task(cls, task: str | ImitateConfig) -> str | ImitateConfig:
        if isinstance(task, ImitateConfig):
            return task
        return _one_of(task, list(task_ids()), "gymnasium MuJoCo v5 env id")

    def params_model(self) -> type[BaseModel]:
        return algorithms.get(self.algorithm).params

    def algorithm_params(self) -> BaseModel:
        return self.params_model().model_validate(self.params)


# Keys of a sweep file that shape the run rather than any one trial.
RUN_KEYS = ("seeds", "sweep", "search", "schedule", "checkpoint", "dashboard", "verify")
# What a search may not vary: what the run's workers are checked for, and what names the params.
NOT_SEARCHED = ("name", "algorithm", "task", *RUN_KEYS)


class SweepFile(TrialConfig):
    seeds: list[NonNegativeInt] = Field(min_length=1)
    sweep: SweepSpec = Field(default_factory=SweepSpec)
    search: SearchSpec | None = None
    schedule: ScheduleSpec | None = None
    checkpoint: CheckpointSpec = Field(default_factory=CheckpointSpec)
    dashboard: DashboardSpec = Field(default_factory=DashboardSpec)
    verify: VerifySpec = Field(default_factory=VerifySpec)

    @field_validator("seeds")
    @classmethod
    def _unique(cls, seeds: list[int]) -> list[int]:
        if len(set(seeds)) != len(seeds):
            raise ValueError("seeds must be distinct")
        return seeds


@dataclass(frozen=True)
class TrialSpec:
    id: str  # stable: c<config index>-s<seed>, so added seeds never renumber existing trials
    configuration: int  # the config index
    label: str  # the swept values, e.g. "params.sigma0=0.1"
    varied: dict[str, Any]
    seed: int
    config: TrialConfig
    params: BaseModel  # the algorithm's validated params
    task: TaskSpec  # config.task as jobs carry it
    policy: PolicySpec  # config.policy as jobs carry it


@dataclass(frozen=True)
class Sweep:
    source: str
    resolved: dict[str, Any]  # the sweep file with overrides applied
    name: str
    trials: list[TrialSpec]  # a search's are drawn while it runs: none here
    tasks: list[TaskSpec]  # what the run's workers must have
    seeds: list[int]
    search: SearchSpec | None
    schedule: ScheduleSpec | None
    checkpoint: CheckpointSpec
    dashboard: DashboardSpec
    verify: VerifySpec
    configure: Callable[[int, dict[str, Any]], list[TrialSpec]]  # a drawn configuration's trials


_DOTTED = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def _one_of(value: str, choices: list[str], what: str) -> str:
    if value not in choices:
        hint = difflib.get_close_matches(value, choices, n=1)
        guess = f"; did you mean {hint[0]!r}?" if hint else ""
        raise ValueError(f"unknown {what} {value!r}; expected one of: {', '.join(choices)}{guess}")
    return value


def parse_override(text: str) -> tuple[str, Any]:
    """`KEY=VALUE` with KEY a dotted path and VALUE a YAML scalar or flow collection."""
    key, sep, raw = text.partition("=")
    if not sep or not _DOTTED.match(key):
        raise UserError(f"-o {text}: expected KEY=VALUE with a dotted key, e.g. -o params.popsize=32")
    try:
        return key, yaml.safe_load(raw) if raw else ""
    except yaml.YAMLError as exc:
        raise UserError(f"-o {text}: the value is not valid YAML: {exc}") from None


def load(path: str | Path, overrides: Sequence[str] = ()) -> Sweep:
    """Read, override, validate and expand a sweep file; raises UserError on any problem."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise UserError(f"{path}: cannot read the sweep file: {exc.strerror}") from None
    raw, lines = _load_yaml(text, path)
    origins: dict[KeyPath, tuple[str, int | None]] = {}
    for item in overrides:
        key, value = parse_override(item)
        _set_dotted(raw, key, value, path, f"-o {item}")
        origins[tuple(key.split("."))] = (f"-o {item}", None)
    _anchor(raw, path.parent)
    report = _Report(path, lines)
    try:
        base = SweepFile.model_validate(raw)
    except ValidationError as exc:
        raise UserError("\n".join(report.lines_of(exc, (), origins))) from None
    for kind, axes in (("grid", base.sweep.grid), ("zip", base.sweep.zip)):
        for key in axes:
            origins[tuple(key.split("."))] = (f"sweep.{kind}.{key}", lines.get(("sweep", kind, key)))
    for key in base.search.space if base.search else ():
        origins[tuple(key.split("."))] = (f"search.space.{key}", lines.get(("search", "space", key)))

    def configure(index: int, varied: dict[str, Any]) -> tuple[list[TrialSpec], list[str]]:
        return _configuration(raw, index, varied, base.seeds, path, report, origins)

    _check_run_keys(base, report)
    trials, tasks, problems = [], [], []
    if base.search is None:
        for index, varied in enumerate(_combinations(base.sweep)):
            specs, found = configure(index, varied)
            trials += specs
            problems += found
        tasks = [spec.task for spec in trials]
    else:
        for varied in _search_points(base.search):
            specs, found = configure(0, varied)
            tasks = tasks or [spec.task for spec in specs[:1]]  # a search cannot vary the task
            problems += found
    if problems:
        raise UserError("\n".join(dict.fromkeys(problems)))

    def configure_drawn(index: int, varied: dict[str, Any]) -> list[TrialSpec]:
        specs, found = configure(index, varied)
        if found:
            raise UserError("\n".join(dict.fromkeys(found)))
        return specs

    return Sweep(
        str(path),
        raw,
        base.name,
        trials,
        tasks,
        base.seeds,
        base.search,
        base.schedule,
        base.checkpoint,
        base.dashboard,
        base.verify,
        configure_drawn,
    )


def _configuration(
    raw: dict,
    index: int,
    varied: dict[str, Any],
    seeds: list[int],
    path: Path,
    report: _Report,
    origins: dict[KeyPath, tuple[str, int | None]],
) -> tuple[list[TrialSpec], list[str]]:
    """The trials of one configuration (the sweep file with `varied` set), or what is wrong with it."""
    trial_raw = {key: value for key, value in copy.deepcopy(raw).items() if key not in RUN_KEYS}
    for key, value in varied.items():
        _set_dotted(trial_raw, key, value, path, f"{origins.get(tuple(key.split('.')), (key,))[0]}")
    try:
        config = TrialConfig.model_validate(trial_raw)
    except ValidationError as exc:
        return [], report.lines_of(exc, (), origins)
    try:
        params = config.algorithm_params()
    except ValidationError as exc:
        return [], report.lines_of(exc, ("params",), origins, config.params_model())
    try:
        task = imitation.resolve(config.task)
    except UserError as exc:
        return [], [f"{report._where(('task',), origins)}: {exc}"]
    try:
        policy = _policy(config, task)
    except UserError as exc:
        return [], [f"{report._where(('policy',), origins)}: {exc}"]
    label = " ".join(f"{key}={_label(value)}" for key, value in varied.items())
    return [
        TrialSpec(f"c{index}-s{seed}", index, label, varied, seed, config, params, task, policy) for seed in seeds
    ], []


def _search_points(search: SearchSpec | None) -> Iterator[dict[str, Any]]:
    """Configurations that together try every end of every range, a point inside it and every
    choice: what validating a search's space before it runs checks."""
    assert search is not None
    inside = {
        key: (dist.range[0] + 0.377 * (dist.range[1] - dist.range[0]))
        for key, dist in search.space.items()
        if isinstance(dist, (Uniform, LogUniform))
    }
    values = {
        key: dist.choice if isinstance(dist, Choice) else [*dist.range, *([inside[key]] if key in inside else [])]
        for key, dist in search.space.items()
    }
    for i in range(max(len(v) for v in values.values())):
        yield {key: v[min(i, len(v) - 1)] for key, v in values.items()}


def _check_run_keys(base: SweepFile, report: _Report) -> None:
    """What a search and a schedule name: keys a search may vary, metrics the algorithm reports,
    milestones inside the budget."""
    problems = []
    metrics = metric_names(base.algorithm, isinstance(base.task, ImitateConfig))
    if base.search is not None:
        if base.sweep.grid or base.sweep.zip:
            problems.append(
                f"{report._where(('search',), {})}: search: a search draws its configurations; "
                "it takes no sweep.grid or sweep.zip (sweep those with separate runs)"
            )
        for key in base.search.space:
            if not _DOTTED.match(key) or key.split(".")[0] in NOT_SEARCHED:
                problems.append(
                    f"{report._where(('search', 'space', key), {})}: search.space.{key}: "
                    + (
                        f"{key.split('.')[0]} cannot be searched"
                        if _DOTTED.match(key)
                        else "expected a dotted key path such as params.sigma0"
                    )
                )
        metric = base.search.objective.metric
        if metric not in metrics:
            problems.append(
                f"{report._where(('search', 'objective', 'metric'), {})}: search.objective.metric: "
                f"{base.algorithm} reports no {metric!r}; expected one of: {', '.join(metrics)}"
            )
    if base.schedule is not None:
        if base.schedule.metric not in metrics:
            problems.append(
                f"{report._where(('schedule', 'metric'), {})}: schedule.metric: {base.algorithm} reports no "
                f"{base.schedule.metric!r}; expected one of: {', '.join(metrics)}"
            )
        if isinstance(base.schedule, Pbt):
            problems += _check_pbt(base, base.schedule, report)
        else:
            counter, values = base.schedule.counter, base.schedule.counter_values
            limit = getattr(base.budget, counter)
            if limit is not None and values[-1] >= limit:
                problems.append(
                    f"{report._where(('schedule', 'milestones', counter), {})}: schedule.milestones.{counter}: "
                    f"milestones must come before the budget's {counter}: {limit}, got {values}"
                )
    if problems:
        raise UserError("\n".join(problems))


def _check_pbt(base: SweepFile, pbt: Pbt, report: _Report) -> list[str]:
    problems = []
    if base.search is not None:
        problems.append(
            f"{report._where(('schedule', 'type'), {})}: schedule.type: pbt evolves the sweep's own trials; "
            "give its population as sweep.grid and seeds, not as a search"
        )
    taken = algorithms.get(base.algorithm).perturbable
    for key in pbt.perturb:
        if key.removeprefix("params.") not in taken:
            can = f"only {', '.join(f'params.{k}' for k in taken)}" if taken else "none of its params"
            problems.append(
                f"{report._where(('schedule', 'perturb', key), {})}: schedule.perturb.{key}: {base.algorithm} "
                f"can change {can} while a trial runs"
            )
    return problems


def metric_names(algorithm: str, tracking: bool) -> list[str]:
    """The metrics of a trial's rows that a search or a schedule may judge by (not timings: they
    differ between runs), with the tracking ones on a tracking task."""
    fields = [f.name for f in dataclasses.fields(algorithms.get(algorithm).metrics) if not f.metadata.get("timing")]
    own = [name for name in fields if name not in ("episodes", "env_steps", "tracking")]
    return ["iteration", "episodes", "env_steps", *own, *(TRACKING_METRICS if tracking else ())]


def _policy(config: TrialConfig, task: TaskSpec) -> PolicySpec:
    """The trial's policy as jobs carry it, after checking that its algorithm and task take it."""
    kind, taken = config.policy.type, algorithms.get(config.algorithm).policies
    if kind not in taken:
        raise UserError(f"policy.type: {config.algorithm} takes {', '.join(taken)} policies, not {kind}")
    if kind in TRACKING_ONLY and not isinstance(task, ImitateSpec):
        raise UserError(f"policy.type: a {kind} policy needs a tracking task (task: {{imitate: ...}})")
    return imitation.resolve_policy(config.policy, task)


def _anchor(raw: dict, base: Path) -> None:
    """Relative paths in the task and the policy (and in swept ones) made absolute against the sweep
    file's folder, so the run directory's copy of the sweep names the same files."""
    if "task" in raw:
        raw["task"] = imitation.anchor_paths(raw["task"], base)
    if "policy" in raw:
        raw["policy"] = imitation.anchor_policy(raw["policy"], base)
    sweep = raw.get("sweep")
    for axes in (sweep.get("grid"), sweep.get("zip")) if isinstance(sweep, dict) else ():
        if not isinstance(axes, dict):
            continue
        for key, values in axes.items():
            head, *inside = key.split(".")
            anchor = {"task": imitation.anchor_paths, "policy": imitation.anchor_policy}.get(head)
            if anchor is not None and isinstance(values, list):
                axes[key] = [_anchored(anchor, inside, value, base) for value in values]


def _anchored(anchor: Callable[[Any, Path], Any], inside: list[str], value: Any, base: Path) -> Any:
    """A swept value of task.<inside> (or policy.<inside>), anchored as part of a whole one."""
    whole = value
    for name in reversed(inside):
        whole = {name: whole}
    whole = anchor(whole, base)
    for name in inside:
        whole = whole[name]
    return whole


def _label(value: Any) -> str:
    """A swept or drawn value as a configuration's label shows it (a sampled float: 4 digits)."""
    return f"{value:.4g}" if isinstance(value, float) else _short(value)


def _short(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True, width=1000).strip().removesuffix("...").strip()


def _combinations(spec: SweepSpec) -> list[dict[str, Any]]:
    grid = [dict(zip(spec.grid, values)) for values in itertools.product(*spec.grid.values())]
    n_zip = len(next(iter(spec.zip.values()))) if spec.zip else 1
    zipped = [{key: values[i] for key, values in spec.zip.items()} for i in range(n_zip)]
    return [{**g, **z} for g in grid for z in zipped]


def _set_dotted(raw: dict, key: str, value: Any, path: Path, origin: str) -> None:
    node = raw
    *parents, leaf = key.split(".")
    for part in parents:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise UserError(f"{path}: {origin}: {'.'.join(parents)} is not a mapping, cannot set {key}")
        node = child
    node[leaf] = value


def _load_yaml(text: str, path: Path) -> tuple[dict, dict[KeyPath, int]]:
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
class _Report:
    path: Path
    lines: dict[KeyPath, int]

    def lines_of(
        self,
        exc: ValidationError,
        prefix: KeyPath,
        origins: dict[KeyPath, tuple[str, int | None]],
        params: type[BaseModel] | None = None,
    ) -> list[str]:
        """One line per problem: where it came from, the key path, what was expected (`params`: the
        trial's algorithm's params model, whose keys a misspelled params key is offered)."""
        out = []
        for err in exc.errors():
            loc = (*prefix, *_clean_loc(err["loc"]))
            key = ".".join(map(str, loc)) or "(top level)"
            out.append(f"{self._where(loc, origins)}: {key}: {self._explain(err, loc, params)}")
        return out

    def _where(self, loc: KeyPath, origins: dict[KeyPath, tuple[str, int | None]]) -> str:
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
        return f"{msg} (got {_short(err.get('input'))})"


_UNION_TAGS = {
    "policy": {"linear", "mlp", "open_loop", "feedback"},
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
