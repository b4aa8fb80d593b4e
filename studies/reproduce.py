"""The paper's reproduction: the ``paper`` profiles of the three studies, one command, resumable.

``python -m studies reproduce`` runs, in order, the ``paper`` profile of every study in
:data:`REPRODUCTION_STUDIES` into ``RUNS_DIR/<study>`` (by default ``reports/runs/paper/``,
ignored by git), all sharing one content cache, so a fit or an evaluation that two studies (or
two gates) need is done once. ``--max-minutes`` bounds the whole sitting: each study gets what is
left of it, no trial starts after it, and the trials in flight finish; rerunning the same command
resumes every run where it stopped (finished trials are never redone). Every run that is complete
is published under ``OUT`` (by default ``reports/paper/``, committed), so a reproduction that
takes several sittings shows its finished studies while the others still run; the README lists
those as not measured yet, with how far each has come (refreshed after every sitting once a study
is published, also one that finishes nothing):

    OUT/<study>/run.json, manifest.json   the run's identity and provenance (machine, commit,
                                          per-trial wall and CPU times)
    OUT/<study>/tables/*.parquet          its tidy tables (the CSV copies stay in the run)
    OUT/<study>/report/                   its HTML report (self-contained) and figures
    OUT/index.html                        the index page of the published runs
    OUT/README.md                         each of the paper's claims beside what was measured,
                                          with the interval, from the studies' ``claims`` hooks

``--handover DIR`` carries unfinished runs across machines, for sittings whose ignored files end
with them (a session here starts from a fresh checkout): each unfinished run is packed into
``DIR/<study>.tar.xz`` after the sitting (commit it) and unpacked before the next one;
``--checkpoint-minutes M`` packs the running study there every M minutes as well, for a machine
that may be shut down before the sitting ends.

A published study directory is a run directory without its ``trials/``, so
:func:`studies.store.load_run` and the notebooks read it like any run.

Exit status: 0 every run complete (and published); 1 some trial failed (the runs are kept, the
failed ones are not published); 3 stopped by ``--max-minutes`` with trials left (rerun to
resume).
"""

from __future__ import annotations

import contextlib
import json
import lzma
import os
import shutil
import sys
import tarfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from studies.runner import EXIT_FAILED, EXIT_INCOMPLETE, EXIT_OK, RunSummary
from studies.store import RunError

__all__ = [
    "DEFAULT_OUT",
    "DEFAULT_RUNS_DIR",
    "REPRODUCTION_STUDIES",
    "ReproductionSummary",
    "pack_handover",
    "publish",
    "reproduce",
    "unpack_handover",
]

REPRODUCTION_STUDIES = ("uncertainty_reward", "scaling", "query_efficiency")
"""The studies of the reproduction, in the order they run (the cheapest claims first, so that
a sitting cut short has finished whole studies rather than parts of all three)."""

DEFAULT_OUT = Path("reports") / "paper"
DEFAULT_RUNS_DIR = Path("reports") / "runs" / "paper"

PUBLISHED_FILES = ("run.json", "manifest.json")


