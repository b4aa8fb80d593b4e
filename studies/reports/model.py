"""What a report section is made of: prose, headline statistics, tables and figures.

A study's report hook (:mod:`studies.reports.sections`) returns :class:`Section` s built from these
parts; the renderer turns them into HTML through the Jinja templates under ``studies/templates/``
and saves every figure as PNG and SVG. Nothing here writes HTML.
"""

from __future__ import annotations

import math
import numbers
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["Figure", "Section", "Statistic", "Table", "format_value"]

_NAME = re.compile(r"[a-z0-9][a-z0-9_-]*")


@dataclass(frozen=True)
class Statistic:
    """A headline number with its confidence interval.

    Attributes:
        label: what the number is, in words.
        value: the point estimate.
        low: lower end of the interval (``None`` when there is none, e.g. one trial).
        high: upper end of the interval.
        unit: the value's unit (``""`` if none).
        detail: how the interval was computed (level, method, what was resampled).
    """

    label: str
    value: float
    low: float | None = None
    high: float | None = None
    unit: str = ""
    detail: str = ""

    def __post_init__(self) -> None:
        if (self.low is None) != (self.high is None):
            raise ValueError(f"statistic {self.label!r}: give both ends of the interval or none")

    @property
    def text(self) -> str:
        """``value [low, high] unit`` as plain text (the index page shows this)."""
        interval = (
            "" if self.low is None else f" [{format_value(self.low)}, {format_value(self.high)}]"
        )
        unit = f" {self.unit}" if self.unit else ""
        return f"{format_value(self.value)}{interval}{unit}"


@dataclass(frozen=True)
class Table:
    """A DataFrame shown as an HTML table.

    Attributes:
        title: heading above the table.
        frame: the rows to show (all of them, up to ``max_rows``).
        caption: what one row is.
        max_rows: rows shown at most; the rest are counted below the table.
    """

    title: str
    frame: pd.DataFrame
    caption: str = ""
    max_rows: int = 50


@dataclass(frozen=True)
class Figure:
    """A matplotlib figure; the renderer saves it as PNG and SVG and embeds the PNG.

    Attributes:
        name: file-name stem (lower case, digits, ``-`` and ``_``), unique within its section.
        figure: a ``matplotlib.figure.Figure`` (built without pyplot; see
            :func:`studies.reports.figures.new_figure`).
        caption: what the figure shows and how to read it.
    """

    name: str
    figure: Any
    caption: str = ""

    def __post_init__(self) -> None:
        if not _NAME.fullmatch(self.name):
            raise ValueError(
                f"figure name {self.name!r}: use lower-case letters, digits, '-' and '_'"
            )


@dataclass(frozen=True)
class Section:
    """One part of a study's report.

    Attributes:
        title: the section's heading (its anchor and figure-file prefix derive from it).
        prose: paragraphs of plain text (escaped when rendered): what was asked and how.
        statistics: headline numbers with their intervals.
        tables: tables, after the statistics.
        figures: figures, after the tables.
        notes: short remarks shown as a highlighted box (a missing table, too few trials).
    """

    title: str
    prose: tuple[str, ...] = ()
    statistics: tuple[Statistic, ...] = ()
    tables: tuple[Table, ...] = ()
    figures: tuple[Figure, ...] = ()
    notes: tuple[str, ...] = field(default=())

    @property
    def slug(self) -> str:
        """The title as an anchor and file-name prefix (``"Error by d"`` -> ``error-by-d``)."""
        return re.sub(r"[^a-z0-9]+", "-", self.title.lower()).strip("-") or "section"


def format_value(value: Any) -> str:
    """A table cell or statistic as text: integers with thousands separators, floats to 4
    significant digits (scientific outside ``[1e-3, 1e5)``), missing values as an en dash."""
    if value is None or value is pd.NA:
        return "–"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, numbers.Integral):
        return f"{int(value):,}"
    if isinstance(value, numbers.Real):
        number = float(value)
        if math.isnan(number):
            return "–"
        if number == 0 or not math.isfinite(number) or 1e-3 <= abs(number) < 1e5:
            return f"{number:.4g}"
        return f"{number:.3e}"
    return str(value)
