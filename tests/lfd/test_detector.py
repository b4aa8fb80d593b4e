"""The uncertainty detector (lfd.detector): smoothing, firing, Omega and the offline replay."""

import numpy as np
import pytest

from lfd.detector import (
    DetectorConfig,
    UncertaintyDetector,
    compute_omega,
    replay_detector,
)


def moving_average(trace, m):
    """Reference: mean of the last min(t, m) values, written the obvious way."""
    return np.array([np.mean(trace[max(0, t + 1 - m) : t + 1]) for t in range(len(trace))])


def test_smoothing_is_the_moving_average_of_the_values_seen_so_far():
    rng = np.random.default_rng(0)
    trace = rng.random(30)
    detector = UncertaintyDetector(DetectorConfig(c=1.0, m=7), omega=10.0)
    smoothed = []
    for value in trace:
        detector.update(np.array([value]))
        smoothed.append(detector.smoothed[0])
    np.testing.assert_allclose(smoothed, moving_average(trace, 7), rtol=1e-12)


def test_no_decision_before_t_start_and_fires_at_threshold():
    config = DetectorConfig(c=2.0, m=3, t_start=4)
    detector = UncertaintyDetector(config, omega=0.5)  # threshold 1.0
    decisions = [bool(detector.update(np.array([5.0]))[0]) for _ in range(5)]
    assert decisions == [False, False, False, True, True]
    # Exactly at the threshold counts as not confident (the original's "safe iff <").
    detector = UncertaintyDetector(DetectorConfig(c=2.0, m=1), omega=0.5)
    assert detector.update(np.array([1.0]))[0]
    assert not detector.update(np.array([0.999]))[0]


def test_omega_zero_always_fires_once_decisions_start():
    detector = UncertaintyDetector(DetectorConfig(c=5.0, m=4, t_start=2), omega=0.0)
    assert not detector.update(np.array([0.0]))[0]
    assert detector.update(np.array([0.0]))[0]


def test_compute_omega_rules():
    assert compute_omega([], "mean") == 0.0
    assert compute_omega([0.1, 0.3], "mean") == pytest.approx(0.2)
    assert compute_omega([0.1, 0.3], "max") == 0.3
    with pytest.raises(ValueError, match="finite, non-negative"):
        compute_omega([0.1, float("nan")], "mean")
    with pytest.raises(ValueError, match="rule must be"):
        compute_omega([0.1], "median")


def test_batched_rows_match_single_episodes():
    rng = np.random.default_rng(1)
    traces = rng.random((4, 25)) * np.array([[0.5], [1.0], [2.0], [4.0]])
    omegas = np.array([0.3, 0.6, 0.2, 1.0])
    config = DetectorConfig(c=1.5, m=5, t_start=3)
    batched = UncertaintyDetector(config, omega=omegas, num_episodes=4)
    singles = [UncertaintyDetector(config, omega=w) for w in omegas]
    for t in range(traces.shape[1]):
        got = batched.update(traces[:, t])
        want = [s.update(traces[i : i + 1, t])[0] for i, s in enumerate(singles)]
        assert got.tolist() == want


def test_replay_reproduces_online_decisions_exactly():
    rng = np.random.default_rng(2)
    traces = np.abs(rng.normal(0.5, 0.3, size=(6, 40))).cumsum(axis=1) / 20
    lengths = np.array([40, 10, 25, 40, 3, 0])
    config = DetectorConfig(c=1.3, m=8, t_start=5)
    omega = 0.4
    replay = replay_detector(traces, config, omega=omega, lengths=lengths)
    for i in range(6):
        online = UncertaintyDetector(config, omega=omega)
        first = -1
        for t in range(lengths[i]):
            if online.update(traces[i, t : t + 1])[0]:
                first = t
                break
        assert replay.fire_step[i] == first
    assert replay.fired.tolist() == (replay.fire_step >= 0).tolist()
    np.testing.assert_allclose(replay.threshold, 1.3 * 0.4)
    assert replay.fire_step[5] == -1 and (replay.smoothed[5] == 0).all()


