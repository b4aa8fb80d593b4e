"""Figures for the reports: seaborn's look, built without pyplot, saved as PNG and SVG.

Figures are ``matplotlib.figure.Figure`` objects made directly (not through ``pyplot``), so
drawing a report neither needs a display nor changes the backend or the global style of the
process that asked for it (a notebook keeps its own); the style applies only inside
:func:`figure_style`, which the renderer wraps around a study's report hook and the saving.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import matplotlib as mpl
import seaborn as sns
from matplotlib.figure import Figure

__all__ = ["PNG_DPI", "figure_bytes", "figure_style", "new_figure"]

PNG_DPI = 110
"""Resolution of the PNG files and of the images embedded in the HTML (sharp at page width
without making the page heavy)."""

# SVG element ids are random unless salted; a fixed salt and no date make a figure's SVG the same
# bytes whenever the same data are drawn, so reports of identical runs do not differ.
_SAVE_RC = {"svg.hashsalt": "unsure", "svg.fonttype": "path"}


@contextmanager
def figure_style() -> Iterator[None]:
    """seaborn's ``whitegrid`` style and ``notebook`` context, for figures made inside."""
    rc = {**sns.axes_style("whitegrid"), **sns.plotting_context("notebook"), **_SAVE_RC}
    with mpl.rc_context(rc):
        yield


def new_figure(width: float = 6.4, height: float = 4.0, **subplots: Any) -> tuple[Figure, Any]:
    """A figure of ``width x height`` inches with ``fig.subplots(**subplots)``'s axes.

    Returns:
        ``(figure, axes)``: one axes object, or an array of them when ``nrows``/``ncols`` ask.
    """
    figure = Figure(figsize=(width, height), layout="constrained")
    return figure, figure.subplots(**subplots)


def figure_bytes(figure: Figure, fmt: str) -> bytes:
    """``figure`` as PNG or SVG bytes, without a timestamp (identical data, identical bytes)."""
    if fmt not in ("png", "svg"):
        raise ValueError(f"figure format must be 'png' or 'svg', got {fmt!r}")
    metadata = {"Date": None} if fmt == "svg" else {"Software": None}
    buffer = io.BytesIO()
    with mpl.rc_context(_SAVE_RC):
        figure.savefig(buffer, format=fmt, dpi=PNG_DPI, metadata=metadata)
    return buffer.getvalue()
