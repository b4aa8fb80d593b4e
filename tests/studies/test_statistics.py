"""The studies' shared statistics against scipy, scikit-learn and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
from sklearn.metrics import average_precision_score, roc_auc_score

from studies.statistics import (
    average_precision,
    central_coverage,
    cluster_bootstrap,
    crps_from_samples,
    gaussian_nll,
    partial_pearson,
    partial_spearman,
    pearson,
    pit_values,
    rank,
    roc_auc,
    spearman,
)


def _samples(rng, n, *, ties):
    scores = rng.integers(0, 4, size=n).astype(float) if ties else rng.normal(size=n)
    labels = rng.random(n) < 0.35
    labels[0], labels[1] = True, False  # both classes present
    return scores, labels


@pytest.mark.parametrize("ties", [False, True])
def test_roc_auc_and_average_precision_equal_scikit_learns(ties):
    rng = np.random.default_rng(1)
    for _ in range(100):
        scores, labels = _samples(rng, int(rng.integers(2, 60)), ties=ties)
        assert roc_auc(scores, labels) == pytest.approx(roc_auc_score(labels, scores), abs=1e-12)
        assert average_precision(scores, labels) == pytest.approx(
            average_precision_score(labels, scores), abs=1e-12
        )


def test_detection_metrics_are_vectorised_over_leading_axes_and_nan_without_a_class():
    rng = np.random.default_rng(2)
    scores = rng.integers(0, 5, size=(4, 30)).astype(float)
    labels = rng.random((4, 30)) < 0.4
    labels[:, 0] = True
    labels[:, 1] = False
    expected_auc = [roc_auc_score(labels[i], scores[i]) for i in range(4)]
    expected_ap = [average_precision_score(labels[i], scores[i]) for i in range(4)]
    np.testing.assert_allclose(roc_auc(scores, labels), expected_auc, atol=1e-12)
    np.testing.assert_allclose(average_precision(scores, labels), expected_ap, atol=1e-12)
    assert np.isnan(roc_auc(scores[0], np.zeros(30, bool)))
    assert np.isnan(roc_auc(scores[0], np.ones(30, bool)))
    assert np.isnan(average_precision(scores[0], np.zeros(30, bool)))
    with pytest.raises(TypeError, match="bool"):
        roc_auc(scores[0], labels[0].astype(int))


def test_correlations_equal_scipys_and_partial_correlation_is_that_of_the_residuals():
    rng = np.random.default_rng(3)
    z = rng.normal(size=200)
    x = z + rng.normal(size=200)
    y = -2 * z + 0.5 * x + rng.normal(size=200)
    assert pearson(x, y) == pytest.approx(scipy.stats.pearsonr(x, y).statistic, abs=1e-12)
    assert spearman(x, y) == pytest.approx(scipy.stats.spearmanr(x, y).statistic, abs=1e-12)

    def residual(v, w):
        design = np.stack([np.ones_like(w), w], axis=1)
        return v - design @ np.linalg.lstsq(design, v, rcond=None)[0]

    expected = scipy.stats.pearsonr(residual(x, z), residual(y, z)).statistic
    assert partial_pearson(x, y, z) == pytest.approx(expected, abs=1e-10)
    rx, ry, rz = (scipy.stats.rankdata(v) for v in (x, y, z))
    expected_rank = scipy.stats.pearsonr(residual(rx, rz), residual(ry, rz)).statistic
    assert partial_spearman(x, y, z) == pytest.approx(expected_rank, abs=1e-10)
    assert np.isnan(pearson(np.ones(10), np.arange(10.0)))
    assert spearman(np.arange(10.0), -(np.arange(10.0) ** 3)) == -1.0


def test_the_cluster_bootstrap_resamples_clusters_as_scipy_resamples_their_values():
    """Clusters whose observations are identical copies: resampling clusters with all their
    copies gives, draw for draw, scipy's bootstrap of one value per cluster."""
    rng = np.random.default_rng(4)
    values = rng.normal(size=12)
    copies = 5
    data = {"v": np.repeat(values, copies)}
    clusters = np.repeat(np.arange(12), copies)
    v = data["v"]
    result = cluster_bootstrap(
        lambda w: np.stack([(w * v).sum(axis=-1) / w.sum(axis=-1)]),
        clusters,
        num_resamples=500,
        seed=7,
    )
    reference = scipy.stats.bootstrap(
        (values,), np.mean, n_resamples=500, method="percentile", rng=np.random.default_rng(7)
    )
    assert result.estimate[0] == pytest.approx(values.mean())
    assert result.low[0] == pytest.approx(reference.confidence_interval.low, abs=1e-12)
    assert result.high[0] == pytest.approx(reference.confidence_interval.high, abs=1e-12)
    assert result.num_clusters == 12 and result.num_defined[0] == 500
    # An episode bootstrap would treat the 60 copies as independent and be too narrow.
    episodes = scipy.stats.bootstrap(
        (data["v"],), np.mean, n_resamples=500, method="percentile", rng=np.random.default_rng(7)
    )
    width = result.high[0] - result.low[0]
    episode_width = episodes.confidence_interval.high - episodes.confidence_interval.low
    assert width > 1.5 * episode_width


