"""The dashboard: every run records to Rerun files under RUN_DIR/dashboard/, and can be watched
live in Rerun's native or web viewer.

Two recordings, because a time-series view plots against the one active timeline and would hide
curves or motion if they shared a recording (rerun#6828):

`curves`, on the sequence timelines `iteration` and `env_steps`:
    trials/returns/<id>      best and mean return per iteration, and any return the algorithm adds
    trials/lineage/<id>      population-based training: whom the trial copied, when, which params
    trials/internals/<id>    the internals the algorithm's metrics declare (CMA-ES: sigma; PPO: losses, KL, ...)
    trials/tracking/<id>     on tracking tasks, from the rows: the tracking errors and success
    trials/reward_terms/<id> on tracking tasks, from the rows: the reward's five terms
    configs/best/c<i>        per configuration: mean, min and max over its seeds of best_return
    configs/mean/c<i>        the same of mean_return
One entity per trial carries several series, because the viewer slows down with hundreds of
scalar entities.

`motion`, on the timeline `clip_time` (seconds: on a tracking task the clip's time, elsewhere the
episode's own from 0; orchestrator/scene.py): every `dashboard.motion_every` iterations, and when a
trial finishes, a worker rolls out the trial's best policy (seeded by trial seed and iteration,
acting on the policy's mean) and records every body's pose per frame, also at its iteration on the
`iteration` timeline. Recordings of one trial overlay where their clip times do (the latest shows),
and trials stand side by side; motion/log says which iteration, return and clip time each
recording starts with. The model's geoms are logged once per trial under motion/<id>/<body>/; on a
tracking task the clip's reference pose, a translucent ghost, moves beside the character under
motion/<id>/ghost/, and the tracking errors per frame are under motion/<id>/errors/i<iteration>.

A resumed run continues both recordings: the same recording ids (dashboard/recordings.json), in
new part files (curves-<part>.rrd, motion-<part>.rrd) that a viewer merges into one history. A
killed coordinator's part ends at its last flush, so a resume logs the checkpointed rows again;
those, and the iterations a resume computes again, appear twice with equal values.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import socket
import subprocess
import sys
import urllib.parse
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

import algorithms
from algorithms.common.interface import Policy
from orchestrator import scene
from orchestrator.errors import UserError
from orchestrator.executor import Completion
from orchestrator.rundir import write_atomic
from orchestrator.trials import Trial
from workers.contract import wire
from workers.contract.kinds import Record, Recorded
from workers.contract.motion import REWARD_TERMS, TRACKING_ERRORS
from workers.simulation.tasks import Task

# One application per recording: a viewer keeps one blueprint per application, and the curves'
# layout would hide the motion.
APP_IDS = {"curves": "choreograph_curves", "motion": "choreograph_motion"}
RECORDINGS = tuple(APP_IDS)
# Bounds on what live viewing may hold; the files on disk are complete whatever these are.
VIEWER_MEMORY = "2GiB"
SERVER_MEMORY = "1GiB"
# Rows go out each second, soon enough to watch. A trial logs about one row per entity in that
# time, so the file gets about a chunk per row (1.5 kB); close() compacts each part.
_BATCHING = rr.ChunkBatcherConfig(flush_tick=1.0, flush_num_bytes=1 << 20, flush_num_rows=10_000)
TRIAL_SPACING_M = 3.0  # trials' characters side by side along y
_PALETTE = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75]]
# What the curves plot of a tracking task's rows: entity under trials/ -> (the rows' keys, series names).
TRACKING_VIEWS = {
    "tracking": ((*TRACKING_ERRORS, "success"), (*scene.ERROR_NAMES, "success")),
    "reward_terms": (REWARD_TERMS, REWARD_TERMS),
}


@dataclass(frozen=True)
class Live:
    """Where the recordings also go while the run lasts (all unset: files only)."""

    viewer: bool = False  # spawn the native viewer
    serve_web: int | None = None  # serve the web viewer on this port, its data on the next one
    connect: str | None = None  # stream to a running viewer at this URL

    def check(self) -> None:
        """Fail now, before a run starts, if the web viewer's ports are taken: rerun only logs that
        and goes on without them."""
        for port in () if self.serve_web is None else (self.serve_web, self.serve_web + 1):
            with socket.socket() as probe:
                try:
                    probe.bind(("0.0.0.0", port))
                except OSError as exc:
                    raise UserError(f"--serve-web {self.serve_web}: port {port} is not free ({exc.strerror})") from None

    def sinks(self, recordings: int) -> list[list]:
        """Start what live viewing needs; returns each recording's sinks besides its file."""
        if self.viewer:
            rr.spawn(connect=False, memory_limit=VIEWER_MEMORY)
            return [[rr.GrpcSink()] for _ in range(recordings)]
        if self.serve_web is not None:
            server = rr.GrpcServerSink(port=self.serve_web + 1, server_memory_limit=SERVER_MEMORY)
            # A browser on another machine reaches both servers by this host's name.
            data = f"rerun+http://{socket.gethostname()}:{self.serve_web + 1}/proxy"
            rr.serve_web_viewer(web_port=self.serve_web, open_browser=False, connect_to=data)
            page = f"http://{socket.gethostname()}:{self.serve_web}/?url={urllib.parse.quote(data, safe='')}"
            print(f"choreograph: dashboard at {page}", file=sys.stderr)
            return [[server]] + [[rr.GrpcSink(server.uri)] for _ in range(recordings - 1)]
        if self.connect is not None:
            return [[rr.GrpcSink(self.connect)] for _ in range(recordings)]
        return [[] for _ in range(recordings)]


