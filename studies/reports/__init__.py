"""HTML reports of study runs, and the index page of all runs.

* :func:`write_report` (``python -m studies report RUN_DIR``): ``RUN_DIR/report/index.html``,
  one self-contained page, and every figure as PNG and SVG under ``RUN_DIR/report/figures/``;
* :func:`write_index` (``python -m studies index``): ``reports/index.html``, every run under
  ``reports/runs`` with its headline numbers;
* :func:`report_after_sitting`: what the runner calls when a sitting ends (both of the above).

A study's own sections come from its module in :mod:`studies.reports.sections`, built from
:class:`Section`, :class:`Statistic`, :class:`Table` and :class:`Figure`.
"""

from __future__ import annotations

from pathlib import Path

from studies.reports.index import DEFAULT_RUNS_DIR, write_index
from studies.reports.model import Figure, Section, Statistic, Table
from studies.reports.render import write_report

__all__ = [
    "DEFAULT_RUNS_DIR",
    "Figure",
    "Section",
    "Statistic",
    "Table",
    "report_after_sitting",
    "write_index",
    "write_report",
]


def report_after_sitting(run_dir: Path | str) -> Path:
    """Write the run's report and, for a run directly under ``reports/runs``, the index page.

    Returns:
        The report page's path.
    """
    run_dir = Path(run_dir)
    page = write_report(run_dir)
    if run_dir.resolve().parent == DEFAULT_RUNS_DIR.resolve():
        write_index(run_dir.parent)
    return page
