"""Data-set thresholds of the gate (lfd.conformal) and the quantile and conformal gates in the
learner loop: the conformal rank against its definition, its exact false-alarm rate for
exchangeable continuous scores, the episode score against the online detector, and the
guarantee on fresh episodes of trained contexts with the cheap policy."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats

from lfd.conformal import (
    conformal_false_alarm_rate,
    conformal_rank,
    conformal_threshold,
    episode_scores,
    measure_false_alarms,
    quantile_threshold,
)
from lfd.detector import DetectorConfig, replay_detector
from lfd.gates import ConformalGate, QuantileGate
from tests.lfd.cheap_learner import CONFIG, DOMAIN, SEQUENCE, run_cheap_learner


def brute_force_threshold(scores: np.ndarray, alpha: float) -> float:
    """The smallest calibration score q with #{s <= q} >= (n + 1)(1 - alpha), in exact
    rational arithmetic (inf if none)."""
    from fractions import Fraction

    n = len(scores)
    need = (n + 1) * (1 - Fraction(alpha).limit_denominator(10**6))
    for q in np.sort(scores):
        if (scores <= q).sum() >= need:
            return float(q)
    return math.inf


@pytest.mark.parametrize("n", [1, 4, 9, 10, 19, 20, 39, 99])
@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.2, 0.5])
def test_the_conformal_threshold_is_the_ceil_n_plus_1_rank(n, alpha):
    scores = np.random.default_rng(n).permutation(np.arange(1.0, n + 1))
    assert conformal_threshold(scores, alpha) == brute_force_threshold(scores, alpha)
    # The rank in exact arithmetic: (n + 1)(1 - alpha) is an integer for n = 19, alpha = 0.1,
    # which floating point overshoots.
    assert conformal_rank(n, alpha) == math.ceil(round((n + 1) * (1 - alpha), 9))


def test_too_few_calibration_scores_give_an_infinite_threshold():
    assert conformal_threshold(np.arange(18.0), 0.05) == math.inf  # needs 19
    assert conformal_threshold(np.arange(19.0), 0.05) == 18.0
    assert conformal_false_alarm_rate(18, 0.05) == 0.0


def test_exchangeable_continuous_scores_exceed_it_with_probability_one_minus_k_over_n_plus_1():
    # The closed form holds over the draw of the calibration set; 20,000 draws of n = 20
    # calibration scores and one fresh score each (Monte Carlo tier).
    rng = np.random.default_rng(0)
    n, draws = 20, 20_000
    for alpha in (0.05, 0.1, 0.2):
        calibration = rng.gamma(2.0, size=(draws, n))
        fresh = rng.gamma(2.0, size=draws)
        k = conformal_rank(n, alpha)
        thresholds = np.sort(calibration, axis=1)[:, k - 1]
        assert thresholds[0] == conformal_threshold(calibration[0], alpha)
        rate = (fresh > thresholds).mean()
        expected = conformal_false_alarm_rate(n, alpha)
        assert expected == pytest.approx(1 - k / (n + 1))
        assert alpha - 1 / (n + 1) < expected <= alpha
        assert rate == pytest.approx(expected, abs=4 * math.sqrt(expected / draws))


def test_the_episode_score_is_what_the_online_detector_decides():
    rng = np.random.default_rng(1)
    traces = rng.gamma(1.0, size=(40, 30))
    lengths = rng.integers(0, 31, size=40)
    scores = episode_scores(traces, m=4, t_start=6, lengths=lengths)
    assert np.isneginf(scores[lengths < 6]).all() and np.isfinite(scores[lengths >= 6]).all()
    for threshold in np.quantile(scores[np.isfinite(scores)], [0.1, 0.5, 0.9]):
        replay = replay_detector(
            np.where(np.arange(30) < lengths[:, None], traces, np.nan),
            DetectorConfig(c=1.0, m=4, t_start=6),
            omega=threshold,
            lengths=lengths,
        )
        np.testing.assert_array_equal(replay.fired, scores >= threshold)


def test_the_quantile_threshold_is_numpys_quantile():
    values = np.random.default_rng(2).normal(size=501)
    assert quantile_threshold(values, 0.05) == np.quantile(values, 0.95)
    with pytest.raises(ValueError, match="target_rate must be in"):
        quantile_threshold(values, 1.0)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: ConformalGate(alpha=1.0), "alpha must be in"),
        (lambda: ConformalGate(alpha=0.1, num_calibration_episodes=0), "num_calibration"),
        (lambda: ConformalGate(protocol="other"), "protocol"),
        (lambda: QuantileGate(target_rate=0.0), "target_rate"),
        (lambda: QuantileGate(m=0), "m"),
    ],
)
def test_bad_gate_settings_are_one_line_errors(make, message):
    with pytest.raises(ValueError, match=message):
        make()


@pytest.mark.parametrize(
    "gate",
    [
        QuantileGate(target_rate=0.05, m=5, t_start=10),
        ConformalGate(alpha=0.2, num_calibration_episodes=6, m=5, t_start=10),
    ],
    ids=["quantile", "conformal"],
)
def test_a_probing_gate_records_its_thresholds_and_fires_on_them(gate):
    result = run_cheap_learner(gate)
    assert len(result.thresholds) == result.ledger.num_requests and result.probe == gate.probe
    probes = [v for v in result.ledger.visits if v.trace.size]
    assert probes and all(np.isfinite(v.threshold) for v in probes)
    for visit in probes:
        assert visit.threshold == result.thresholds[visit.num_requests_before - 1]
        score = episode_scores(visit.trace, m=gate.m, t_start=gate.t_start)[0]
        assert visit.fired == (score >= visit.threshold)
    # Replaying the probes with the run's own rule (c = 1, the threshold as Omega) gives its
    # decisions back.
    for v, (replayed, _) in zip(result.ledger.visits, replay_visits_with(result), strict=True):
        assert replayed == v.fired


def replay_visits_with(result):
    """Each visit replayed with its own threshold as an absolute Omega."""
    out = []
    for v in result.ledger.visits:
        if not v.trace.size:
            out.append((False, -1))
            continue
        replay = replay_detector(v.trace, result.probe, omega=v.threshold)
        out.append((bool(replay.fired[0]), int(replay.fire_step[0])))
    return out


def test_a_conformal_gate_with_too_few_calibration_episodes_never_fires():
    # alpha = 0.05 needs 19 pooled episodes; one trained context gives 5.
    result = run_cheap_learner(
        ConformalGate(alpha=0.05, num_calibration_episodes=5, m=5, t_start=10),
        sequence=SEQUENCE[:1] + SEQUENCE[2:],
    )
    assert result.thresholds[0] == math.inf
    assert result.ledger.requested_positions() == [0]
    assert not any(v.fired for v in result.ledger.visits)


@pytest.mark.parametrize("alpha", [0.1, 0.2])
def test_fresh_trained_context_episodes_fire_at_most_alpha_of_the_time(alpha):
    # The guarantee is over the draw of the calibration episodes: each seed is one draw (a run
    # on the first context alone), scored on 60 fresh episodes. The per-seed rates' t interval
    # must reach down to alpha, and the rate must be well above 0 (a gate that never fired would
    # pass the first check trivially).
    gate = ConformalGate(alpha=alpha, num_calibration_episodes=19, m=3, t_start=5)
    rates = []
    for seed in range(12):
        result = run_cheap_learner(gate, sequence=SEQUENCE[:1], seed=seed)
        alarms = measure_false_alarms(
            DOMAIN, result, config=CONFIG, num_episodes=60, seed=10**6 + seed
        )
        assert set(alarms.context_ids) == {SEQUENCE[0].id}
        rates.append(alarms.rate)
    rates = np.array(rates)
    low, _ = scipy.stats.t.interval(
        0.95, len(rates) - 1, loc=rates.mean(), scale=scipy.stats.sem(rates)
    )
    assert low <= alpha
    assert rates.mean() > alpha / 4
