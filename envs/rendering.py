"""A tiny NumPy rasteriser for the ``rgb_array`` frames of the NumPy envs.

The sliding block and the Furuta pendulum draw a handful of rectangles, thick segments and discs;
doing that in NumPy needs no display, no GL and no matplotlib figure per frame, and costs nothing
unless ``render()`` is called. Coordinates are pixels, ``(x, y)`` with ``y`` pointing down;
shapes are clipped to the frame. Edges are hard (no anti-aliasing), which is enough for a
filmstrip.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Canvas", "check_render_mode"]

RENDER_MODES = ("rgb_array",)


def check_render_mode(owner: str, render_mode: str | None) -> str | None:
    """``render_mode`` if it is ``None`` or one of :data:`RENDER_MODES`, else a ``ValueError``."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(
            f"{owner}: unknown render_mode {render_mode!r}; supported: None or "
            + ", ".join(repr(mode) for mode in RENDER_MODES)
        )
    return render_mode


class Canvas:
    """An ``H x W x 3`` uint8 frame with filled primitives drawn onto it in place."""

    def __init__(self, height: int, width: int, background: tuple[int, int, int]) -> None:
        self.height, self.width = int(height), int(width)
        self.frame = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self.frame[:] = background

    def _window(self, x0: float, y0: float, x1: float, y1: float):
        """Integer pixel ranges covering ``[x0, x1] x [y0, y1]``, clipped (``None`` if empty)."""
        i0, i1 = max(int(np.floor(y0)), 0), min(int(np.ceil(y1)) + 1, self.height)
        j0, j1 = max(int(np.floor(x0)), 0), min(int(np.ceil(x1)) + 1, self.width)
        if i0 >= i1 or j0 >= j1:
            return None
        return i0, i1, j0, j1

    def rectangle(
        self, x0: float, y0: float, x1: float, y1: float, color: tuple[int, int, int]
    ) -> None:
        """Fill the axis-aligned rectangle with corners ``(x0, y0)`` and ``(x1, y1)``."""
        x0, x1 = sorted((x0, x1))
        y0, y1 = sorted((y0, y1))
        window = self._window(x0, y0, x1 - 1, y1 - 1)
        if window is not None:
            i0, i1, j0, j1 = window
            self.frame[i0:i1, j0:j1] = color

    def segment(
        self,
        start: tuple[float, float],
        end: tuple[float, float],
        thickness: float,
        color: tuple[int, int, int],
    ) -> None:
        """A segment ``thickness`` pixels wide with round ends."""
        (ax, ay), (bx, by) = start, end
        half = thickness / 2.0
        window = self._window(
            min(ax, bx) - half, min(ay, by) - half, max(ax, bx) + half, max(ay, by) + half
        )
        if window is None:
            return
        i0, i1, j0, j1 = window
        py, px = np.mgrid[i0:i1, j0:j1].astype(np.float64) + 0.5  # pixel centres
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        if length2 > 0:
            t = np.clip(((px - ax) * dx + (py - ay) * dy) / length2, 0.0, 1.0)
        else:
            t = np.zeros_like(px)
        inside = (px - ax - t * dx) ** 2 + (py - ay - t * dy) ** 2 <= half * half
        self.frame[i0:i1, j0:j1][inside] = color

    def disc(self, centre: tuple[float, float], radius: float, color: tuple[int, int, int]) -> None:
        """A filled disc."""
        self.segment(centre, centre, 2.0 * radius, color)
