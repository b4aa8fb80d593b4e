"""The study runner: expands a config into trials, runs what is missing, assembles the tables.

:func:`run_study` is what ``python -m studies run`` calls. Per sitting it

1. checks the run directory: a new one, the same config (resume: finished trials are skipped,
   failed and unfinished ones rerun), or a config that only extends an axis (more seeds, more
   grid values: the run grows and keeps what exists); with ``narrow``, an axis may also lose
   values (the stored trials outside the new grid stay on disk, left out of the tables, and
   count again if the axis regains them); any other change is refused (:class:`RunConflict`)
   so that trials of two configs are never mixed. Growing and narrowing are sound because a
   trial depends only on its key, the non-axis fields and the upstream rows its key names;
2. runs every stage in order: a stage's keys come from the config and the tables of the stages
   it reads, which must be complete first; each finished trial is stored atomically;
3. stops submitting after ``max_minutes`` (trials in flight finish);
4. assembles every table from the stored trials (sorted by the schema's key columns, so the
   order does not depend on completion order), recomputes the aggregates from them, and writes
   ``manifest.json``;
5. writes the HTML report (:mod:`studies.reports`) unless asked not to.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
from filelock import FileLock, Timeout

from studies.cache import default_cache_dir
from studies.config import config_hash, config_to_dict
from studies.engines import Engine, TrialPayload, TrialTask, make_engine
from studies.provenance import describe_git, describe_machine, package_versions, utc_now
from studies.store import RunError, RunStore
from studies.study import Study, derive_trial_seed, trial_id

__all__ = [
    "EXIT_FAILED",
    "EXIT_INCOMPLETE",
    "EXIT_OK",
    "RunConflict",
    "RunSummary",
    "default_run_dir",
    "run_study",
]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INCOMPLETE = 3
"""Exit status of a sitting stopped by ``--max-minutes`` with trials left (rerun to resume)."""

MEMORY_NOTE = (
    "worker_peak_rss_mb is the maximum resident set size of the process that ran the trial, read "
    "when the trial ended; a reused worker's maximum only grows, so it bounds the trial's peak "
    "from above (in the serial engine the process is the runner itself)."
)


class RunConflict(ValueError):
    """The run directory holds a run that this config would alter (or is not a run at all)."""


@dataclass(frozen=True)
class RunSummary:
    """What a sitting did.

    Attributes:
        path: the run directory.
        total: trials the config expands to (stages blocked by unfinished upstream trials count
            only the trials known so far).
        done: finished trials, this sitting's and earlier ones.
        failed: trial ids that failed in this sitting.
        ran: trials run in this sitting.
        skipped: finished trials found from earlier sittings.
        pending: trials not run (stopped by the time limit, or blocked).
        complete: every trial finished and the aggregates written.
        stopped_early: the time limit stopped the sitting with trials left.
        report: the HTML report written after the sitting (``None`` when none was asked for
            or writing it failed).
    """

    path: Path
    total: int
    done: int
    failed: tuple[str, ...]
    ran: int
    skipped: int
    pending: int
    complete: bool
    stopped_early: bool
    report: Path | None = None

    @property
    def exit_code(self) -> int:
        if self.failed:
            return EXIT_FAILED
        return EXIT_OK if self.complete else EXIT_INCOMPLETE

    def line(self) -> str:
        """One line for the terminal."""
        text = (
            f"{self.done}/{self.total} trials done ({self.ran} run now, {self.skipped} from "
            f"earlier sittings), {len(self.failed)} failed, {self.pending} pending: {self.path}"
        )
        if self.failed:
            names = ", ".join(self.failed[:5]) + (" ..." if len(self.failed) > 5 else "")
            text += f"; failed: {names} (logs under {self.path / 'logs'})"
        if self.stopped_early:
            text += "; stopped by --max-minutes: rerun the same command to resume"
        return text


def _flatten(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def _is_axis(name: str, axes: Sequence[str]) -> bool:
    return any(name == axis or name.startswith(f"{axis}.") for axis in axes)


def non_axis_config(config: Mapping[str, Any], axes: Sequence[str]) -> dict[str, Any]:
    """The config's dotted fields that are not axes (what every trial may depend on)."""
    return {k: v for k, v in _flatten(config).items() if not _is_axis(k, axes)}


def default_run_dir(study: Study, profile: str, config: Mapping[str, Any]) -> Path:
    """``reports/runs/STUDY-PROFILE-HASH``: the hash covers everything but the axes, so a run
    that only adds seeds or grid values lands in the same directory and extends it."""
    digest = config_hash(non_axis_config(config, study.axes))
    return Path("reports") / "runs" / f"{study.name}-{profile}-{digest}"


