"""Sweep files expanded into trials: overrides, validation in full, configurations.

Trials are grid x zip x seeds, or, with `search`, the configurations a sampler draws while the run
goes (x seeds). Every trial's config is validated in full (including the algorithm's own params)
before anything runs (a search's: each distribution's ends, a point inside and every choice), and
every problem is reported with the file, the key path, the line it came from (or the -o flag that
set it), what was expected and, for a misspelled key, the likely intended name.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

import algorithms
from algorithms.common.interface import Policy
from orchestrator import initial, motion
from orchestrator.errors import UserError
from orchestrator.schedule import Pbt, ScheduleSpec
from orchestrator.search import Choice, LogUniform, SearchSpec, Uniform
from orchestrator.sweep_report import Origins, Report, load_yaml, short
from orchestrator.sweep_schema import (
    DOTTED,
    NOT_SEARCHED,
    RUN_KEYS,
    CheckpointSpec,
    DashboardSpec,
    SweepFile,
    SweepSpec,
    TrialConfig,
    VerifySpec,
)
from workers.contract.motion import TRACKING_METRICS
from workers.contract.policies import TYPES, PolicySpec
from workers.contract.tasks import TaskSpec
from workers.simulation.tasks import task_info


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
    initial: Policy | None = None  # the policy `policy.init` names, where the algorithm starts its own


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


def parse_override(text: str) -> tuple[str, Any]:
    """`KEY=VALUE` with KEY a dotted path and VALUE a YAML scalar or flow collection."""
    key, sep, raw = text.partition("=")
    if not sep or not DOTTED.match(key):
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
    raw, lines = load_yaml(text, path)
    origins: Origins = {}
    for item in overrides:
        key, value = parse_override(item)
        _set_dotted(raw, key, value, path, f"-o {item}")
        origins[tuple(key.split("."))] = (f"-o {item}", None)
    _anchor(raw, path.parent)
    report = Report(path, lines)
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
    report: Report,
    origins: Origins,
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
        task = motion.resolve(config.task)
    except UserError as exc:
        return [], [f"{report.where(('task',), origins)}: {exc}"]
    try:
        policy = _policy(config, task)
        start = initial.read(policy, task)
    except UserError as exc:
        return [], [f"{report.where(('policy',), origins)}: {exc}"]
    label = " ".join(f"{key}={_label(value)}" for key, value in varied.items())
    return [
        TrialSpec(f"c{index}-s{seed}", index, label, varied, seed, config, params, task, policy, start)
        for seed in seeds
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


def _check_run_keys(base: SweepFile, report: Report) -> None:
    """What a search and a schedule name: keys a search may vary, metrics the algorithm reports,
    milestones inside the budget."""
    problems = []
    metrics = metric_names(base.algorithm, isinstance(base.task, motion.ImitateConfig))
    if base.search is not None:
        if base.sweep.grid or base.sweep.zip:
            problems.append(
                f"{report.where(('search',), {})}: search: a search draws its configurations; "
                "it takes no sweep.grid or sweep.zip (sweep those with separate runs)"
            )
        for key in base.search.space:
            if not DOTTED.match(key) or key.split(".")[0] in NOT_SEARCHED:
                problems.append(
                    f"{report.where(('search', 'space', key), {})}: search.space.{key}: "
                    + (
                        f"{key.split('.')[0]} cannot be searched"
                        if DOTTED.match(key)
                        else "expected a dotted key path such as params.sigma0"
                    )
                )
        metric = base.search.objective.metric
        if metric not in metrics:
            problems.append(
                f"{report.where(('search', 'objective', 'metric'), {})}: search.objective.metric: "
                f"{base.algorithm} reports no {metric!r}; expected one of: {', '.join(metrics)}"
            )
    if base.schedule is not None:
        if base.schedule.metric not in metrics:
            problems.append(
                f"{report.where(('schedule', 'metric'), {})}: schedule.metric: {base.algorithm} reports no "
                f"{base.schedule.metric!r}; expected one of: {', '.join(metrics)}"
            )
        if isinstance(base.schedule, Pbt):
            problems += _check_pbt(base, base.schedule, report)
        else:
            counter, values = base.schedule.counter, base.schedule.counter_values
            limit = getattr(base.budget, counter)
            if limit is not None and values[-1] >= limit:
                problems.append(
                    f"{report.where(('schedule', 'milestones', counter), {})}: schedule.milestones.{counter}: "
                    f"milestones must come before the budget's {counter}: {limit}, got {values}"
                )
    if problems:
        raise UserError("\n".join(problems))


def _check_pbt(base: SweepFile, pbt: Pbt, report: Report) -> list[str]:
    problems = []
    if base.search is not None:
        problems.append(
            f"{report.where(('schedule', 'type'), {})}: schedule.type: pbt evolves the sweep's own trials; "
            "give its population as sweep.grid and seeds, not as a search"
        )
    taken = algorithms.get(base.algorithm).perturbable
    for key in pbt.perturb:
        if key.removeprefix("params.") not in taken:
            can = f"only {', '.join(f'params.{k}' for k in taken)}" if taken else "none of its params"
            problems.append(
                f"{report.where(('schedule', 'perturb', key), {})}: schedule.perturb.{key}: {base.algorithm} "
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
    spec = algorithms.get(config.algorithm)
    if spec.tracking_only and not task_info(task).tracked:
        raise UserError(f"task: {config.algorithm} needs a tracking task (task: {{imitate: ...}}), not {task}")
    kind, taken = config.policy.type, spec.policies or tuple(TYPES)
    if kind not in taken:
        raise UserError(f"policy.type: {config.algorithm} takes {', '.join(taken)} policies, not {kind}")
    if TYPES[kind].needs_reference and not task_info(task).tracked:
        raise UserError(f"policy.type: a {kind} policy needs a tracking task (task: {{imitate: ...}})")
    if getattr(config.policy, "init", None) is not None and not spec.starts_from_policy:
        starting = ", ".join(name for name in algorithms.names() if algorithms.get(name).starts_from_policy)
        raise UserError(f"policy.init: {config.algorithm} does not start from a given policy; {starting} does")
    return resolved_policy(config.policy, task)


def resolved_policy(policy: PolicySpec, task: TaskSpec) -> PolicySpec:
    """The policy as jobs carry it: completed from the task's state sizes where its type is laid
    out by them, an a_hat read from its samcon or mpc trial."""
    complete = TYPES[policy.type].complete
    if complete is not None:
        policy = complete(policy, task_info(task).state)
    return motion.resolve_policy(policy, task)


def _anchor(raw: dict, base: Path) -> None:
    """Relative paths in the task and the policy (and in swept ones) made absolute against the sweep
    file's folder, so the run directory's copy of the sweep names the same files."""
    if "task" in raw:
        raw["task"] = motion.anchor_paths(raw["task"], base)
    if "policy" in raw:
        raw["policy"] = motion.anchor_policy(raw["policy"], base)
    sweep = raw.get("sweep")
    for axes in (sweep.get("grid"), sweep.get("zip")) if isinstance(sweep, dict) else ():
        if not isinstance(axes, dict):
            continue
        for key, values in axes.items():
            head, *inside = key.split(".")
            anchor = {"task": motion.anchor_paths, "policy": motion.anchor_policy}.get(head)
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
    return f"{value:.4g}" if isinstance(value, float) else short(value)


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