def recording_ids(folder: Path) -> dict[str, str]:
    """The run's recording ids: made on its first run, the same on every resume."""
    path = folder / "recordings.json"
    if path.exists():
        try:
            ids = json.loads(path.read_text())
        except ValueError:
            ids = None
        if isinstance(ids, dict) and all(isinstance(ids.get(name), str) for name in RECORDINGS):
            return ids
        print(f"choreograph: {path} is damaged; the dashboard starts new recordings", file=sys.stderr)
    folder.mkdir(exist_ok=True)
    ids = {name: str(uuid.uuid4()) for name in RECORDINGS}
    write_atomic(path, json.dumps(ids).encode())
    return ids


def rerun_binary() -> str | None:
    """The `rerun` viewer and CLI: rerun-sdk installs it beside python."""
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.exists() else shutil.which("rerun")


class Dashboard:
    def __init__(
        self, folder: Path, trials: list[Trial], motion_every: int, live: Live = Live(), expected: int | None = None
    ):
        """`trials`: those the run starts with; a search adds more (`added`), up to `expected` in all."""
        self.folder, self.motion_every = folder, motion_every
        ids = recording_ids(folder)
        self.part = len(list(folder.glob("curves-*.rrd")))
        live_sinks = live.sinks(len(RECORDINGS))
        self.curves, self.motion = (self._stream(n, ids[n], sinks) for n, sinks in zip(RECORDINGS, live_sinks))
        self._configs: dict[str, list[Trial]] = {}
        # Per configuration: iteration -> {trial id: (best, mean)}, until every seed has it.
        self._pending: dict[str, dict[int, dict[str, tuple[float, float]]]] = {}
        self._tasks = {task: Task(task) for task in {t.spec.task for t in trials}}
        self._motions: dict[str, int] = {}  # motion job id -> the iteration it shows
        self.curves.send_blueprint(_curves_blueprint(any(_tracking(t) for t in trials)))
        first = trials[0]
        track = root_path(self._tasks[first.spec.task], f"motion/{first.spec.id}")
        shown = max(len(trials), expected or 0)
        self.motion.send_blueprint(motion_blueprint(track, shown, any(_tracking(t) for t in trials)))
        for trial in trials:
            self._add(trial)

    def _add(self, trial: Trial) -> None:
        config = _config_of(trial)
        self._configs.setdefault(config, []).append(trial)
        self._pending.setdefault(config, {})
        self._style(trial)
        root = f"motion/{trial.spec.id}"
        self.motion.log(root, rr.Transform3D(translation=[0.0, TRIAL_SPACING_M * trial.index, 0.0]), static=True)
        scene.log_scene(self.motion, root, self._tasks[trial.spec.task].env.model, _tracking(trial))

    def _stream(self, name: str, recording_id: str, sinks: list) -> rr.RecordingStream:
        stream = rr.RecordingStream(
            APP_IDS[name], recording_id=recording_id, send_properties=self.part == 0, batcher_config=_BATCHING
        )
        stream.set_sinks(rr.FileSink(self.folder / f"{name}-{self.part}.rrd"), *sinks)
        return stream

    def _style(self, trial: Trial) -> None:
        trial_id = trial.spec.id
        returns, internals = _plotted(trial)
        names = [f"{trial_id} {key.removesuffix('_return')}" for key in returns]
        self.curves.log(f"trials/returns/{trial_id}", rr.SeriesLines(names=names), static=True)
        names = [f"{trial_id} {key}" for key in internals]
        self.curves.log(f"trials/internals/{trial_id}", rr.SeriesLines(names=names), static=True)
        if _tracking(trial):
            for view, (_, series) in TRACKING_VIEWS.items():
                names = [f"{trial_id} {what}" for what in series]
                self.curves.log(f"trials/{view}/{trial_id}", rr.SeriesLines(names=names), static=True)
        config = _config_of(trial)
        if self._configs[config][0] is trial:
            label = trial.spec.label or config
            color = _PALETTE[list(self._configs).index(config) % len(_PALETTE)]
            for what in ("best", "mean"):
                lines = rr.SeriesLines(
                    names=[f"{label}", f"{label} min", f"{label} max"],
                    colors=[color, [*color, 80], [*color, 80]],
                    widths=[2.5, 1.0, 1.0],
                )
                self.curves.log(f"configs/{what}/{config}", lines, static=True)

    # -- the trial loop's observer ------------------------------------------------------------

    def added(self, trial: Trial, rows: list[dict[str, Any]]) -> None:
        self._add(trial)
        self.replay(trial, rows)

    def copied(self, trial: Trial, entry: dict[str, Any]) -> None:
        """A lineage entry, at the iteration the trial copied at."""
        self.curves.reset_time()
        self.curves.set_time("iteration", sequence=entry["iteration"])
        self.curves.set_time("env_steps", sequence=entry["env_steps"])
        params = " ".join(f"{key}={value:.4g}" for key, value in entry.get("params", {}).items())
        text = f"{trial.spec.id} copied {entry['copied']} (generation {entry['generation']}): {params}"
        self.curves.log(f"trials/lineage/{trial.spec.id}", rr.TextLog(text))

    def iteration(self, trial: Trial, row: dict[str, Any]) -> list[wire.Job]:
        """Log a trial's metrics row; ask for its motion when one is due."""
        self._log_row(trial, row)
        self._flush_configs()
        if not self.motion_every or (row["iteration"] % self.motion_every and trial.active):
            return []
        best = trial.algorithm.policies().get("best")  # PPO has none until an episode ends
        return [] if best is None else [self._motion_job(trial, row["iteration"], best)]

    def replay(self, trial: Trial, rows: list[dict[str, Any]]) -> None:
        """On resume, log a trial's rows up to its checkpoint again: a killed coordinator's part file
        ends at its last flush, and may lack some of them."""
        for row in rows:
            self._log_row(trial, row)
        self._flush_configs()
        for entry in trial.lineage:
            self.copied(trial, entry)

    def _log_row(self, trial: Trial, row: dict[str, Any]) -> None:
        self.curves.reset_time()
        self.curves.set_time("iteration", sequence=row["iteration"])
        self.curves.set_time("env_steps", sequence=row["env_steps"])
        # .get: rows written before a metric was added to its algorithm (resumed runs) lack it.
        plotted = dict(zip(("returns", "internals"), _plotted(trial)))
        if _tracking(trial):
            plotted |= {view: keys for view, (keys, _) in TRACKING_VIEWS.items()}
        for view, keys in plotted.items():
            if keys:
                self.curves.log(f"trials/{view}/{trial.spec.id}", rr.Scalars([_num(row.get(key)) for key in keys]))
        pending = self._pending[_config_of(trial)]
        pending.setdefault(row["iteration"], {})[trial.spec.id] = (_num(row["best_return"]), _num(row["mean_return"]))

    def side_done(self, trial: Trial, completion: Completion) -> None:
        iteration = self._motions.pop(completion.job_id)
        if completion.reply is None:
            print(
                f"choreograph: motion of {trial.spec.id} at iteration {iteration}: {completion.error}", file=sys.stderr
            )
            return
        [motion] = completion.reply.results
        assert isinstance(motion, Recorded)
        start = scene.frame_times(motion)[0]
        self.motion.set_time(scene.TIMELINE, duration=start)
        self.motion.set_time("iteration", sequence=iteration)
        text = f"{trial.spec.id} iteration {iteration}: return {motion.episode_return:.1f} from {start:.2f} s"
        self.motion.log("motion/log", rr.TextLog(text))
        model = self._tasks[trial.spec.task].env.model
        root = f"motion/{trial.spec.id}"
        scene.log_recorded(self.motion, root, model, motion, f"{root}/errors/i{iteration}", iteration)

    def _motion_job(self, trial: Trial, iteration: int, policy: Policy) -> wire.Job:
        # Kept so that `choreograph replay --iteration` can roll out what this motion shows.
        kept = io.BytesIO()
        np.savez(kept, **trial.policy_arrays(policy))  # type: ignore[arg-type]  # as in RunDir.save_policy
        folder = self.folder / "policies" / trial.spec.id
        folder.mkdir(parents=True, exist_ok=True)
        write_atomic(folder / f"{iteration:08d}.npz", kept.getvalue())
        job_id = f"{trial.spec.id}/motion/i{iteration}"
        self._motions[job_id] = iteration
        seed = int(np.random.SeedSequence([trial.spec.seed, iteration]).generate_state(1)[0] % 2**31)
        record = Record(
            params=policy.params, obs_mean=policy.obs_mean, obs_std=policy.obs_std, obs_clip=policy.obs_clip, seed=seed
        )
        return wire.Job(job_id=job_id, task=trial.spec.task, policy=trial.spec.policy, requests=(record,))

    # -- per configuration ---------------------------------------------------------------------

    def _flush_configs(self) -> None:
        """Log a configuration's iteration once each of its seeds has it or has stopped. Its seeds'
        env steps differ, so configurations are on the iteration timeline only."""
        for config, pending in self._pending.items():
            members = self._configs[config]
            for iteration in sorted(pending):
                values = pending[iteration]
                if any(t.active and t.spec.id not in values for t in members):
                    break
                del pending[iteration]
                best, mean = np.array(list(values.values())).T
                self.curves.reset_time()
                self.curves.set_time("iteration", sequence=iteration)
                for what, series in (("best", best), ("mean", mean)):
                    self.curves.log(f"configs/{what}/{config}", rr.Scalars(_band(series)))

    def close(self) -> None:
        self._flush_configs()
        for stream in (self.curves, self.motion):
            try:
                stream.flush(timeout_sec=10.0)
            except RuntimeError as exc:  # a live sink that went away; the file sink is flushed first
                print(f"choreograph: live dashboard: {exc}", file=sys.stderr)
            stream.disconnect()
        for name in RECORDINGS:
            _compact(self.folder / f"{name}-{self.part}.rrd")
        for task in self._tasks.values():
            task.env.close()


