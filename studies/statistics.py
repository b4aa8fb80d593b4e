"""Statistics the studies share: correlations, failure-detection metrics, calibration scores, and
confidence intervals from a cluster bootstrap. Pure functions of arrays.

Every correlation and detection metric takes the sample along the last axis and optional
frequency ``weights`` (how often each observation occurs): a bootstrap resample is the original
observations with integer weights, so a batch of thousands of resamples is one array of weights
(`resamples x N`) against one sort of the data, instead of thousands of materialised samples.
With integer weights every statistic equals the unweighted one on the sample with its
observations repeated (tested). Undefined values (a constant input, a sample without failures)
are NaN, never an exception.

* :func:`pearson`, :func:`spearman` and their partial forms :func:`partial_pearson`,
  :func:`partial_spearman` (the correlation of two variables once a third is regressed out of
  both; Spearman's on ranks).
* :func:`roc_auc` (the Mann-Whitney identity with average ranks for ties) and
  :func:`average_precision` (the step-wise area under the precision-recall curve): both equal
  scikit-learn's ``roc_auc_score`` and ``average_precision_score`` on one sample, tie handling
  included (``tests/studies/test_statistics.py``), and run on thousands of resamples at once,
  which calling scikit-learn per resample would not.
* :func:`cluster_bootstrap`: confidence intervals by :func:`scipy.stats.bootstrap`, resampling
  clusters (contexts) with all their observations (episodes): episodes of one context share its
  dynamics and are not independent, so resampling episodes alone would understate the spread.
* Calibration at given states against a true action: :func:`gaussian_nll`,
  :func:`crps_from_samples` (the ``scoringrules`` package's ensemble CRPS),
  :func:`central_coverage`, :func:`pit_values`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.stats

__all__ = [
    "BootstrapResult",
    "average_precision",
    "central_coverage",
    "cluster_bootstrap",
    "crps_from_samples",
    "gaussian_nll",
    "partial_pearson",
    "partial_spearman",
    "pearson",
    "pit_values",
    "rank",
    "roc_auc",
    "spearman",
]


def _weights_like(values: np.ndarray, weights: np.ndarray | None) -> np.ndarray:
    if weights is None:
        return np.ones(values.shape, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape[-1] != values.shape[-1]:
        raise ValueError(
            f"weights need one value per observation ({values.shape[-1]}), got {weights.shape}"
        )
    return weights


def _per_row(function, *arrays: np.ndarray, weights: np.ndarray | None) -> np.ndarray | None:
    """``function`` applied to each row when the values themselves have leading axes (the
    weighted forms sort the 1-D values once and carry the resamples in ``weights``)."""
    if all(np.ndim(a) <= 1 for a in arrays):
        return None
    shape = np.broadcast_shapes(
        *(np.shape(a) for a in arrays), *(() if weights is None else (np.shape(weights),))
    )
    rows = [np.broadcast_to(a, shape).reshape(-1, shape[-1]) for a in arrays]
    w = None if weights is None else np.broadcast_to(weights, shape).reshape(-1, shape[-1])
    out = [
        function(*(r[i] for r in rows), weights=None if w is None else w[i])
        for i in range(len(rows[0]))
    ]
    return np.asarray(out).reshape(shape[:-1] + np.shape(out[0]))


def rank(values: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Average ranks (1-based, ties share their mean rank) along the last axis, as float64.

    With ``weights`` (frequency weights, `... x N`, leading axes independent resamples of the
    1-D ``values``), each observation's rank in the sample where it occurs ``weights`` times:
    the weight of the smaller values plus half of (the weight of its ties plus one). A
    resample's ranks so come from one sort of the values. NaN everywhere if a value is NaN.
    """
    values = np.asarray(values, dtype=np.float64)
    if weights is None:
        return scipy.stats.rankdata(values, axis=-1)
    if np.isnan(values).any():  # as scipy's rankdata: a NaN leaves no order to rank by
        return np.full(np.broadcast_shapes(values.shape, np.shape(weights)), np.nan)
    looped = _per_row(rank, values, weights=weights)
    if looped is not None:
        return looped
    weights = _weights_like(values, weights)
    order = np.argsort(values, kind="stable")
    ordered = values[order]
    changes = np.r_[True, ordered[1:] != ordered[:-1]]
    sorted_weights = weights[..., order]
    if changes.all():  # no ties: a running sum of the weights
        ranks_sorted = np.cumsum(sorted_weights, axis=-1) - (sorted_weights - 1.0) / 2.0
    else:
        group = np.cumsum(changes) - 1
        totals = np.add.reduceat(sorted_weights, np.flatnonzero(changes), axis=-1)
        below = np.cumsum(totals, axis=-1) - totals
        ranks_sorted = below[..., group] + (totals[..., group] + 1.0) / 2.0
    ranks = np.empty_like(ranks_sorted)
    ranks[..., order] = ranks_sorted
    return ranks


