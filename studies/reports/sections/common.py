"""What every study's report module reads its tables with: a table or an empty frame, a finite
number or ``None``, a column's value with its interval, and that triple as text."""

from __future__ import annotations

import math

import pandas as pd

from studies.store import RunResult

__all__ = ["finite_number", "format_interval", "interval", "table"]


def table(run: RunResult, name: str) -> pd.DataFrame:
    """The run's table ``name``, or an empty frame when the run lacks it (incomplete runs)."""
    frame = run.tables.get(name)
    return frame if frame is not None else pd.DataFrame()


def finite_number(value: object) -> float | None:
    """A finite float, or ``None`` for a missing or non-finite value."""
    if value is None or value is pd.NA:
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def interval(row: pd.Series, column: str) -> tuple[float | None, float | None, float | None]:
    """``(value, low, high)`` of ``column`` and its ``_low`` / ``_high`` columns; the interval is
    ``None, None`` unless both ends are finite."""
    value = finite_number(row.get(column))
    low, high = finite_number(row.get(f"{column}_low")), finite_number(row.get(f"{column}_high"))
    if low is None or high is None:
        low = high = None
    return value, low, high


def format_interval(
    value: float | None, low: float | None = None, high: float | None = None
) -> str:
    """``value [low, high]`` to two decimals (``n/a`` without a value)."""
    if value is None:
        return "n/a"
    text = f"{value:.2f}"
    return text if low is None else f"{text} [{low:.2f}, {high:.2f}]"