@dataclass(frozen=True)
class ReproductionSummary:
    """What a sitting of the reproduction did.

    Attributes:
        runs: each study's sitting, in order (studies the time limit left unstarted are absent).
        not_started: studies the time limit left unstarted.
        published: the README written under ``OUT`` (``None`` while no run is complete and
            none was published by an earlier sitting).
        wall_time_s: this sitting's wall time.
        first_pass: the runs had fewer seeds than the profile's (``num_seeds``).
    """

    runs: tuple[tuple[str, RunSummary], ...]
    not_started: tuple[str, ...]
    published: Path | None
    wall_time_s: float
    first_pass: bool = False

    @property
    def complete(self) -> bool:
        """Every study's run finished (a first pass too), none failed."""
        return not self.not_started and all(s.complete and not s.failed for _, s in self.runs)

    @property
    def exit_code(self) -> int:
        if any(summary.failed for _, summary in self.runs):
            return EXIT_FAILED
        return EXIT_OK if self.complete else EXIT_INCOMPLETE

    def lines(self) -> list[str]:
        """A line per study, then the outcome."""
        out = [f"{name}: {summary.line()}" for name, summary in self.runs]
        out += [f"{name}: not started (time limit); rerun to start it" for name in self.not_started]
        if self.published is not None:
            out.append(f"published: {self.published}")
        if self.complete and self.first_pass:
            out.append(
                "first pass complete (not published): rerun without --num-seeds to finish; "
                "python -m benchmarks.bench_reproduction projects the whole run's cost"
            )
        elif self.exit_code == EXIT_INCOMPLETE:
            out.append("incomplete: rerun the same command to resume")
        elif self.exit_code == EXIT_FAILED:
            out.append("some trials failed: those runs are not published (see their failures/)")
        return out


def reproduce(
    *,
    studies: Sequence[str] = REPRODUCTION_STUDIES,
    profile: str = "paper",
    out: Path | str = DEFAULT_OUT,
    runs_dir: Path | str = DEFAULT_RUNS_DIR,
    workers: int = 2,
    max_minutes: float | None = None,
    cache_dir: Path | str | None = None,
    progress: bool | None = None,
    num_seeds: int | None = None,
    handover: Path | str | None = None,
    checkpoint_minutes: float | None = None,
) -> ReproductionSummary:
    """Run (or resume) ``profile`` of every study in ``studies``; publish when all are complete.

    ``handover`` carries unfinished runs to a sitting on another machine (a session whose
    ignored files end with it): before the sitting, a study whose run directory is missing is
    unpacked from ``HANDOVER/<study>.tar.xz`` (:func:`unpack_handover`); after it, every run that
    is not published is packed there (:func:`pack_handover`), and a published study's archive is
    removed. ``checkpoint_minutes`` also packs the running study's run there every that many
    minutes during the sitting, so a machine that is shut down mid-sitting loses at most that
    much work, not the sitting (commit the archive as it changes).

    ``num_seeds`` runs a first pass with fewer seeds than the profile's: every cell of every
    study gets its first seeds, so :mod:`benchmarks.bench_reproduction` can project the whole
    reproduction's cost from it, and a later sitting without it extends the same runs (the
    seeds are an axis). A first pass is never published. The runs are narrowed where the
    profile dropped grid values since they were started (``run_study(..., narrow=True)``).

    Raises:
        KeyError: a study is not registered, or lacks ``profile``.
        studies.config.ConfigError: ``num_seeds`` is not a valid seed count for a study.
        studies.runner.RunConflict: a run directory holds another config.
        ValueError: ``checkpoint_minutes`` without ``handover``, or not positive.
    """
    from studies.config import ConfigError, resolve_config
    from studies.registry import get_study
    from studies.runner import run_study

    if checkpoint_minutes is not None and (handover is None or not checkpoint_minutes > 0):
        raise ValueError("checkpoint_minutes needs a handover directory and must be positive")
    # Every config is resolved and checked before the first trial runs.
    planned = []
    first_pass = False
    for name in studies:
        study = get_study(name)
        if profile not in study.profiles:
            raise KeyError(f"study {study.name} has no profile {profile!r}")
        full = resolve_config(study.config_class, profile=study.profiles[profile])
        config = full
        if num_seeds is not None and num_seeds > full.num_seeds:
            raise ConfigError(
                f"{study.name}: num_seeds {num_seeds} exceeds the {profile} profile's "
                f"{full.num_seeds} (a first pass runs fewer)"
            )
        if num_seeds is not None and num_seeds < full.num_seeds:
            sets = [("num_seeds", num_seeds)]
            config = resolve_config(study.config_class, profile=study.profiles[profile], sets=sets)
            first_pass = True
        planned.append((study, config))
    started = time.monotonic()
    runs_dir = Path(runs_dir)
    if handover is not None:
        for study, _ in planned:
            unpack_handover(
                Path(handover) / f"{study.name}{HANDOVER_SUFFIX}", runs_dir / study.name
            )
    summaries: list[tuple[str, RunSummary]] = []
    not_started: list[str] = []
    for study, config in planned:
        left = None
        if max_minutes is not None:
            left = max_minutes - (time.monotonic() - started) / 60.0
            if left <= 0:
                not_started.append(study.name)
                continue
        checkpoint = (
            _Checkpoints(
                runs_dir / study.name,
                Path(handover) / f"{study.name}{HANDOVER_SUFFIX}",
                checkpoint_minutes * 60.0,
            )
            if checkpoint_minutes is not None
            else contextlib.nullcontext()
        )
        with checkpoint:
            summary = run_study(
                study,
                config,
                profile=profile,
                out=runs_dir / study.name,
                workers=workers,
                max_minutes=left,
                cache_dir=cache_dir,
                progress=progress,
                # The runs follow the profile: where it drops grid values (a cell cut to keep
                # the reproduction in its budget), their stored trials are kept and left out.
                narrow=True,
            )
        summaries.append((study.name, summary))
    published = None
    finished = [s.path for _, s in summaries if s.complete and not s.failed]
    # A sitting that finishes nothing still refreshes a published reproduction's README, so
    # that it says how far the studies still running have come.
    if (finished or _published_studies(out)) and not first_pass:
        pending = [
            (name, summary.line()) for name, summary in summaries if summary.path not in finished
        ]
        pending += [
            (
                name,
                _run_status(runs_dir / name)
                if (runs_dir / name / "manifest.json").is_file()
                else "not started (time limit)",
            )
            for name in not_started
            if not _published_and_complete(name, out, runs_dir)
        ]
        # The reproduction's other studies, run in other sittings (or not yet at all).
        for name in REPRODUCTION_STUDIES:
            manifest = runs_dir / name / "manifest.json"
            if name in studies or not manifest.is_file():
                continue
            if _published_and_complete(name, out, runs_dir):
                continue  # published by an earlier sitting: publish keeps it
            pending.append((name, _run_status(runs_dir / name)))
        published = publish(finished, out, pending=pending)
    if handover is not None:
        for name, summary in summaries:
            archive = Path(handover) / f"{name}{HANDOVER_SUFFIX}"
            if published is not None and summary.path in finished:
                archive.unlink(missing_ok=True)  # published: nothing left to carry
            else:
                pack_handover(summary.path, archive)
    return ReproductionSummary(
        runs=tuple(summaries),
        not_started=tuple(not_started),
        published=published,
        wall_time_s=time.monotonic() - started,
        first_pass=first_pass,
    )