def _extends(old: Any, new: Any) -> bool:
    if isinstance(old, list) and isinstance(new, list):
        return all(item in new for item in old)
    if isinstance(old, int) and isinstance(new, int) and not isinstance(old, bool):
        return new >= old
    return old == new


def _same_kind(old: Any, new: Any) -> bool:
    if isinstance(old, list) and isinstance(new, list):
        return True
    ints = (isinstance(v, int) and not isinstance(v, bool) for v in (old, new))
    return all(ints) or old == new


def check_compatible(
    study: Study, stored: Mapping[str, Any], config: Mapping[str, Any], *, narrow: bool = False
) -> None:
    """Refuse a config that would alter the stored run's trials (see the module docstring).

    Raises:
        RunConflict: another study, a changed non-axis field, or (unless ``narrow``) an axis
            that lost values.
    """
    if stored.get("study") != study.name:
        raise RunConflict(f"it holds a run of study {stored.get('study')!r}, not {study.name!r}")
    old, new = _flatten(stored["config"]), _flatten(config)
    for name in sorted(set(old) | set(new)):
        before, after = old.get(name), new.get(name)
        if _is_axis(name, study.axes):
            if narrow and _same_kind(before, after):
                continue
            if not _extends(before, after):
                raise RunConflict(
                    f"axis {name} was {before!r} and would be {after!r}: an axis may only gain "
                    "values, unless the run is narrowed on purpose (--narrow: the stored trials "
                    "outside the new grid are kept on disk and left out of the tables)"
                )
        elif before != after:
            raise RunConflict(
                f"field {name} was {before!r} and would be {after!r}, which would alter the "
                "stored trials"
            )