def _compact(path: Path) -> None:
    """Merge a part's small chunks (`rerun rrd optimize`: the demo's curves shrink about 4x); the
    part stays as it is if that fails."""
    compacted = path.with_name(f".{path.name}.tmp")
    try:
        command = [rerun_binary() or "rerun", "rrd", "optimize", str(path), "-o", str(compacted)]
        done = subprocess.run(command, capture_output=True, timeout=600)
        problem = None if done.returncode == 0 and compacted.exists() else done.stderr.decode()[-300:]
    except (OSError, subprocess.TimeoutExpired) as exc:
        problem = str(exc)
    if problem is None:
        os.replace(compacted, path)
    else:
        compacted.unlink(missing_ok=True)
        print(f"choreograph: left {path} uncompacted: {problem}", file=sys.stderr)


def _plotted(trial: Trial) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The metrics a trial's algorithm declares for the returns and the internals views."""
    metrics = algorithms.get(trial.spec.config.algorithm).metrics
    return ("best_return", "mean_return", *metrics.plotted("returns")), metrics.plotted("internals")


def _config_of(trial: Trial) -> str:
    return f"c{trial.spec.configuration}"


def _band(values: np.ndarray) -> list[float]:
    """Mean, min and max over the seeds that have a value (PPO's mean return is null for a batch in
    which no episode ended)."""
    values = values[~np.isnan(values)]
    return [float(values.mean()), float(values.min()), float(values.max())] if len(values) else [float("nan")] * 3