HANDOVER_SUFFIX = ".tar.xz"


class _Checkpoints:
    """While its ``with`` block runs, packs ``run_dir`` into ``archive`` every ``interval_s``
    seconds from a daemon thread (:func:`pack_handover` is safe on a live run); stops, and waits
    for a pack in progress, when the block ends, before the sitting's own pack. A failed pack is
    reported on stderr and the run goes on: a checkpoint is insurance, not the result."""

    def __init__(self, run_dir: Path, archive: Path, interval_s: float) -> None:
        self.run_dir, self.archive, self.interval_s = run_dir, archive, interval_s
        self.packed = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="handover-checkpoints", daemon=True)

    def _loop(self) -> None:
        while not self._stop.wait(self.interval_s):
            if not (self.run_dir / "run.json").is_file():
                continue  # the runner has not written the run's identity yet
            try:
                pack_handover(self.run_dir, self.archive)
                self.packed += 1
            except (OSError, EOFError, tarfile.TarError, lzma.LZMAError) as error:
                print(f"checkpoint of {self.run_dir} failed: {error}", file=sys.stderr)

    def __enter__(self) -> _Checkpoints:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


_HANDOVER_LEFT_OUT = ("run.lock", "tables", "report")
"""What a handover archive leaves out of a run directory: the sitting's lock, and the tables
and report that the next sitting assembles again from the trials."""


