"""Fitting, kept outside the models and dispatched on the policy type (BoTorch's ``fit`` idea).

``fit(policy, inputs, targets, config=..., seed=...)`` finds the routine registered for the
policy's class (``@fit.register(SomePolicy)`` in the backend's module) and returns a
:class:`FitResult`. Every routine validates the data, fits the policy's normalisers, trains in
place, shows progress for long fits and raises :class:`NonFiniteLossError` as soon as the loss
stops being finite.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import singledispatch
from typing import Any

import numpy as np
from torch import Tensor
from tqdm.auto import tqdm

__all__ = [
    "FitResult",
    "LossMonitor",
    "NonFiniteLossError",
    "fit",
    "late_improvement",
    "loss_curve",
]


class NonFiniteLossError(RuntimeError):
    """The training loss became NaN or infinite; the fit was stopped."""


@dataclass(frozen=True)
class FitResult:
    """What a fit did.

    Attributes:
        method: short name of the routine, e.g. ``"svi"``, ``"exact-mll"``.
        num_steps: optimiser steps taken.
        losses: the loss after every step (for SVI: the minibatch ELBO loss per datum).
        wall_time_s: wall-clock seconds of the whole fit.
        details: routine-specific facts worth recording (GP solver, jitter, final noise, ...).
    """

    method: str
    num_steps: int
    losses: tuple[float, ...]
    wall_time_s: float
    details: Mapping[str, Any] = field(default_factory=dict)

    @property
    def final_loss(self) -> float:
        return self.losses[-1] if self.losses else math.nan


def loss_curve(losses: Any, num_points: int = 50) -> tuple[list[int], list[float]]:
    """A fit's loss curve in at most ``num_points`` points, for tables and plots.

    The steps are split into ``num_points`` consecutive bins of (nearly) equal length; each
    point is a bin's mean loss at its last step (1-based), so minibatch noise averages out
    while the curve keeps its shape. Fewer steps than points: every step is a point.

    Returns:
        ``(steps, losses)``, two lists of the same length (empty for a fit without steps).
    """
    values = np.asarray(losses, dtype=float)
    if values.size == 0:
        return [], []
    bins = np.array_split(np.arange(values.size), min(int(num_points), values.size))
    return [int(b[-1]) + 1 for b in bins], [float(values[b].mean()) for b in bins]


def late_improvement(losses: Any) -> float | None:
    """How far a fit still was from converged when it stopped: the mean loss of its fourth
    fifth of steps minus that of its last fifth, as a share of the first fifth's minus the last
    fifth's (what the whole fit gained).

    Near 0: the last fifth of the budget bought nothing more (converged at this budget); 0.2 or
    more: the loss was still falling about as fast as on average. ``None`` where it is not
    defined: fewer than five steps, or a fit whose loss did not fall (a loss that rose
    overall is worth a look, not a number).
    """
    values = np.asarray(losses, dtype=float)
    if values.size < 5 or not np.isfinite(values).all():
        return None
    fifths = [part.mean() for part in np.array_split(values, 5)]
    gained = fifths[0] - fifths[4]
    if not gained > 0:
        return None
    return float((fifths[3] - fifths[4]) / gained)


@singledispatch
def fit(
    policy: Any,
    inputs: Tensor | np.ndarray,
    targets: Tensor | np.ndarray,
    *,
    config: Any = None,
    seed: int = 0,
    progress: bool | None = None,
) -> FitResult:
    """Fit ``policy`` in place to `N x D` raw inputs and `N x A` raw targets.

    Args:
        policy: any policy with a registered fitting routine.
        inputs: `N x D` raw windows.
        targets: `N x A` raw actions.
        config: the routine's frozen config dataclass (``None``: its defaults).
        seed: seeds every random choice of the fit (initialisation, minibatches, MC draws).
        progress: show a progress bar; ``None`` shows one only for long fits on a terminal.

    Returns:
        A :class:`FitResult`.
    """
    raise TypeError(f"fit: no fitting routine is registered for {type(policy).__name__}")


class LossMonitor:
    """Progress bar and finiteness guard for a training loop.

    Args:
        num_steps: planned number of steps (for the bar).
        description: the bar's label.
        progress: ``True``/``False`` forces the bar on/off; ``None`` shows it only for fits of
            at least ``min_steps_for_bar`` steps when stderr is a terminal.
    """

    def __init__(
        self,
        num_steps: int,
        description: str,
        *,
        progress: bool | None = None,
        min_steps_for_bar: int = 2000,
    ) -> None:
        if progress is None:
            progress = num_steps >= min_steps_for_bar and sys.stderr.isatty()
        self._bar = tqdm(total=num_steps, desc=description, disable=not progress, leave=False)
        self.losses: list[float] = []
        self._start = time.perf_counter()

    def update(self, loss: float) -> None:
        """Record one step's loss; raise :class:`NonFiniteLossError` if it is NaN or inf."""
        loss = float(loss)
        step = len(self.losses)
        if not math.isfinite(loss):
            self._bar.close()
            raise NonFiniteLossError(
                f"training loss became {loss} at step {step}; lower the learning rate, check the "
                "data scale, or use a smaller initial posterior scale"
            )
        self.losses.append(loss)
        self._bar.update(1)
        if step % 100 == 0:
            self._bar.set_postfix(loss=f"{loss:.4g}", refresh=False)

    def result(self, method: str, **details: Any) -> FitResult:
        """Close the bar and build the :class:`FitResult`."""
        self._bar.close()
        return FitResult(
            method=method,
            num_steps=len(self.losses),
            losses=tuple(self.losses),
            wall_time_s=time.perf_counter() - self._start,
            details=dict(details),
        )
