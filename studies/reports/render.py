"""A run's HTML report: one self-contained page beside the run's tables, and its figures.

:func:`write_report` reads a run directory (:func:`studies.store.load_run`) and writes::

    RUN/report/index.html          the page: every figure embedded as a base64 PNG, the style
                                   inline, no script and no external resource (opens offline)
    RUN/report/figures/*.png|.svg  every figure as PNG and SVG

The page holds the study's own sections (:mod:`studies.reports.sections`) and, for every run,
the generic parts: the trial counts and failures, every table (first rows, row count, a link to
its CSV), and the manifest (config with each field's documentation, provenance, engine,
sittings, trial times). The HTML comes from the Jinja templates under ``studies/templates/``.
"""

from __future__ import annotations

import base64
import json
import statistics
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import pandas as pd
from jinja2 import Environment, FileSystemLoader, StrictUndefined

from envs.atomic import atomic_write, atomic_write_text
from studies.reports.figures import figure_bytes, figure_style
from studies.reports.model import Section, format_value
from studies.reports.sections import study_sections
from studies.store import RunResult, load_run

__all__ = ["FIGURES_DIR", "REPORT_DIR", "TEMPLATES_DIR", "render_template", "write_report"]

REPORT_DIR = "report"
"""The report's directory inside a run directory."""

FIGURES_DIR = "figures"
"""The figures' directory inside the report directory."""

TEMPLATES_DIR = Path(__file__).resolve().parents[1] / "templates"

TABLE_PREVIEW_ROWS = 10
"""Rows of each run table shown on the page (the CSV holds them all)."""

LOG_TAIL_LINES = 25
"""Last lines of a failed trial's traceback shown on the page (the log holds it all)."""