def pack_handover(run_dir: Path | str, archive: Path | str) -> Path:
    """``run_dir`` (its identity, manifest, trials and failures) as one xz-compressed tar file at
    ``archive``, written atomically, so that a sitting on another machine can resume it.

    Safe on a run in progress (a checkpoint, :func:`reproduce`'s ``checkpoint_minutes``): hidden
    entries (the runner's ``trials/.staging`` and the atomic writers' temporaries) are left out,
    and a file that vanishes while it is packed is skipped. What it packs is then a state the
    run could have been killed in, which the runner resumes: a trial appears in one rename, so
    it is packed whole or not at all."""
    run_dir, archive = Path(run_dir), Path(archive)
    archive.parent.mkdir(parents=True, exist_ok=True)
    tmp = archive.with_name(f".{archive.name}.{os.getpid()}-{threading.get_ident()}.tmp")
    try:
        with tarfile.open(tmp, "w:xz", preset=1) as tar:
            for top in sorted(run_dir.iterdir()):
                if top.name in _HANDOVER_LEFT_OUT or top.name.startswith("."):
                    continue
                for path in _visible_tree(top):
                    try:
                        tar.add(path, arcname=path.relative_to(run_dir).as_posix(), recursive=False)
                    except FileNotFoundError:
                        continue  # removed while packing (a failure record its rerun cleared)
        tmp.replace(archive)
    finally:
        tmp.unlink(missing_ok=True)
    return archive


def _visible_tree(top: Path) -> list[Path]:
    """``top`` and, for a directory, everything below it that is not hidden, parents first."""
    if not top.is_dir():
        return [top]
    paths = [top]
    for root, dirs, files in os.walk(top):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        base = Path(root)
        paths += [base / d for d in dirs]
        paths += [base / f for f in sorted(files) if not f.startswith(".")]
    return paths


def unpack_handover(archive: Path | str, run_dir: Path | str) -> bool:
    """Unpack a :func:`pack_handover` archive into ``run_dir`` if the run directory does not
    exist yet (an existing one is newer, or this machine's own); returns whether it did. The
    archive's members are extracted with tarfile's ``data`` filter (no links out of the
    directory, no absolute paths, no device files)."""
    archive, run_dir = Path(archive), Path(run_dir)
    if run_dir.exists() or not archive.is_file():
        return False
    staging = run_dir.with_name(f".{run_dir.name}.{os.getpid()}.unpack")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        with tarfile.open(archive, "r:xz") as tar:
            tar.extractall(staging, filter="data")
    except (tarfile.TarError, OSError, EOFError) as error:
        shutil.rmtree(staging, ignore_errors=True)
        raise RunError(f"handover archive {archive} cannot be unpacked: {error}") from None
    staging.rename(run_dir)
    return True


def _published_studies(out: Path | str) -> list[str]:
    """The studies published under ``out`` (by this sitting or an earlier one)."""
    out = Path(out)
    if not out.is_dir():
        return []
    # A dot directory is a copy being staged (or left by a killed publish), never a study.
    return sorted(
        p.name
        for p in out.iterdir()
        if p.is_dir() and not p.name.startswith(".") and (p / "run.json").is_file()
    )


def _published_and_complete(name: str, out: Path | str, runs_dir: Path) -> bool:
    """``name`` is published and its run directory, if this machine has one, is complete: a
    time limit that left it unstarted does not make it pending (which would remove its copy)."""
    if name not in _published_studies(out):
        return False
    manifest = runs_dir / name / "manifest.json"
    return not manifest.is_file() or bool(json.loads(manifest.read_text()).get("complete"))


