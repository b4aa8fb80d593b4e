"""Interval estimates for headline numbers."""

from __future__ import annotations

import numpy as np

__all__ = ["bootstrap_mean_ci"]


def bootstrap_mean_ci(
    values: np.ndarray,
    *,
    level: float = 0.95,
    num_resamples: int = 4000,
    seed: int = 0,
) -> tuple[float, float | None, float | None]:
    """The mean of ``values`` and a percentile-bootstrap interval of it.

    Seeded, so a report shows the same interval every time it is drawn from the same tables.

    Args:
        values: ``N`` finite numbers (one per independent trial).
        level: the interval's coverage.
        num_resamples: bootstrap resamples.
        seed: the resampling seed.

    Returns:
        ``(mean, low, high)``; ``low`` and ``high`` are ``None`` below two values, where a
        resampled mean says nothing about the spread.
    """
    values = np.asarray(values, dtype=float).ravel()
    if values.size == 0:
        raise ValueError("bootstrap_mean_ci needs at least one value")
    if not np.isfinite(values).all():
        raise ValueError("bootstrap_mean_ci needs finite values")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    mean = float(values.mean())
    if values.size < 2:
        return mean, None, None
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, values.size, size=(num_resamples, values.size))].mean(axis=1)
    low, high = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return mean, float(low), float(high)