def pearson(x: np.ndarray, y: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Pearson's correlation along the last axis (NaN where either input is constant); with
    frequency ``weights``, that of the sample where each observation occurs that often."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    w = _weights_like(x, weights)
    total = w.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        xc = x - (w * x).sum(axis=-1, keepdims=True) / total
        yc = y - (w * y).sum(axis=-1, keepdims=True) / total
        sxx = (w * xc * xc).sum(axis=-1)
        syy = (w * yc * yc).sum(axis=-1)
        sxy = (w * xc * yc).sum(axis=-1)
        r = sxy / np.sqrt(sxx * syy)
    # Rounding can put a perfect correlation a few ulps beyond +-1.
    return np.clip(r, -1.0, 1.0)


def spearman(x: np.ndarray, y: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Spearman's rank correlation along the last axis (Pearson's on average ranks)."""
    return pearson(rank(x, weights), rank(y, weights), weights)


def _partial(r_xy: np.ndarray, r_xz: np.ndarray, r_yz: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (r_xy - r_xz * r_yz) / np.sqrt((1.0 - r_xz**2) * (1.0 - r_yz**2))
    return np.clip(r, -1.0, 1.0)


def partial_pearson(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Partial correlation of ``x`` and ``y`` given ``z``: the correlation of their residuals after
    a linear regression on ``z`` (NaN where ``z`` explains either one exactly)."""
    return _partial(pearson(x, y, weights), pearson(x, z, weights), pearson(y, z, weights))


def partial_spearman(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Partial rank correlation: :func:`partial_pearson` of the ranks."""
    rx, ry, rz = rank(x, weights), rank(y, weights), rank(z, weights)
    return _partial(pearson(rx, ry, weights), pearson(rx, rz, weights), pearson(ry, rz, weights))


def _labels(labels: np.ndarray) -> np.ndarray:
    labels = np.asarray(labels)
    if labels.dtype != np.bool_:
        raise TypeError(f"labels must be a bool array, got dtype {labels.dtype}")
    return labels


def roc_auc(
    scores: np.ndarray,
    labels: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    ranks: np.ndarray | None = None,
) -> np.ndarray:
    """Area under the ROC curve of ``scores`` for the positive ``labels``, along the last axis.

    The probability that a positive scores above a negative (ties count one half), from the
    average ranks: ``(sum of the positives' ranks - P (P + 1) / 2) / (P N)``, counting each
    observation ``weights`` times. NaN where a sample has no positives or no negatives.
    ``ranks``: ``rank(scores, weights)`` if the caller has them already.
    """
    labels = _labels(labels)
    scores = np.asarray(scores, dtype=np.float64)
    w = _weights_like(scores, weights)
    if ranks is None:
        ranks = rank(scores, weights)
    positives = np.where(labels, w, 0.0).sum(axis=-1)
    negatives = w.sum(axis=-1) - positives
    rank_sum = np.where(labels, w * ranks, 0.0).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (rank_sum - positives * (positives + 1) / 2.0) / (positives * negatives)


def average_precision(
    scores: np.ndarray, labels: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Area under the precision-recall curve as scikit-learn's ``average_precision_score`` takes
    it: ``sum_k (R_k - R_{k-1}) P_k`` over the distinct score thresholds, highest first, along the
    last axis, counting each observation ``weights`` times. NaN where a sample has no positives.

    Every positive adds ``1 / P`` of recall at the threshold of its own score, so the sum is the
    mean, over the positives, of the precision at their score (all ties of that score counted).
    """
    labels = _labels(labels)
    scores = np.asarray(scores, dtype=np.float64)
    looped = _per_row(average_precision, scores, labels, weights=weights)
    if looped is not None:
        return looped
    w = _weights_like(scores, weights)
    order = np.argsort(-scores, kind="stable")
    ordered = scores[order]
    starts = np.flatnonzero(np.r_[True, ordered[1:] != ordered[:-1]])
    hits = np.where(labels[order], w[..., order], 0.0)
    group_hits = np.add.reduceat(hits, starts, axis=-1)
    group_all = np.add.reduceat(w[..., order], starts, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.cumsum(group_hits, axis=-1) / np.cumsum(group_all, axis=-1)
        return np.nansum(group_hits * precision, axis=-1) / group_hits.sum(axis=-1)


@dataclass(frozen=True)
class BootstrapResult:
    """Point estimates and cluster-bootstrap confidence intervals of several statistics.

    Attributes:
        estimate: `K` statistics on the whole sample.
        low, high: `K` interval ends (NaN where the statistic is undefined).
        num_defined: `K` resamples on which each statistic was defined (the interval is taken over
            those: a resample of contexts without a single failure has no ROC-AUC).
        num_resamples: resamples drawn.
        num_clusters: clusters (contexts) in the sample.
        confidence_level: the intervals' nominal coverage.
    """

    estimate: np.ndarray
    low: np.ndarray
    high: np.ndarray
    num_defined: np.ndarray
    num_resamples: int
    num_clusters: int
    confidence_level: float


def cluster_bootstrap(
    statistic: Callable[[np.ndarray], np.ndarray],
    clusters: Sequence | np.ndarray,
    *,
    num_resamples: int,
    confidence_level: float = 0.95,
    seed: int,
    batch: int = 250,
) -> BootstrapResult:
    """Percentile intervals by :func:`scipy.stats.bootstrap`, resampling whole clusters.

    Args:
        statistic: ``statistic(weights) -> K values``: ``weights`` (`... x N`) says how often each
            observation occurs in a resample (all ones for the sample itself; leading axes are
            independent resamples), and the statistic returns `K x ...leading axes` values. The
            weighted forms of this module (``weights=``) give exactly the statistic of the
            resample with its observations repeated.
        clusters: `N` cluster labels; a resample draws as many clusters as there are, with
            replacement, and keeps every observation of each drawn cluster.
        num_resamples: bootstrap resamples.
        confidence_level: nominal coverage of the intervals.
        seed: seeds the resampling.
        batch: resamples evaluated together (bounds memory).

    Returns:
        A :class:`BootstrapResult`. The interval is scipy's percentile interval where the
        statistic is defined on every resample; otherwise the same percentiles are taken over
        the resamples where it is defined (``num_defined`` says how many).
    """
    labels = np.asarray(clusters)
    if labels.ndim != 1 or not labels.size:
        raise ValueError("cluster_bootstrap: clusters must be one label per observation")
    if not 0 < confidence_level < 1:
        raise ValueError(
            f"cluster_bootstrap: confidence_level must be in (0, 1), got {confidence_level}"
        )
    unique, members = np.unique(labels, return_inverse=True)
    num_clusters = len(unique)
    estimate = np.atleast_1d(np.asarray(statistic(np.ones(labels.size)), dtype=np.float64))
    if estimate.ndim != 1:
        raise ValueError(
            f"cluster_bootstrap: the statistic must return K values, got {estimate.shape}"
        )
    if num_clusters < 2:
        nan = np.full(len(estimate), np.nan)
        return BootstrapResult(
            estimate, nan, nan.copy(), np.zeros(len(estimate), int), 0, 1, confidence_level
        )

    def resampled(indices: np.ndarray, axis: int = -1) -> np.ndarray:
        indices = np.moveaxis(np.asarray(indices), axis, -1)
        flat = indices.reshape(-1, num_clusters)
        counts = np.zeros((len(flat), num_clusters))
        np.add.at(counts, (np.arange(len(flat))[:, None], flat), 1.0)
        values = np.asarray(statistic(counts[:, members]), dtype=np.float64)
        return values.reshape(len(estimate), *indices.shape[:-1])

    with warnings.catch_warnings():
        # scipy warns (DegenerateDataWarning) when a statistic is undefined on some resamples;
        # the interval over the defined resamples is computed below instead.
        warnings.simplefilter("ignore", scipy.stats.DegenerateDataWarning)
        result = scipy.stats.bootstrap(
            (np.arange(num_clusters),),
            resampled,
            vectorized=True,
            n_resamples=num_resamples,
            batch=batch,
            method="percentile",
            confidence_level=confidence_level,
            rng=np.random.default_rng(seed),
        )
    distribution = np.asarray(result.bootstrap_distribution, dtype=np.float64).reshape(
        len(estimate), -1
    )
    low = np.atleast_1d(np.asarray(result.confidence_interval.low, dtype=np.float64)).copy()
    high = np.atleast_1d(np.asarray(result.confidence_interval.high, dtype=np.float64)).copy()
    defined = np.isfinite(distribution).sum(axis=1)
    alpha = (1.0 - confidence_level) / 2.0
    for k in range(len(estimate)):
        if 0 < defined[k] < distribution.shape[1] or not np.isfinite([low[k], high[k]]).all():
            values = distribution[k][np.isfinite(distribution[k])]
            if values.size and np.isfinite(estimate[k]):
                low[k], high[k] = np.percentile(values, [100 * alpha, 100 * (1 - alpha)])
            else:
                low[k] = high[k] = np.nan
    return BootstrapResult(
        estimate=estimate,
        low=low,
        high=high,
        num_defined=defined,
        num_resamples=num_resamples,
        num_clusters=num_clusters,
        confidence_level=confidence_level,
    )


# -- calibration at given states -----------------------------------------------------------------


def _check_truth(truth: np.ndarray, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    truth = np.asarray(truth, dtype=np.float64)
    samples = np.asarray(samples, dtype=np.float64)
    if samples.ndim != truth.ndim + 1 or samples.shape[1:] != truth.shape:
        raise ValueError(
            f"samples must be S x {truth.shape} (draws first), got shape {samples.shape}"
        )
    return truth, samples


def gaussian_nll(truth: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """Negative log density of ``truth`` under independent Gaussians per element, same shape as
    ``truth``; sum over action dimensions for the joint NLL of a diagonal Gaussian.

    Written in closed form, ``log(std) + log(2 pi) / 2 + z^2 / 2``: ``scoringrules.logs_normal``
    takes the log of the density, which underflows to an infinite score beyond about 38 standard
    deviations, where a policy far from its training contexts often is
    (``scoringrules.logs_normal(0.0, 40.0, 1.0)``).
    """
    truth = np.asarray(truth, np.float64)
    mean = np.asarray(mean, np.float64)
    std = np.asarray(std, np.float64)
    z = (truth - mean) / std
    return np.log(std) + 0.5 * np.log(2.0 * np.pi) + 0.5 * z**2


def crps_from_samples(truth: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """CRPS of the ensemble ``samples`` (`S x ...`, draws first) at ``truth`` (`...`), per element
    (``scoringrules.crps_ensemble``, its default unbiased estimator)."""
    import scoringrules

    truth, samples = _check_truth(truth, samples)
    return np.asarray(scoringrules.crps_ensemble(truth, samples, m_axis=0), dtype=np.float64)


def central_coverage(
    truth: np.ndarray, samples: np.ndarray, levels: Sequence[float]
) -> dict[float, np.ndarray]:
    """Whether ``truth`` lies in the central ``level`` interval of ``samples`` (empirical quantiles
    ``(1 - level) / 2`` and ``(1 + level) / 2``): ``{level: bool array shaped like truth}``."""
    truth, samples = _check_truth(truth, samples)
    out = {}
    for level in levels:
        if not 0 < level < 1:
            raise ValueError(f"central_coverage: levels must be in (0, 1), got {level}")
        low, high = np.quantile(samples, [(1 - level) / 2, (1 + level) / 2], axis=0)
        out[level] = (truth >= low) & (truth <= high)
    return out


def pit_values(truth: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Probability integral transform of ``truth`` under the ensemble ``samples``: the share of
    draws below it, ties counted one half (uniform on [0, 1] for a calibrated predictive)."""
    truth, samples = _check_truth(truth, samples)
    below = (samples < truth).mean(axis=0)
    equal = (samples == truth).mean(axis=0)
    return below + 0.5 * equal