def _run_status(run_dir: Path) -> str:
    """Where a run not resumed in this sitting stands, from its manifest."""
    manifest = json.loads((run_dir / "manifest.json").read_text())
    trials = manifest.get("trials", {})
    seeds = manifest.get("config", {}).get("num_seeds")
    status = "complete" if manifest.get("complete") else "not complete"
    return (
        f"{trials.get('done', 0)}/{trials.get('total', 0)} trials done, {status} "
        f"({seeds} seeds; not resumed in this sitting): {run_dir}"
    )


def _stage_published(run_dir: Path, target: Path, staging: Path) -> None:
    """What :func:`_copy_published` swaps in, written into ``staging``."""
    from studies.reports import write_report

    (staging / "tables").mkdir(parents=True)
    for name in PUBLISHED_FILES:
        shutil.copy2(run_dir / name, staging / name)
    for table in sorted((run_dir / "tables").glob("*.parquet")):
        shutil.copy2(table, staging / "tables" / table.name)
    try:
        write_report(run_dir, report_dir=staging / "report")
    except Exception as err:  # the tables are published either way: a report error loses none
        reason = (str(err).splitlines() or [""])[0]
        print(
            f"report of {target} not written ({type(err).__name__}: {reason}); the run's own "
            "report is copied instead (its CSV links do not resolve there)",
            file=sys.stderr,
        )
        shutil.rmtree(staging / "report", ignore_errors=True)
        if (run_dir / "report").is_dir():
            shutil.copytree(run_dir / "report", staging / "report")


def _copy_published(run_dir: Path, target: Path) -> None:
    """``run_dir``'s identity, manifest and Parquet tables into a fresh ``target``, with a report
    drawn from the run and written beside them (the run's own links its CSV tables, which are
    not published; where it cannot be written, the run's is copied and a line says so)."""
    staging = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    shutil.rmtree(staging, ignore_errors=True)
    try:
        _stage_published(run_dir, target, staging)
    except BaseException:  # interrupted while drawing the report: leave no half copy behind
        shutil.rmtree(staging, ignore_errors=True)
        raise
    # Swap in whole: a reader sees the old copy or the new one, never a mix.
    previous = target.with_name(f".{target.name}.{os.getpid()}.old")
    if target.exists():
        target.rename(previous)
    staging.rename(target)
    shutil.rmtree(previous, ignore_errors=True)


def publish(
    run_dirs: Sequence[Path | str],
    out: Path | str = DEFAULT_OUT,
    *,
    pending: Sequence[tuple[str, str]] = (),
) -> Path:
    """Copy complete runs under ``out`` and write its index page and claims README
    (``pending``: ``(study, status)`` of the reproduction's studies not finished yet; a study
    published by an earlier sitting and not among ``run_dirs`` is left as it is, unless it is
    pending, when its stale copy is removed).

    Returns:
        The README's path.

    Raises:
        studies.store.RunError: a run directory is not a complete run.
    """
    from envs.atomic import atomic_write_text
    from studies.reports import write_index, write_report
    from studies.reports.claims import claims_markdown
    from studies.store import load_run

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for run_dir in map(Path, run_dirs):
        run = load_run(run_dir)
        if not run.complete:
            raise RunError(f"{run_dir} is not complete: finish it before publishing")
        if not (run_dir / "report" / "index.html").is_file():
            write_report(run_dir)
        target = out / run.manifest["study"]
        _copy_published(run_dir, target)
        runs.append(load_run(target))
    for name, _ in pending:
        # A pending study's earlier copy is of a config or a run that is being redone.
        shutil.rmtree(out / name, ignore_errors=True)
    named = {run.manifest["study"] for run in runs}
    for name in _published_studies(out):
        if name not in named and name not in dict(pending):
            runs.append(load_run(out / name))
    write_index(out, out / "index.html")
    readme = out / "README.md"
    atomic_write_text(readme, claims_markdown(runs, base=out, pending=pending))
    return readme
