"""Replaying a run's recorded probes offline (lfd.ledger.replay_visits)."""

from __future__ import annotations

from dataclasses import replace

from lfd.detector import DetectorConfig, replay_detector
from lfd.gates import DetectorGate
from lfd.ledger import replay_visits
from tests.lfd.cheap_learner import DETECTOR, FAMILY, run_cheap_learner


def test_replaying_the_recorded_traces_reproduces_the_decisions_exactly():
    result = run_cheap_learner(DetectorGate(detector=DETECTOR))
    replayed = replay_visits(result.ledger.visits, DETECTOR)
    assert replayed == [(v.fired, v.fire_step) for v in result.ledger.visits]
    assert any(fired for fired, _ in replayed)
    # Other settings answer where they would have fired on the same traces.
    lax = replay_visits(result.ledger.visits, DetectorConfig(c=1e6, m=5, t_start=10))
    assert not any(fired for fired, _ in lax)


def test_replay_recombines_omega_with_the_rule_it_is_given():
    """Every visit keeps the trained contexts' mean uncertainties behind its Omega, so a replay
    with another Omega rule recombines them: a run with the "max" rule replayed with "mean" fires
    where the mean of those uncertainties would have made it fire."""
    detector = DetectorConfig(c=1.0, m=3, t_start=1, omega_rule="max")
    sequence = [FAMILY.make_context(mass=m) for m in (60.0, 5.0, 30.0, 100.0)]
    result = run_cheap_learner(
        DetectorGate(detector=detector, protocol="thakur2019-code"), sequence=sequence
    )
    visits = result.ledger.visits
    # Own settings: exactly the run's decisions, and the recorded Omegas are recomputed exactly.
    assert replay_visits(visits, detector) == [(v.fired, v.fire_step) for v in visits]
    several = [v for v in visits if v.omega_inputs.size > 1]
    assert several, "the check needs a visit with two or more trained contexts behind its Omega"
    for v in visits:
        assert v.omega == (float(v.omega_inputs.max()) if v.omega_inputs.size else 0.0)
    # The mean rule lowers Omega wherever the trained contexts differ, so it fires earlier.
    lax = replay_visits(visits, replace(detector, omega_rule="mean"))
    by_mean = [
        replay_detector(v.trace, detector, omega=float(v.omega_inputs.mean())).fire_step[0]
        for v in several
    ]
    assert [lax[v.visit_index][1] for v in several] == by_mean
    assert by_mean != [v.fire_step for v in several]