def _num(value: float | None) -> float:
    return float("nan") if value is None else float(value)


def _tracking(trial: Trial) -> bool:
    return trial.info.tracked


def _curves_blueprint(tracking: bool) -> rrb.Blueprint:
    views = [
        rrb.TimeSeriesView(name="best return per configuration (mean, min, max over seeds)", origin="configs/best"),
        rrb.TimeSeriesView(name="mean return per configuration (mean, min, max over seeds)", origin="configs/mean"),
        rrb.TimeSeriesView(name="best and mean return per trial", origin="trials/returns"),
        rrb.TimeSeriesView(name="algorithm internals per trial", origin="trials/internals"),
    ]
    if tracking:
        views += [
            rrb.TimeSeriesView(name="tracking errors and success per trial", origin="trials/tracking"),
            rrb.TimeSeriesView(name="reward terms per trial", origin="trials/reward_terms"),
        ]
    return rrb.Blueprint(
        rrb.Grid(*views, grid_columns=2),
        rrb.TimePanel(timeline="iteration"),
        collapse_panels=True,
    )


def root_path(task: Task, root: str) -> str:
    """The entity of the body a view of `task` follows, under `root`."""
    return scene.body_paths(task.env.model, root)[task.info.root_body]


def motion_blueprint(track: str, trials: int = 1, tracking: bool = False) -> rrb.Blueprint:
    """The 3D view follows `track` (the first trial's root body: Rerun's tracked entity moves the
    eye with it, so a character that walks off stays in view), far enough back to show `trials`
    characters side by side; beside it, on tracking tasks, the tracking errors per frame."""
    back = 2.0 + TRIAL_SPACING_M * trials / 2
    eye = rrb.EyeControls3D(
        position=[-back, -back, back / 2], look_target=[0.0, 0.0, 0.0], eye_up=[0.0, 0.0, 1.0], tracking_entity=track
    )
    side: list = [rrb.TextLogView(name="which iteration", origin="motion/log")]
    if tracking:
        side.append(rrb.TimeSeriesView(name="tracking errors per frame", origin="motion"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="motion of each trial's best policy", origin="motion", eye_controls=eye),
            rrb.Vertical(*side) if tracking else side[0],
            column_shares=[4, 1] if not tracking else [3, 2],
        ),
        rrb.TimePanel(timeline=scene.TIMELINE),
        collapse_panels=True,
    )
