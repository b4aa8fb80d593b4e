"""The run of ``python -m benchmarks``: every chosen section, the machine record, one summary.

:func:`run_suite` records the machine (:func:`benchmarks.machine.describe_machine` at the start,
:func:`benchmarks.machine.finish_machine` at the end), runs the sections, keeps going past a
failing one and refuses NaN or inf in the summary, so the JSON is strict.
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from benchmarks.machine import describe_machine, finish_machine
from benchmarks.sections import run_section
from benchmarks.suite_config import REPO_ROOT, BenchmarkSuiteConfig
from benchmarks.summary_table import collect_rows

__all__ = ["check_finite", "default_output", "format_run_header", "run_suite"]


def check_finite(value: Any, path: str = "") -> None:
    """``ValueError`` naming the first NaN or inf in a JSON-ready structure."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"summary: {path or 'value'} is {value}")
    if isinstance(value, dict):
        for key, item in value.items():
            check_finite(item, f"{path}.{key}" if path else str(key))
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            check_finite(item, f"{path}[{i}]")


def run_suite(
    config: BenchmarkSuiteConfig,
    *,
    note: str | None = None,
    command: str | None = None,
    verbose: bool = False,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the sections of ``config``; returns the summary (machine, sections, table rows).

    A section that raises is recorded with its error and the others still run.
    """
    import torch

    log = log or (lambda message: print(message, file=sys.stderr, flush=True))
    torch.set_num_threads(1)  # every benchmark also sets it; recorded in the machine block
    started = time.perf_counter()
    machine = describe_machine()
    if note:
        machine["note"] = note
    sections: dict[str, dict[str, Any]] = {}
    for name in config.sections:
        log(f"[{datetime.now(UTC):%H:%M:%S}] {name} ...")
        section_start = time.perf_counter()
        captured = io.StringIO()
        try:
            with contextlib.redirect_stdout(sys.stdout if verbose else captured):
                result = run_section(name, config, log)
            sections[name] = {"result": result}
        except Exception as err:  # recorded; the other sections still run
            sections[name] = {"error": f"{type(err).__name__}: {err}"}
            log(traceback.format_exc())
        sections[name]["wall_time_s"] = time.perf_counter() - section_start
        log(f"[{datetime.now(UTC):%H:%M:%S}] {name} done in {sections[name]['wall_time_s']:.0f} s")
    finish_machine(machine)
    rows = collect_rows(sections)
    summary = {
        "suite": "unsure benchmarks",
        "mode": config.mode,
        "command": command,
        "machine": machine,
        "config": asdict(config),
        "wall_time_s": time.perf_counter() - started,
        "sections": sections,
        "figures": [asdict(row) for row in rows],
        "failed_sections": [name for name, entry in sections.items() if "error" in entry],
    }
    check_finite(summary)
    return summary


def format_run_header(summary: dict[str, Any]) -> str:
    """One line: mode, duration, machine, load, git state, date and the note."""
    machine = summary["machine"]
    return (
        f"unsure benchmarks, {summary['mode']} mode ({summary['wall_time_s'] / 60:.1f} min, "
        f"{machine['date_utc']}): {machine['cpu_model']}, {machine['cpu_count']} cores, torch "
        f"{machine['versions']['torch']} with {machine['torch_threads']} thread(s), load average "
        f"{machine['load_average_at_start'][0]:.2f} at start, "
        f"{machine['load_average_at_end'][0]:.2f} at end, git {str(machine['git_sha'])[:10]}"
        + (" (tracked changes)" if machine["git_tracked_changes"] else "")
        + (f"; note: {machine['note']}" if machine.get("note") else "")
    )


def default_output(mode: str) -> Path:
    name = "summary.json" if mode == "full" else f"summary_{mode}.json"
    return REPO_ROOT / "benchmarks" / "results" / name