class _Progress:
    """A progress bar on a terminal, a plain line per trial otherwise."""

    def __init__(self, total: int, enabled: bool | None) -> None:
        self.interactive = sys.stderr.isatty() if enabled is None else enabled
        self.total = total
        self.count = 0
        self.failed = 0
        self._bar = None
        if self.interactive:
            from tqdm import tqdm

            self._bar = tqdm(total=total, unit="trial", file=sys.stderr, dynamic_ncols=True)

    def grow(self, total: int) -> None:
        self.total = total
        if self._bar is not None:
            self._bar.total = total
            self._bar.refresh()

    def update(self, payload: TrialPayload, running: int) -> None:
        self.count += 1
        self.failed += not payload.ok
        if self._bar is not None:
            self._bar.set_postfix(failed=self.failed, running=running, refresh=False)
            self._bar.update(1)
        else:
            status = "done" if payload.ok else f"FAILED ({payload.error})"
            seconds = f"{payload.wall_time_s:.1f} s"
            print(
                f"[{self.count}/{self.total}] {payload.tid} {status} in {seconds}",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _concat(frames: Sequence[pd.DataFrame], keys: Sequence[str]) -> pd.DataFrame:
    frames = [f for f in frames if len(f.columns)]
    if not frames:
        return pd.DataFrame()
    frame = pd.concat(frames, ignore_index=True)
    if keys:
        frame = frame.sort_values(list(keys), kind="stable", ignore_index=True)
    return frame


class _Sitting:
    """One invocation of the runner on one run directory."""

    def __init__(
        self,
        study: Study,
        config: Any,
        *,
        profile: str,
        store: RunStore,
        engine: Engine,
        cache_dir: Path | None,
        max_minutes: float | None,
        progress: bool | None,
    ) -> None:
        self.study = study
        self.config = config
        self.values = config_to_dict(config)
        self.profile = profile
        self.store = store
        self.engine = engine
        self.cache_dir = cache_dir
        self.deadline = None if max_minutes is None else time.monotonic() + 60 * max_minutes
        self.progress = _Progress(0, progress)
        self.total = self.ran = self.skipped = self.pending = 0
        self.failed: list[str] = []
        self.stopped_early = False
        self.stage_trials: dict[str, list[str]] = {}
        self.records: dict[str, dict[str, Any]] = {}

    def _stage_tables(self, names: Sequence[str]) -> dict[str, pd.DataFrame] | None:
        """The concatenated tables of the stages ``names``; ``None`` if one is unfinished."""
        collected: dict[str, list[pd.DataFrame]] = {}
        for stage in names:
            for tid in self.stage_trials.get(stage, []):
                if not self.store.is_done(tid):
                    return None
                for name, frame in self.store.read_trial_tables(tid).items():
                    collected.setdefault(name, []).append(frame)
        return {
            name: _concat(frames, self.study.schema(name).keys)
            for name, frames in collected.items()
        }

    def _record(self, payload: TrialPayload, task: TrialTask) -> None:
        record = {
            "tid": task.tid,
            "stage": task.stage,
            "key": task.key,
            "seed": task.seed,
            "wall_time_s": round(payload.wall_time_s, 6),
            "cpu_time_s": round(payload.cpu_time_s, 6),
            "worker_peak_rss_mb": round(payload.worker_peak_rss_mb, 1),
            "worker_pid": payload.worker_pid,
            "cache_hits": payload.cache_hits,
            "cache_misses": payload.cache_misses,
            "finished": utc_now(),
            "git_commit": self.git["commit"],
        }
        if payload.ok:
            self.store.write_trial(task.tid, record, payload.tables, payload.artifacts)
        else:
            self.failed.append(task.tid)
            self.store.write_failure(
                task.tid, {**record, "error": payload.error}, payload.traceback or ""
            )

    def _run_stage(self, stage_name: str, tasks: list[TrialTask]) -> None:
        in_flight: dict[Any, TrialTask] = {}
        queue = list(tasks)
        # A worker that dies takes every trial in flight on its pool with it, and nothing says
        # which one killed it: the lost trials run again one at a time, so only a trial that
        # is lost on its own is recorded as failed.
        isolated: list[TrialTask] = []
        retried: set[str] = set()
        while queue or in_flight or isolated:
            source = isolated if isolated else queue
            limit = 1 if isolated else self.engine.max_in_flight
            while source and len(in_flight) < limit:
                if self.deadline is not None and time.monotonic() >= self.deadline:
                    self.stopped_early = True
                    self.pending += len(queue) + len(isolated)
                    queue.clear()
                    isolated.clear()
                    break
                task = source.pop(0)
                in_flight[self.engine.submit(task)] = task
            if not in_flight:
                break
            for future in self.engine.wait(in_flight):
                task = in_flight.pop(future)
                payload = self.engine.result(future, task)
                if payload.lost and task.tid not in retried:
                    retried.add(task.tid)
                    isolated.append(task)
                    continue
                self._record(payload, task)
                self.ran += 1
                self.progress.update(payload, running=len(in_flight))

    def run(self) -> RunSummary:
        self.git = describe_git()
        started = utc_now()
        for stage in self.study.stages:
            upstream = self._stage_tables(stage.reads)
            if upstream is None or self.stopped_early:
                self.pending += 1  # the stage is blocked: its keys are not known yet
                continue
            keys = list(stage.keys(self.config, upstream))
            tids = [trial_id(stage.name, key) for key in keys]
            if len(set(tids)) != len(tids):
                raise ValueError(f"stage {stage.name!r} expands to repeated trial keys")
            self.stage_trials[stage.name] = tids
            self.total += len(keys)
            self.progress.grow(self.total)
            tasks = []
            for key, tid in zip(keys, tids, strict=True):
                if self.store.is_done(tid):
                    self.skipped += 1
                    continue
                seed = derive_trial_seed(self.values["seed"], stage.name, key)
                tasks.append(
                    TrialTask(
                        study=self.study.name,
                        config=self.values,
                        stage=stage.name,
                        key=dict(key),
                        seed=seed,
                        tid=tid,
                        upstream=upstream,
                        cache_dir=None if self.cache_dir is None else str(self.cache_dir),
                    )
                )
            self._run_stage(stage.name, tasks)
        self.progress.close()
        return self._finish(started)

    def _finish(self, started: str) -> RunSummary:
        all_tids = [tid for tids in self.stage_trials.values() for tid in tids]
        done = [tid for tid in all_tids if self.store.is_done(tid)]
        blocked = len(self.study.stages) - len(self.stage_trials)
        complete = not blocked and len(done) == len(all_tids)
        self.pending = len(all_tids) - len(done) - len(self.failed) + blocked
        collected: dict[str, list[pd.DataFrame]] = {}
        records = {}
        for tid in done:
            for name, frame in self.store.read_trial_tables(tid).items():
                collected.setdefault(name, []).append(frame)
            record = self.store.read_trial(tid)
            records[tid] = {
                k: record.get(k)
                for k in ("seed", "wall_time_s", "cpu_time_s", "worker_peak_rss_mb", "git_commit")
            }
        tables = {
            name: _concat(frames, self.study.schema(name).keys)
            for name, frames in collected.items()
        }
        if complete and self.study.aggregate is not None:
            for name, frame in self.study.aggregate(self.config, tables).items():
                tables[name] = self.study.schema(name).validate(frame)
        self.store.write_tables(tables)
        self._write_manifest(started, records, tables, complete)
        return RunSummary(
            path=self.store.root,
            total=len(all_tids),
            done=len(done),
            failed=tuple(self.failed),
            ran=self.ran,
            skipped=self.skipped,
            pending=max(self.pending, 0),
            complete=complete,
            stopped_early=self.stopped_early,
        )

    def _write_manifest(
        self,
        started: str,
        records: dict[str, Any],
        tables: Mapping[str, pd.DataFrame],
        complete: bool,
    ) -> None:
        previous = self.store.read_manifest() if self.store.manifest_path.is_file() else {}
        sitting = {
            "started": started,
            "finished": utc_now(),
            **self.engine.describe(),
            "git": self.git,
            "trials_run": self.ran,
            "trials_failed": len(self.failed),
            "stopped_early": self.stopped_early,
        }
        sittings = [*previous.get("sittings", []), sitting]
        # A narrowed run keeps its other trials (and failures) on disk: only this grid's count.
        in_grid = {tid for tids in self.stage_trials.values() for tid in tids}
        failures = {t: f for t, f in self.store.read_failures().items() if t in in_grid}
        self.store.write_manifest(
            {
                "study": self.study.name,
                "profile": self.profile,
                "config": self.values,
                "config_hash": config_hash(self.values),
                "axes": list(self.study.axes),
                "seed": self.values["seed"],
                "complete": complete,
                "started": sittings[0]["started"],
                "finished": sitting["finished"],
                "git": self.git,
                "packages": package_versions(),
                "machine": describe_machine(),
                **self.engine.describe(),
                "trials": {
                    "total": sum(len(t) for t in self.stage_trials.values()),
                    "done": len(records),
                    "failed": len(failures),
                    "run_this_sitting": self.ran,
                    "skipped_this_sitting": self.skipped,
                },
                "failed_trials": {tid: f.get("error") for tid, f in failures.items()},
                "tables": sorted(tables),
                "table_rows": {name: len(frame) for name, frame in sorted(tables.items())},
                "trial_records": records,
                "memory_note": MEMORY_NOTE,
                "sittings": sittings,
            }
        )


def run_study(
    study: Study,
    config: Any,
    *,
    profile: str,
    out: Path | str | None = None,
    workers: int = 1,
    cluster: str | None = None,
    max_minutes: float | None = None,
    cache_dir: Path | str | None = None,
    use_cache: bool = True,
    progress: bool | None = None,
    report: bool = True,
    narrow: bool = False,
) -> RunSummary:
    """Run (or resume, extend or, with ``narrow``, narrow) ``study`` with the resolved
    ``config``; see the module doc.

    With ``report``, the sitting ends by writing the run's HTML report (and the index page of
    ``reports/runs`` for a run there); a failure to write it is one line on stderr and leaves
    the run as it is.

    Raises:
        RunConflict: ``out`` holds something this config must not write into.
    """
    values = config_to_dict(config)
    out = Path(out) if out is not None else default_run_dir(study, profile, values)
    store = RunStore(out)
    if out.exists() and not out.is_dir():
        raise RunConflict(f"--out {out} is a file, not a directory")
    if out.is_dir() and not store.is_run() and any(out.iterdir()):
        raise RunConflict(f"--out {out} is a non-empty directory that holds no run")
    if store.is_run():
        try:
            check_compatible(study, store.read_identity(), values, narrow=narrow)
        except RunError as err:
            raise RunConflict(str(err)) from None
        except RunConflict as err:
            raise RunConflict(f"--out {out}: {err}; use another --out") from None
    engine = make_engine(workers=workers, cluster=cluster)  # before anything is written
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(out / "run.lock"))
        try:
            lock.acquire(timeout=0)
        except Timeout:
            raise RunConflict(f"--out {out} is being written by another sitting") from None
    except BaseException:
        engine.close(cancel=True)
        raise
    try:
        store.prepare()
        store.write_identity(
            {"study": study.name, "profile": profile, "config": values, "axes": list(study.axes)}
        )
        cache = None
        if use_cache:
            cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        sitting = _Sitting(
            study,
            config,
            profile=profile,
            store=store,
            engine=engine,
            cache_dir=None if cache is None else cache.resolve(),
            max_minutes=max_minutes,
            progress=progress,
        )
        try:
            summary = sitting.run()
        except BaseException:
            engine.close(cancel=True)
            raise
        engine.close()
        if report:
            summary = dataclasses.replace(summary, report=_write_report(out))
        return summary
    finally:
        lock.release()


def _write_report(out: Path) -> Path | None:
    """The run's report after the manifest is written; a failure is one line, never the run's."""
    try:
        from studies.reports import report_after_sitting

        return report_after_sitting(out)
    except Exception as err:  # the trials and tables are stored: no report error may lose them
        reason = (str(err).splitlines() or [""])[0]
        print(
            f"report not written ({type(err).__name__}: {reason}); the run is kept, write it "
            f"with: python -m studies report {out}",
            file=sys.stderr,
        )
        return None
