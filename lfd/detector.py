"""The paper's uncertainty detector: a moving average of sigma_t against a scaled threshold.

At every control step the policy reports its scalar uncertainty sigma_t (the mean over action dims
of the predictive std). The detector smooths it with a moving average over the last ``m`` steps and
declares the policy *not confident* when the smoothed value reaches ``c * Omega``, but never before
``t_start`` steps have been seen. ``Omega`` is adaptive: after every retraining it becomes the
average (the paper) or the maximum (the original code) of the policy's mean uncertainty on the
contexts trained on so far; it starts at 0, so the first context is always trained.

Conventions, matching ``Detector.py`` of the original code (Thakur et al., ICRA 2019:
https://github.com/sanjaythakur/Uncertainty-aware-Imitation-Learning-on-Multiple-Tasks-using-Bayesian-Neural-Networks):

* ``t`` counts the sigma values seen in the episode, the current one included (1-based). While
  ``t < m`` the smoothed value is the mean of the ``t`` values seen so far.
* A decision is made only when ``t >= t_start``; the paper writes ``t > t_start``, a one-step
  difference that is documented here rather than hidden.
* It fires when ``smoothed >= c * Omega`` (the original's "safe iff smoothed < c * Omega").

The same :class:`UncertaintyDetector` code runs online (one or many parallel episodes) and offline
(:func:`replay_detector` over recorded traces), so a replay with a run's own settings reproduces
its decisions bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from checks import check_choice, check_int, check_number

__all__ = [
    "DetectorConfig",
    "DetectorReplayResult",
    "OmegaRule",
    "UncertaintyDetector",
    "compute_omega",
    "replay_detector",
]

OmegaRule = Literal["mean", "max"]


@dataclass(frozen=True, kw_only=True)
class DetectorConfig:
    """Settings of the uncertainty detector."""

    c: float = 1.5
    """Threshold scale: fire when the smoothed uncertainty reaches ``c * Omega``."""
    m: int = 50
    """Moving-average window in steps."""
    t_start: int = 1
    """No decision before this many steps of the episode have been seen (1-based count)."""
    omega_rule: OmegaRule = "mean"
    """How Omega combines the trained contexts' mean uncertainties: ``"mean"`` (the paper) or
    ``"max"`` (the original code)."""

    def __post_init__(self) -> None:
        check_number("DetectorConfig", "c", self.c, positive=True)
        check_int("DetectorConfig", "m", self.m, minimum=1)
        check_int("DetectorConfig", "t_start", self.t_start, minimum=1)
        check_choice("DetectorConfig", "omega_rule", self.omega_rule, ("mean", "max"))


def compute_omega(context_uncertainties: Sequence[float], rule: OmegaRule) -> float:
    """Omega from the mean uncertainty of each trained context.

    Args:
        context_uncertainties: for every context trained on so far, the policy's mean sigma_t over
            its evaluation episode(s) on that context.
        rule: ``"mean"`` (the paper's average) or ``"max"`` (the original code).

    Returns:
        Omega; 0.0 when nothing has been trained yet (so the first context is always trained).
    """
    check_choice("compute_omega", "rule", rule, ("mean", "max"))
    values = np.asarray(context_uncertainties, dtype=np.float64)
    if values.size == 0:
        return 0.0
    if values.ndim != 1 or not np.isfinite(values).all() or (values < 0).any():
        raise ValueError(
            f"compute_omega: uncertainties must be finite, non-negative, one per context: {values}"
        )
    return float(values.mean() if rule == "mean" else values.max())


def _as_omega_array(owner: str, omega: Any, size: int, per: str) -> np.ndarray:
    """Omega as ``size`` float64 values, from a scalar or exactly ``size`` values."""
    if np.ndim(omega) == 0 and not isinstance(omega, np.ndarray):
        return np.full(size, check_number(owner, "omega", omega, minimum=0))
    try:
        given = np.asarray(omega)
        array = np.asarray(omega, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(
            f"{owner}: omega must be a number or an array of numbers, got {omega!r}"
        ) from None
    # A bool array would pass as 0.0 and 1.0; a bool is not a number (see checks).
    if given.dtype == bool:
        raise TypeError(f"{owner}: omega must be a number or an array of numbers, got {omega!r}")
    if array.ndim == 0:
        return np.full(size, float(array))
    if array.shape != (size,):
        raise ValueError(
            f"{owner}: omega must be a scalar or {size} values (one per {per}), got shape "
            f"{array.shape}"
        )
    return array.copy()


class UncertaintyDetector:
    """Online detector over ``num_episodes`` parallel episodes.

    Args:
        config: the detector settings.
        omega: the adaptive threshold Omega in force (a scalar, or one per episode).
        num_episodes: `B`, the number of parallel episodes.
    """

    def __init__(
        self, config: DetectorConfig, *, omega: float | np.ndarray, num_episodes: int = 1
    ) -> None:
        if not isinstance(config, DetectorConfig):
            raise TypeError(
                f"UncertaintyDetector: config must be a DetectorConfig, got {type(config).__name__}"
            )
        check_int("UncertaintyDetector", "num_episodes", num_episodes, minimum=1)
        omega = _as_omega_array("UncertaintyDetector", omega, num_episodes, "episode")
        if not np.isfinite(omega).all() or (omega < 0).any():
            raise ValueError(f"UncertaintyDetector: omega must be finite and >= 0, got {omega}")
        self.config = config
        self.omega = omega
        self.num_episodes = num_episodes
        self.reset()

    @property
    def threshold(self) -> np.ndarray:
        """`B` thresholds ``c * Omega``."""
        return self.config.c * self.omega

    def reset(self) -> None:
        """Start new episodes: no history, t = 0."""
        self.t = 0
        self._buffer = np.zeros((self.num_episodes, self.config.m))
        self.smoothed = np.zeros(self.num_episodes)

    def update(self, sigma: np.ndarray) -> np.ndarray:
        """Push this step's sigma_t (`B`) and return which episodes are not confident (`B` bool).

        Rows that have already stopped may be passed any finite value; callers ignore their
        decisions.
        """
        sigma = np.asarray(sigma, dtype=np.float64).reshape(-1)
        if sigma.shape != (self.num_episodes,):
            raise ValueError(
                f"UncertaintyDetector.update: expected {self.num_episodes} values, got "
                f"{sigma.shape[0]}"
            )
        if not np.isfinite(sigma).all():
            raise ValueError("UncertaintyDetector.update: sigma contains NaN or inf")
        self._buffer[:, self.t % self.config.m] = sigma
        self.t += 1
        # Unfilled slots are zeros, so this is the mean of the values seen so far while t < m.
        self.smoothed = self._buffer.sum(axis=1) / min(self.t, self.config.m)
        if self.t < self.config.t_start:
            return np.zeros(self.num_episodes, dtype=bool)
        return self.smoothed >= self.threshold


@dataclass(frozen=True)
class DetectorReplayResult:
    """Where a detector fires on recorded traces.

    Attributes:
        fire_step: `B` 0-based step index of the first firing, -1 where it never fired.
        smoothed: `B x T` smoothed uncertainty (0 after a trace's end).
        threshold: `B` thresholds ``c * Omega`` used.
    """

    fire_step: np.ndarray
    smoothed: np.ndarray
    threshold: np.ndarray

    @property
    def fired(self) -> np.ndarray:
        """`B` bool: did the detector fire at all."""
        return self.fire_step >= 0


def replay_detector(
    traces: np.ndarray,
    config: DetectorConfig,
    *,
    omega: float | np.ndarray,
    lengths: np.ndarray | None = None,
) -> DetectorReplayResult:
    """Replay the detector offline on recorded sigma_t traces, without simulating again.

    Args:
        traces: `B x T` per-step uncertainty of `B` recorded episodes (values past an episode's
            length are ignored and may be anything finite or NaN).
        config: the detector settings to evaluate (any ``c``, ``m``, ``t_start``).
        omega: Omega in force for each trace (scalar or `B`).
        lengths: `B` number of valid steps per trace (default: all ``T``).

    Returns:
        A :class:`DetectorReplayResult`; ``fire_step`` is what the online detector would have
        reported for the same sigma values, exactly (the same code runs).
    """
    try:
        traces = np.asarray(traces, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError("replay_detector: traces must be a B x T array of numbers") from None
    if traces.ndim == 1:
        traces = traces[None]
    if traces.ndim != 2:
        raise ValueError(f"replay_detector: traces must be B x T, got shape {traces.shape}")
    num_episodes, num_steps = traces.shape
    if num_episodes == 0:
        raise ValueError(
            f"replay_detector: traces must hold at least one trace, got shape {traces.shape}"
        )
    if lengths is None:
        lengths = np.full(num_episodes, num_steps)
    else:
        # Item by item, on the values as given: astype(int) would truncate 2.7 to 2, and a list
        # mixing bools and ints becomes an int array.
        items = np.asarray(lengths, dtype=object)
        if items.shape != (num_episodes,):
            raise ValueError(
                f"replay_detector: lengths must be {num_episodes} values (one per trace), got "
                f"shape {items.shape}"
            )
        lengths = np.array(
            [
                check_int("replay_detector", "lengths", x, minimum=0, maximum=num_steps)
                for x in items
            ],
            dtype=np.int64,
        )
    omega = _as_omega_array("replay_detector", omega, num_episodes, "trace")
    valid = np.arange(num_steps)[None, :] < lengths[:, None]
    if not np.isfinite(traces[valid]).all():
        raise ValueError("replay_detector: traces contain NaN or inf within their lengths")
    detector = UncertaintyDetector(config, omega=omega, num_episodes=num_episodes)
    fire_step = np.full(num_episodes, -1)
    smoothed = np.zeros((num_episodes, num_steps))
    for t in range(num_steps):
        fired = detector.update(np.where(valid[:, t], traces[:, t], 0.0))
        smoothed[:, t] = np.where(valid[:, t], detector.smoothed, 0.0)
        new = fired & valid[:, t] & (fire_step < 0)
        fire_step[new] = t
    return DetectorReplayResult(
        fire_step=fire_step, smoothed=smoothed, threshold=detector.threshold.copy()
    )
