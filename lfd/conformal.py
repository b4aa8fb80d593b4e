"""Thresholds for the uncertainty gate that come from data instead of a user's ``c``.

* The **episode score** of the detector: the largest smoothed sigma_t (moving average over ``m``
  steps, as :class:`~lfd.detector.UncertaintyDetector` smooths it) from step ``t_start`` on. An
  online detector with threshold ``q`` fires on an episode iff its score is ``>= q``, so one
  number per episode says what any threshold would have decided (:func:`episode_scores`).
* The **conformal threshold** (split conformal prediction, Vovk et al. 2005; Angelopoulos and
  Bates, "A Gentle Introduction to Conformal Prediction", 2021, Sec. 1): from the scores of ``n``
  calibration episodes, the ``k``-th smallest with ``k = ceil((n + 1)(1 - alpha))``. A fresh
  episode exchangeable with the calibration episodes (the same policy, contexts drawn as the
  calibration's were) scores above it with probability at most ``alpha``, and for continuous
  scores exactly ``1 - k / (n + 1)`` (:func:`conformal_false_alarm_rate`), averaged over the draw
  of the calibration set. When ``k > n`` no finite threshold guarantees ``alpha``; the gate then
  never fires.
* The **quantile threshold** of ThriftyDAgger (Hoque et al., CoRL 2021, Sec. IV-C): the
  ``1 - target_rate`` quantile of the policy's uncertainty on its own training inputs. It
  controls the rate per *state* on training-like data, not per episode: an episode of ``T``
  steps can cross it far more often than ``target_rate``, which is the contrast the query-
  efficiency study measures.

:func:`measure_false_alarms` runs fresh episodes of a finished run's trained contexts and says
which ones its final threshold would have flagged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from checks import check_int, check_number, check_seed
from envs.rollouts import rollout
from lfd.detector import DetectorConfig, replay_detector
from lfd.evaluation import make_policy_fn
from lfd.seeds import derive_seed

__all__ = [
    "FalseAlarmResult",
    "conformal_false_alarm_rate",
    "conformal_rank",
    "conformal_threshold",
    "episode_scores",
    "measure_false_alarms",
    "quantile_threshold",
]

# (n + 1)(1 - alpha) is often an integer in exact arithmetic (n = 19, alpha = 0.1 gives 18) that
# floating point lands a hair above (18.000000000000004), and ceil would then take one rank too
# many: values within this of an integer count as that integer.
_RANK_TOLERANCE = 1e-9


def _check_alpha(owner: str, alpha: Any) -> float:
    alpha = check_number(owner, "alpha", alpha, positive=True)
    if alpha >= 1:
        raise ValueError(f"{owner}: alpha must be in (0, 1), got {alpha}")
    return alpha


def conformal_rank(num_calibration: int, alpha: float) -> int:
    """``k = ceil((n + 1)(1 - alpha))``: the rank (1-based) of the conformal threshold among ``n``
    sorted calibration scores; ``k > n`` means no finite threshold guarantees ``alpha``."""
    n = check_int("conformal_rank", "num_calibration", num_calibration, minimum=1)
    alpha = _check_alpha("conformal_rank", alpha)
    return math.ceil((n + 1) * (1 - alpha) - _RANK_TOLERANCE)


def conformal_threshold(scores: Sequence[float] | np.ndarray, alpha: float) -> float:
    """The ``k``-th smallest of the calibration ``scores``, ``k = ceil((n + 1)(1 - alpha))``.

    Returns ``inf`` when ``k > n`` (too few calibration episodes for ``alpha``: at least
    ``ceil(1 / alpha) - 1`` are needed). Scores of ``-inf`` (episodes shorter than ``t_start``,
    where no decision is ever made) are allowed and rank lowest.
    """
    values = np.asarray(scores, dtype=np.float64).reshape(-1)
    if values.size == 0:
        raise ValueError("conformal_threshold: scores must hold at least one calibration score")
    if np.isnan(values).any() or np.isposinf(values).any():
        raise ValueError("conformal_threshold: scores must be finite or -inf, got NaN or +inf")
    k = conformal_rank(values.size, alpha)
    if k > values.size:
        return math.inf
    return float(np.partition(values, k - 1)[k - 1])


def conformal_false_alarm_rate(num_calibration: int, alpha: float) -> float:
    """``1 - k / (n + 1)``: the probability that a fresh exchangeable episode with a continuous
    score exceeds the conformal threshold, over the draw of the calibration set (``<= alpha``,
    and ``> alpha - 1 / (n + 1)``); 0 when ``k > n`` (the gate never fires)."""
    k = conformal_rank(num_calibration, alpha)
    if k > num_calibration:
        return 0.0
    return 1.0 - k / (num_calibration + 1)


def quantile_threshold(values: Sequence[float] | np.ndarray, target_rate: float) -> float:
    """ThriftyDAgger's novelty threshold: the ``1 - target_rate`` quantile of ``values`` (the
    policy's sigma on its training inputs), NumPy's default linear interpolation."""
    rate = check_number("quantile_threshold", "target_rate", target_rate, positive=True)
    if rate >= 1:
        raise ValueError(f"quantile_threshold: target_rate must be in (0, 1), got {rate}")
    array = np.asarray(values, dtype=np.float64).reshape(-1)
    if array.size == 0 or not np.isfinite(array).all():
        raise ValueError("quantile_threshold: values must be a non-empty array of finite numbers")
    return float(np.quantile(array, 1.0 - rate))


def episode_scores(
    traces: np.ndarray, *, m: int, t_start: int, lengths: np.ndarray | None = None
) -> np.ndarray:
    """`B` detector scores: the largest smoothed sigma_t of each trace from step ``t_start`` on.

    Args:
        traces: `B x T` per-step sigma_t (values past a trace's length are ignored).
        m: the moving-average window.
        t_start: the first step (1-based, as the detector counts) at which a decision is made.
        lengths: `B` valid steps per trace (default: all ``T``).

    Returns:
        `B` scores; ``-inf`` for a trace shorter than ``t_start`` (no decision is ever made on
        it, so no finite threshold flags it). A detector with the same ``m`` and ``t_start``
        and threshold ``q`` fires on a trace iff its score is ``>= q``.
    """
    traces = np.asarray(traces, dtype=np.float64)
    if traces.ndim == 1:
        traces = traces[None]
    if lengths is None:
        lengths = np.full(traces.shape[0], traces.shape[1])
    lengths = np.asarray(lengths)
    # Where a trace has stopped, the replay requires finite values: anything there is ignored.
    filled = np.where(np.arange(traces.shape[1])[None, :] < lengths[:, None], traces, 0.0)
    config = DetectorConfig(c=1.0, m=m, t_start=t_start)
    smoothed = replay_detector(filled, config, omega=0.0, lengths=lengths).smoothed
    steps = np.arange(traces.shape[1])[None, :]
    decided = (steps >= t_start - 1) & (steps < lengths[:, None])
    return np.where(decided, smoothed, -np.inf).max(axis=1, initial=-np.inf)


@dataclass(frozen=True)
class FalseAlarmResult:
    """Fresh episodes of trained contexts scored against a gate's threshold.

    Attributes:
        context_ids: `B` context of each episode.
        scores: `B` episode scores (:func:`episode_scores` with the gate's ``m``, ``t_start``).
        threshold: the threshold the gate compared against (fires iff ``score >= threshold``).
        fired: `B` whether the gate would have fired on the episode.
    """

    context_ids: np.ndarray
    scores: np.ndarray
    threshold: float
    fired: np.ndarray

    @property
    def rate(self) -> float:
        """The fraction of the episodes the gate would have flagged."""
        return float(self.fired.mean())


def measure_false_alarms(
    domain: Any,
    result: Any,
    *,
    config: Any,
    num_episodes: int,
    seed: int,
) -> FalseAlarmResult:
    """Score ``num_episodes`` fresh episodes per trained context of a finished run.

    The final policy acts as it did in the run (the same frozen controller and sigma kind) and
    each episode is scored with the gate's ``m`` and ``t_start``; the threshold is the one in
    force after the run's last fit. The episodes' seeds derive from ``seed`` alone, so choose one
    the run did not use (a conformal gate's calibration seeds derive from the run's seed and
    ``"calibration"``).

    Args:
        domain: the run's domain.
        result: the run's :class:`~lfd.results.LearnerResult` (a thresholding gate's).
        config: the run's :class:`~lfd.config.ActiveLearnerConfig`.
        num_episodes: fresh episodes per trained context.
        seed: the episodes' seed.
    """
    check_int("measure_false_alarms", "num_episodes", num_episodes, minimum=1)
    check_seed(seed, "measure_false_alarms")
    if result.policy is None or not result.thresholds or result.probe is None:
        raise ValueError(
            "measure_false_alarms: the run has no thresholding gate's fitted policy (gate "
            f"{result.gate!r})"
        )
    controller = result.policy.controller(
        num_samples=config.num_samples, seed=derive_seed(result.seed, "controller")
    )
    episodes = rollout(
        domain,
        list(result.trained),
        make_policy_fn(controller, config.uncertainty),
        num_episodes=num_episodes,
        seed=seed,
        window=config.window,
        horizon=config.horizon,
        env_options=config.env_options,
    )
    scores = episode_scores(
        np.nan_to_num(episodes.uncertainty),
        m=result.probe.m,
        t_start=result.probe.t_start,
        lengths=episodes.num_steps,
    )
    threshold = float(result.thresholds[-1])
    return FalseAlarmResult(
        context_ids=np.asarray(episodes.context_ids),
        scores=scores,
        threshold=threshold,
        fired=scores >= threshold,
    )
