"""The index page of every run under a runs directory (``reports/index.html`` by default).

One row per run: study, profile, state, date, commit (and whether the tree was dirty), machine,
trial counts, the study's headline numbers and a link to the run's report. It is rebuilt from the
run directories each time, so it never lists a run that is gone; a directory it cannot read is
listed with the reason.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from filelock import FileLock

from envs.atomic import atomic_write_text
from studies.reports.render import REPORT_DIR, describe_commit, describe_machine, render_template
from studies.reports.sections import study_headline
from studies.store import RunError, RunStore, load_run

__all__ = ["DEFAULT_RUNS_DIR", "default_index_path", "index_rows", "write_index"]

DEFAULT_RUNS_DIR = Path("reports") / "runs"
"""Where runs go by default (:func:`studies.runner.default_run_dir`), relative to the working
directory."""

LOCK_NAME = ".index.lock"


def default_index_path(runs_dir: Path | str) -> Path:
    """``index.html`` beside the runs directory: ``reports/runs`` -> ``reports/index.html``."""
    return Path(runs_dir).parent / "index.html"


def _row(path: Path, index_dir: Path) -> dict[str, Any]:
    report = path / REPORT_DIR / "index.html"
    row: dict[str, Any] = {
        "name": path.name,
        "report": Path(os.path.relpath(report.resolve(), index_dir.resolve())).as_posix()
        if report.is_file()
        else None,
        "error": None,
    }
    try:
        run = load_run(path)
    except RunError as err:
        try:
            identity = RunStore(path).read_identity()
        except RunError:
            identity = {}
        return {
            **row,
            "study": identity.get("study", "?"),
            "profile": identity.get("profile", "?"),
            "error": str(err),
            "finished": None,
        }
    manifest = run.manifest
    trials = manifest.get("trials", {})
    return {
        **row,
        "study": manifest["study"],
        "profile": manifest.get("profile"),
        "complete": run.complete,
        "finished": manifest.get("finished"),
        "commit": describe_commit(manifest.get("git")),
        "machine": describe_machine(manifest.get("machine")),
        "trials": trials,
        "headline": study_headline(run),
    }


def index_rows(runs_dir: Path | str, index_dir: Path | str) -> list[dict[str, Any]]:
    """A row per run directory under ``runs_dir``, newest first (unreadable ones last); report
    links are relative to ``index_dir``."""
    runs_dir, index_dir = Path(runs_dir), Path(index_dir)
    # A dot directory is a copy being staged, or one a killed publish left: not a run.
    paths = sorted(
        p
        for p in runs_dir.iterdir()
        if p.is_dir() and not p.name.startswith(".") and (p / "run.json").is_file()
    )
    rows = [_row(p, index_dir) for p in paths]
    rows.sort(key=lambda r: (r["finished"] is not None, r["finished"] or ""), reverse=True)
    return rows


def write_index(runs_dir: Path | str = DEFAULT_RUNS_DIR, out: Path | str | None = None) -> Path:
    """Write the index page of the runs under ``runs_dir``; returns its path.

    Writers take a lock in the runs directory, so when two runs finish together the last page
    written lists both.

    Raises:
        FileNotFoundError: ``runs_dir`` is not a directory.
    """
    runs_dir = Path(runs_dir)
    if not runs_dir.is_dir():
        raise FileNotFoundError(f"{runs_dir} is not a directory")
    out = Path(out) if out is not None else default_index_path(runs_dir)
    with FileLock(str(runs_dir / LOCK_NAME)):
        rows = index_rows(runs_dir, out.parent)
        atomic_write_text(out, render_template("index.html", runs=rows, runs_dir=str(runs_dir)))
    return out