def test_unequal_clusters_and_undefined_resamples():
    rng = np.random.default_rng(5)
    sizes = rng.integers(1, 6, size=15)
    clusters = np.repeat(np.arange(15), sizes)
    scores = rng.normal(size=clusters.size) + (clusters < 3)
    labels = clusters < 3  # three failing clusters: some resamples draw none of them

    def statistic(w):
        return np.stack([roc_auc(scores, labels, w), pearson(scores, clusters, w)])

    result = cluster_bootstrap(statistic, clusters, num_resamples=300, seed=0)
    assert result.estimate[0] == pytest.approx(roc_auc_score(labels, scores))
    assert 0 < result.num_defined[0] < 300 and result.num_defined[1] == 300
    assert result.low[0] <= result.estimate[0] <= result.high[0]
    assert np.isfinite([result.low, result.high]).all()


def test_a_constant_statistic_has_a_point_interval_and_one_cluster_none():
    v = np.arange(8.0)
    result = cluster_bootstrap(
        lambda w: np.stack([np.zeros(w.shape[:-1]) - 1.0]),
        np.repeat([0, 1], 4),
        num_resamples=50,
        seed=0,
    )
    assert (result.low[0], result.estimate[0], result.high[0]) == (-1.0, -1.0, -1.0)
    single = cluster_bootstrap(
        lambda w: np.stack([(w * v).sum(-1) / w.sum(-1)]), np.zeros(8), num_resamples=50, seed=0
    )
    assert single.estimate[0] == 3.5 and np.isnan(single.low[0])
    with pytest.raises(ValueError, match="one label per observation"):
        cluster_bootstrap(lambda w: w.sum(-1), np.zeros((2, 4)), num_resamples=50, seed=0)


@pytest.mark.parametrize("ties", [False, True])
def test_weighted_statistics_equal_the_statistics_of_the_repeated_sample(ties):
    """Integer weights are how a bootstrap resample is passed: each statistic must equal the
    unweighted one of the sample with every observation repeated that often (zero: left out)."""
    rng = np.random.default_rng(8)
    n = 40
    for _ in range(20):
        x = rng.integers(0, 6, size=n).astype(float) if ties else rng.normal(size=n)
        y = -x + rng.normal(size=n)
        z = rng.normal(size=n)
        labels = rng.random(n) < 0.4
        weights = rng.integers(0, 4, size=(3, n)).astype(float)
        weights[:, :2] = 1.0
        labels[:2] = (True, False)
        for w in weights:
            repeat = w.astype(int)
            xs, ys, zs, ls = (np.repeat(a, repeat) for a in (x, y, z, labels))
            first_copy = (np.cumsum(repeat) - repeat)[repeat > 0]
            np.testing.assert_allclose(
                rank(x, w)[repeat > 0], scipy.stats.rankdata(xs)[first_copy], atol=1e-12
            )
            assert pearson(x, y, w) == pytest.approx(pearson(xs, ys), abs=1e-12)
            assert spearman(x, y, w) == pytest.approx(spearman(xs, ys), abs=1e-12)
            assert partial_pearson(x, y, z, w) == pytest.approx(
                partial_pearson(xs, ys, zs), abs=1e-10
            )
            assert partial_spearman(x, y, z, w) == pytest.approx(
                partial_spearman(xs, ys, zs), abs=1e-10
            )
            assert roc_auc(x, labels, w) == pytest.approx(roc_auc_score(ls, xs), abs=1e-12)
            assert average_precision(x, labels, w) == pytest.approx(
                average_precision_score(ls, xs), abs=1e-12
            )
        # A batch of weights is a batch of resamples.
        np.testing.assert_allclose(
            roc_auc(x, labels, weights), [roc_auc(x, labels, w) for w in weights], atol=1e-12
        )
        np.testing.assert_allclose(
            spearman(x, y, weights), [spearman(x, y, w) for w in weights], atol=1e-12
        )


def test_calibration_scores_against_closed_forms():
    rng = np.random.default_rng(6)
    truth = rng.normal(size=(50, 2))
    mean = rng.normal(size=(50, 2))
    std = rng.uniform(0.5, 2.0, size=(50, 2))
    np.testing.assert_allclose(
        gaussian_nll(truth, mean, std), -scipy.stats.norm.logpdf(truth, mean, std), rtol=1e-12
    )
    # Far in the tail the density underflows; the closed form does not.
    assert gaussian_nll(0.0, 60.0, 1.0) == pytest.approx(1800 + 0.5 * np.log(2 * np.pi))
    samples = mean + std * rng.normal(size=(20_000, 50, 2))
    z = (truth - mean) / std
    closed = std * (
        z * (2 * scipy.stats.norm.cdf(z) - 1) + 2 * scipy.stats.norm.pdf(z) - 1 / np.sqrt(np.pi)
    )
    np.testing.assert_allclose(crps_from_samples(truth, samples), closed, rtol=0.05, atol=0.01)
    # Truths drawn from the predictive itself: calibrated, so coverage is nominal and PIT uniform.
    calibrated = mean + std * rng.normal(size=(50, 2))
    draws = mean + std * rng.normal(size=(4000, 50, 2))
    coverage = central_coverage(calibrated, draws, [0.5, 0.9])
    assert abs(coverage[0.5].mean() - 0.5) < 0.12 and abs(coverage[0.9].mean() - 0.9) < 0.08
    pit = pit_values(calibrated, draws)
    assert scipy.stats.kstest(pit.ravel(), "uniform").pvalue > 0.01
    assert pit_values(np.array([0.0]), np.array([[-1.0], [0.0], [1.0], [2.0]]))[0] == 0.375
    with pytest.raises(ValueError, match="draws first"):
        pit_values(truth, samples[:, :10])