def test_replay_with_other_settings_changes_where_it_fires():
    trace = np.linspace(0.0, 2.0, 50)
    early = replay_detector(trace, DetectorConfig(c=1.0, m=1), omega=0.5).fire_step[0]
    late = replay_detector(trace, DetectorConfig(c=1.0, m=20), omega=0.5).fire_step[0]
    strict = replay_detector(trace, DetectorConfig(c=10.0, m=1), omega=0.5).fire_step[0]
    assert early == int(np.argmax(trace >= 0.5))
    assert late > early
    assert strict == -1


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"c": 0.0}, ValueError, "c must be"),
        ({"c": float("inf")}, ValueError, "c must be"),
        ({"c": "1"}, TypeError, "DetectorConfig: c must be"),
        ({"c": None}, TypeError, "DetectorConfig: c must be"),
        ({"c": True}, TypeError, "DetectorConfig: c must be"),
        ({"m": 0}, ValueError, "m must be"),
        ({"m": 2.5}, TypeError, "m must be"),
        ({"m": True}, TypeError, "DetectorConfig: m must be"),
        ({"t_start": 0}, ValueError, "t_start must be"),
        ({"t_start": 1.0}, TypeError, "DetectorConfig: t_start must be"),
        ({"omega_rule": "median"}, ValueError, "omega_rule"),
        ({"omega_rule": 0}, TypeError, "DetectorConfig: omega_rule"),
    ],
)
def test_a_bad_setting_is_refused_naming_it(kwargs, error, message):
    """A wrong type is a TypeError, a wrong value a ValueError; both name the field."""
    with pytest.raises(error, match=message):
        DetectorConfig(**kwargs)


TRACES = np.ones((3, 4))


@pytest.mark.parametrize(
    ("make", "error", "message"),
    [
        pytest.param(
            lambda: replay_detector(TRACES, DetectorConfig(), omega=0.1, lengths=[2.7, 1, 1]),
            TypeError,
            "replay_detector: lengths must be an integer",
            id="lengths-float",
        ),
        pytest.param(
            lambda: replay_detector(TRACES, DetectorConfig(), omega=0.1, lengths=[True, 1, 1]),
            TypeError,
            "replay_detector: lengths must be an integer",
            id="lengths-bool",
        ),
        pytest.param(
            lambda: replay_detector(np.ones((1, 3)), DetectorConfig(), omega=0.1, lengths=[2.7]),
            TypeError,
            "replay_detector: lengths must be an integer",
            id="lengths-one-float",
        ),
        pytest.param(
            lambda: replay_detector(TRACES, DetectorConfig(), omega=0.1, lengths=[5, 1, 1]),
            ValueError,
            r"replay_detector: lengths must be an integer in \[0, 4\]",
            id="lengths-too-long",
        ),
        pytest.param(
            lambda: replay_detector(np.zeros((0, 5)), DetectorConfig(), omega=0.1),
            ValueError,
            "replay_detector: traces must hold at least one trace",
            id="zero-traces",
        ),
        pytest.param(
            lambda: replay_detector(TRACES, DetectorConfig(), omega=np.array([0.1, 0.2])),
            ValueError,
            r"replay_detector: omega must be a scalar or 3 values \(one per trace\)",
            id="omega-length",
        ),
        pytest.param(
            lambda: replay_detector(TRACES, DetectorConfig(), omega=np.array([True, False, True])),
            TypeError,
            "replay_detector: omega",
            id="omega-bool-array",
        ),
        pytest.param(
            lambda: replay_detector(TRACES, DetectorConfig(), omega=-0.1),
            ValueError,
            "replay_detector: omega must be a number >= 0",
            id="omega-negative",
        ),
        pytest.param(
            lambda: UncertaintyDetector(DetectorConfig(), omega=[0.1, 0.2], num_episodes=3),
            ValueError,
            r"UncertaintyDetector: omega must be a scalar or 3 values",
            id="detector-omega-length",
        ),
        pytest.param(
            lambda: UncertaintyDetector(DetectorConfig(), omega="x"),
            TypeError,
            "UncertaintyDetector: omega",
            id="detector-omega-str",
        ),
        pytest.param(
            lambda: UncertaintyDetector(DetectorConfig(), omega=0.1, num_episodes=2.0),
            TypeError,
            "UncertaintyDetector: num_episodes",
            id="detector-num_episodes-float",
        ),
        pytest.param(
            lambda: compute_omega([0.1], None), TypeError, "compute_omega: rule", id="rule-none"
        ),
    ],
)
def test_bad_detector_and_replay_arguments_are_refused_naming_the_field(make, error, message):
    """Refused up front, not inside NumPy (a broadcast of Omega to the wrong length, a replay of
    zero traces) and not truncated (``lengths=[2.7]`` is not 2 steps)."""
    with pytest.raises(error, match=message):
        make()


def test_bad_updates_and_replays_raise():
    detector = UncertaintyDetector(DetectorConfig(), omega=0.1, num_episodes=2)
    with pytest.raises(ValueError, match="expected 2 values"):
        detector.update(np.zeros(3))
    with pytest.raises(ValueError, match="NaN or inf"):
        detector.update(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="omega must be"):
        UncertaintyDetector(DetectorConfig(), omega=-1.0)
    with pytest.raises(ValueError, match="NaN or inf within"):
        replay_detector(np.array([[np.nan, 0.0]]), DetectorConfig(), omega=0.1)
    # Values past a trace's length are ignored, NaN included.
    ok = replay_detector(np.array([[0.5, np.nan]]), DetectorConfig(), omega=0.1, lengths=[1])
    assert ok.fire_step.tolist() == [0]