def _environment() -> Environment:
    environment = Environment(
        loader=FileSystemLoader(TEMPLATES_DIR),
        autoescape=True,
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    environment.filters["value"] = format_value
    environment.filters["when"] = format_time
    return environment


def render_template(name: str, **context: Any) -> str:
    """Render ``studies/templates/NAME`` with ``context`` (autoescaped, undefined names fail)."""
    return _environment().get_template(name).render(**context)


def format_time(text: str | None) -> str:
    """An ISO 8601 time from the manifest as ``2026-12-17 17:03 UTC`` (``–`` if absent)."""
    if not text:
        return "–"
    try:
        moment = datetime.fromisoformat(text)
    except ValueError:
        return text
    zone = moment.tzname() or ""
    return moment.strftime("%Y-%m-%d %H:%M") + (f" {zone}" if zone else "")


def describe_commit(git: Mapping[str, Any] | None) -> dict[str, Any]:
    """``{"short", "full", "dirty"}`` of the manifest's git record (``short`` is ``unknown``
    outside a git checkout)."""
    commit = (git or {}).get("commit")
    return {
        "short": commit[:10] if commit else "unknown",
        "full": commit or "",
        "dirty": bool((git or {}).get("dirty")),
    }


def describe_machine(machine: Mapping[str, Any] | None) -> str:
    """``CPU model, N cores, M GB`` from the manifest's machine record."""
    machine = machine or {}
    parts = [str(machine.get("cpu_model") or "unknown CPU")]
    if machine.get("cpus_usable"):
        parts.append(f"{machine['cpus_usable']} of {machine.get('cpu_count')} cores")
    if machine.get("memory_gb"):
        parts.append(f"{machine['memory_gb']} GB")
    return ", ".join(parts)


def _table_view(
    frame: pd.DataFrame, max_rows: int, headers: Mapping[str, tuple[str, str]] | None = None
) -> dict[str, Any]:
    """Cells as text, for the ``table`` macro; ``headers`` maps a column to (label, tooltip)."""
    headers = headers or {}
    columns = [
        {
            "label": headers.get(name, (name, ""))[0],
            "title": headers.get(name, (name, ""))[1],
            "numeric": pd.api.types.is_numeric_dtype(frame[name])
            and not pd.api.types.is_bool_dtype(frame[name]),
        }
        for name in frame.columns
    ]
    shown = frame.head(max_rows)
    rows = [[format_value(v) for v in row] for row in shown.itertuples(index=False, name=None)]
    return {"columns": columns, "rows": rows, "total": len(frame), "shown": len(shown)}


def _section_view(section: Section, figures_dir: Path, written: set[str]) -> dict[str, Any]:
    figures = []
    for figure in section.figures:
        stem = f"{section.slug}-{figure.name}"
        if stem in written:
            raise ValueError(f"two figures of the report are named {stem!r}")
        written.add(stem)
        png = figure_bytes(figure.figure, "png")
        # The PNG's draw has laid the figure out; the SVG keeps that layout instead of solving
        # it again (constrained layout is most of a many-panel figure's saving time).
        figure.figure.set_layout_engine("none")
        svg = figure_bytes(figure.figure, "svg")
        for suffix, data in ((".png", png), (".svg", svg)):
            atomic_write(
                figures_dir / f"{stem}{suffix}", lambda tmp, d=data: Path(tmp).write_bytes(d)
            )
        figures.append(
            {
                "stem": stem,
                "caption": figure.caption,
                "data": base64.b64encode(png).decode("ascii"),
                "png": f"{FIGURES_DIR}/{stem}.png",
                "svg": f"{FIGURES_DIR}/{stem}.svg",
            }
        )
    return {
        "title": section.title,
        "slug": section.slug,
        "prose": section.prose,
        "notes": section.notes,
        "statistics": section.statistics,
        "tables": [
            {
                "title": table.title,
                "caption": table.caption,
                "view": _table_view(table.frame, table.max_rows),
            }
            for table in section.tables
        ],
        "figures": figures,
    }


def _config_rows(run: RunResult, study: Any) -> list[dict[str, Any]]:
    from studies.config import field_docs

    docs = field_docs(study.config_class) if study is not None else {}
    axes = set(run.manifest.get("axes", []))
    rows = []
    for name, value in run.manifest["config"].items():
        text = value if isinstance(value, str) else json.dumps(value)
        # Field docstrings mark code with reST's double backticks; the page shows plain text.
        doc = docs.get(name, "").replace("``", "")
        rows.append({"name": name, "value": text, "doc": doc, "axis": name in axes})
    return rows


def _stage_times(records: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per stage: finished trials, total / median / longest wall time, largest worker RSS."""
    by_stage: dict[str, list[Mapping[str, Any]]] = {}
    for tid, record in records.items():
        by_stage.setdefault(tid.split("/", 1)[0], []).append(record)
    rows = []
    for stage, stage_records in by_stage.items():
        times = [float(r.get("wall_time_s") or 0.0) for r in stage_records]
        memory = [
            float(r["worker_peak_rss_mb"]) for r in stage_records if r.get("worker_peak_rss_mb")
        ]
        rows.append(
            {
                "stage": stage,
                "trials": len(times),
                "total_s": sum(times),
                "median_s": statistics.median(times),
                "max_s": max(times),
                "max_rss_mb": max(memory) if memory else None,
            }
        )
    return rows


def _failures(run: RunResult, page_root: Path) -> list[dict[str, Any]]:
    """The failed trials with their log's tail (read from the run) and a link to the log where
    ``page_root`` (the directory above the page's ``report/``) holds it."""
    failures = []
    for tid, error in sorted(run.manifest.get("failed_trials", {}).items()):
        log = run.path / "logs" / f"{tid}.log"
        try:
            lines = log.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            lines = []
        failures.append(
            {
                "tid": tid,
                "error": error or "unknown error",
                "log": f"../logs/{tid}.log" if (page_root / "logs" / f"{tid}.log").is_file() else None,
                "tail": "\n".join(lines[-LOG_TAIL_LINES:]),
            }
        )
    return failures


def _run_tables(run: RunResult, study: Any, tables_dir: Path) -> list[dict[str, Any]]:
    """The tables' previews, each with links to its files in ``tables_dir`` (the page's
    ``../tables``) that exist there."""
    views = []
    for name, frame in run.tables.items():
        schema = study.schema(name) if study is not None else None
        headers = {}
        if schema is not None:
            for column in schema.columns:
                label = f"{column.name} ({column.unit})" if column.unit else column.name
                headers[column.name] = (label, column.description)
        csv = tables_dir / f"{name}.csv"
        parquet = tables_dir / f"{name}.parquet"
        views.append(
            {
                "name": name,
                "description": schema.description if schema is not None else "",
                "csv": f"../tables/{name}.csv" if csv.is_file() else None,
                "parquet": f"../tables/{name}.parquet" if parquet.is_file() else None,
                "view": _table_view(frame, TABLE_PREVIEW_ROWS, headers),
            }
        )
    return views


def report_context(
    run: RunResult, sections: Sequence[dict[str, Any]], *, page_root: Path | None = None
) -> dict[str, Any]:
    """Everything ``report.html`` shows, from the run and its rendered sections; the links to
    tables and logs point at the files under ``page_root`` (the directory that holds the page's
    ``report/``; default: the run's)."""
    from studies.registry import STUDIES, get_study

    manifest = run.manifest
    name = manifest["study"]
    study = get_study(name) if name in STUDIES else None
    trials = manifest.get("trials", {})
    return {
        "study": name,
        "description": STUDIES.get(name, ("", ""))[1],
        "profile": manifest.get("profile"),
        "complete": run.complete,
        "trials": trials,
        "pending": max(trials.get("total", 0) - trials.get("done", 0) - trials.get("failed", 0), 0),
        "started": manifest.get("started"),
        "finished": manifest.get("finished"),
        "commit": describe_commit(manifest.get("git")),
        "machine": describe_machine(manifest.get("machine")),
        "machine_record": manifest.get("machine", {}),
        "engine": {
            "name": manifest.get("engine"),
            "workers": manifest.get("workers"),
            "cluster": manifest.get("cluster"),
        },
        "seed": manifest.get("seed"),
        "config_hash": manifest.get("config_hash"),
        "config": _config_rows(run, study),
        "packages": manifest.get("packages", {}),
        "sittings": manifest.get("sittings", []),
        "stage_times": _stage_times(manifest.get("trial_records", {})),
        "memory_note": manifest.get("memory_note", ""),
        "failures": _failures(run, page_root or run.path),
        "tables": _run_tables(run, study, (page_root or run.path) / "tables"),
        "sections": sections,
        "run_dir": run.path.name,
    }


def write_report(run_dir: Path | str, *, report_dir: Path | str | None = None) -> Path:
    """Write ``RUN_DIR/report/index.html`` and its figures; returns the page's path.

    ``report_dir`` writes them elsewhere (a published copy's ``report/``, beside its own
    ``tables/``, which the page's table links then point at), still drawn from ``run_dir``,
    whose trials hold what some figures need. Figures of an earlier report that this one no
    longer draws are removed, so the figures directory always matches the page.

    Raises:
        studies.store.RunError: ``run_dir`` is not a readable run.
    """
    run = load_run(run_dir)
    report_dir = run.path / REPORT_DIR if report_dir is None else Path(report_dir)
    figures_dir = report_dir / FIGURES_DIR
    written: set[str] = set()
    with figure_style():
        sections = [_section_view(s, figures_dir, written) for s in study_sections(run)]
    page = report_dir / "index.html"
    context = report_context(run, sections, page_root=report_dir.parent)
    atomic_write_text(page, render_template("report.html", **context))
    if figures_dir.is_dir():
        for path in figures_dir.iterdir():
            if path.suffix in (".png", ".svg") and path.stem not in written:
                path.unlink()
    return page
