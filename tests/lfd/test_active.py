"""The learner loop (Algorithm 1 and its baselines) on the sliding block with a cheap policy.

The policy here is tests/lfd/distance_policy.py (ridge regression whose uncertainty is the distance
to the training windows), so these tests exercise the loop's logic in seconds; the test with a
real BBB policy is in test_active_bbb.py.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace

import numpy as np
import pytest

import lfd.learner
from envs.domains import get_domain
from envs.windows import WindowConfig
from lfd.active import (
    ActiveLearnerConfig,
    AlwaysGate,
    DetectorGate,
    OracleGate,
    ScheduleGate,
    derive_seed,
    evaluate_random_actions,
    matching_random_schedule,
    mean_reward_by_context,
    random_request_positions,
    run_learner,
    summed_mean_reward,
)
from lfd.detector import DetectorConfig
from lfd.ledger import VisitRecord, replay_visits
from tests.lfd.distance_policy import DistancePolicy

DOMAIN = get_domain("SlidingBlock")
FAMILY = DOMAIN.family
SEQUENCE = [FAMILY.make_context(mass=m) for m in (60.0, 65.0, 5.0)]
EVAL = [FAMILY.make_context(mass=m) for m in (5.0, 30.0, 60.0, 65.0, 100.0)]
CONFIG = ActiveLearnerConfig(
    window=WindowConfig(size=2),
    num_demos_per_request=8,
    num_eval_episodes=3,
    omega_num_episodes=3,
    num_samples=4,
)
DETECTOR = DetectorConfig(c=4.0, m=5, t_start=10)


def make_policy(input_dim: int, action_dim: int) -> DistancePolicy:
    return DistancePolicy(input_dim=input_dim, action_dim=action_dim)


def run(gate, *, sequence=SEQUENCE, config=CONFIG, seed=0, **kwargs):
    return run_learner(
        DOMAIN,
        sequence,
        gate,
        make_policy=make_policy,
        fit_config=None,
        config=config,
        seed=seed,
        eval_contexts=EVAL,
        **kwargs,
    )


def test_active_learner_skips_the_similar_context_and_requests_the_different_one():
    # The original code's protocol with its max rule (only one context is trained before the
    # probes here, so max and mean give the same Omega).
    result = run(DetectorGate.thakur2019_code(c=DETECTOR.c, m=DETECTOR.m, t_start=DETECTOR.t_start))
    assert result.ledger.requested_positions() == [0, 2]
    assert [r.reason for r in result.ledger.requests] == ["first", "detector"]
    assert result.trained_contexts == [SEQUENCE[0].id, SEQUENCE[2].id]
    # One visit per position; one probe per later context (no restart in the original code).
    visits = [(v.position, v.gate, v.fired, v.requested) for v in result.ledger.visits]
    assert visits == [
        (0, "first", False, True),
        (1, "active", False, False),
        (2, "active", True, True),
    ]
    assert result.ledger.visits[0].num_steps == 0 and result.ledger.visits[0].trace.size == 0
    fired = result.ledger.visits[2]
    request = result.ledger.requests[1]
    assert (
        request.step == fired.fire_step and request.smoothed_uncertainty == fired.smoothed_at_fire
    )
    assert request.omega == fired.omega == result.omegas[0] > 0
    assert fired.smoothed_at_fire >= DETECTOR.c * fired.omega
    assert request.omega_after == result.omegas[1]
    assert request.dataset_size_after == 2 * 8 * DOMAIN.horizon
    assert len(result.evaluations) == 3 and [n for _, n, _ in result.evaluations] == [1, 1, 2]


def test_paper_protocol_restarts_the_episode_after_a_request():
    result = run(DetectorGate(detector=DETECTOR, protocol="paper"))
    visits = [(v.position, v.attempt, v.requested) for v in result.ledger.visits]
    # After every request (the unconditional first one included) the episode restarts in the
    # same context with the retrained policy.
    assert visits == [(0, 0, True), (0, 1, False), (1, 0, False), (2, 0, True), (2, 1, False)]
    assert result.ledger.requested_positions() == [0, 2]


def test_paper_protocol_caps_requests_per_context():
    always_fires = DetectorConfig(c=1e-9, m=1, t_start=1)
    result = run(DetectorGate(detector=always_fires, max_requests_per_context=2))
    per_position = [r.position for r in result.ledger.requests]
    assert per_position.count(0) == per_position.count(1) == per_position.count(2) == 2
    capped = [v for v in result.ledger.visits if v.fired and not v.requested]
    assert [v.position for v in capped] == [0, 1, 2]  # one capped probe at each position


def test_naive_learner_requests_every_context_in_order():
    result = run(AlwaysGate())
    assert result.ledger.requested_positions() == [0, 1, 2]
    assert [(v.gate, v.requested, v.num_steps) for v in result.ledger.visits] == [
        ("first", True, 0),
        ("naive", True, 0),
        ("naive", True, 0),
    ]
    sizes = [r.dataset_size_after for r in result.ledger.requests]
    assert sizes == [8 * 20, 16 * 20, 24 * 20]


def test_same_seed_gives_identical_ledgers_and_evaluations():
    gate = DetectorGate(detector=DETECTOR)
    first, second = run(gate), run(gate)
    # The per-visit arrays (probe traces, the uncertainties behind Omega) are not columns: compare
    # every array field of every record exactly.
    array_fields = [
        f.name for f in dataclasses.fields(VisitRecord) if f.type in ("np.ndarray", np.ndarray)
    ]
    assert {"omega_inputs", "trace"} <= set(array_fields)
    for x, y in zip(first.ledger.visits, second.ledger.visits, strict=True):
        for name in array_fields:
            np.testing.assert_array_equal(
                getattr(x, name), getattr(y, name), err_msg=name, strict=True
            )
    assert any(v.trace.size > 0 for v in first.ledger.visits)
    assert any(v.omega_inputs.size > 0 for v in first.ledger.visits)
    for a, b in (
        (first.ledger.request_columns(), second.ledger.request_columns()),
        (first.ledger.visit_columns(), second.ledger.visit_columns()),
    ):
        assert a.keys() == b.keys()
        for name in a:
            if name == "fit_time_s":
                continue
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    for (_, _, x), (_, _, y) in zip(first.evaluations, second.evaluations, strict=True):
        np.testing.assert_array_equal(x.rewards, y.rewards)
        np.testing.assert_array_equal(x.uncertainty, y.uncertainty)
    other = run(gate, seed=1)
    assert not np.array_equal(other.evaluations[0][2].rewards, first.evaluations[0][2].rewards)
    # The arrays compared above do depend on the seed.
    assert not np.array_equal(other.ledger.visits[1].trace, first.ledger.visits[1].trace)
    assert not np.array_equal(
        other.ledger.visits[1].omega_inputs, first.ledger.visits[1].omega_inputs
    )


def test_replaying_the_recorded_traces_reproduces_the_decisions_exactly():
    result = run(DetectorGate(detector=DETECTOR))
    replayed = replay_visits(result.ledger.visits, DETECTOR)
    assert replayed == [(v.fired, v.fire_step) for v in result.ledger.visits]
    assert any(fired for fired, _ in replayed)
    # Other settings answer where they would have fired on the same traces.
    lax = replay_visits(result.ledger.visits, DetectorConfig(c=1e6, m=5, t_start=10))
    assert not any(fired for fired, _ in lax)


def test_learners_requesting_the_same_context_get_the_same_demonstrations():
    active = run(DetectorGate(detector=DETECTOR))
    naive = run(AlwaysGate())
    assert active.ledger.requests[0].demo_seed == naive.ledger.requests[0].demo_seed
    assert active.ledger.requests[1].demo_seed == naive.ledger.requests[2].demo_seed
    # The first retraining sees the same data with the same fit seed: the same policy.
    np.testing.assert_array_equal(active.evaluations[0][2].rewards, naive.evaluations[0][2].rewards)


def test_random_request_baseline_uses_the_given_budget():
    positions = random_request_positions(2, 3, seed=4)
    assert positions[0] == 0 and len(positions) == 2 and len(set(positions)) == 2
    assert positions == random_request_positions(2, 3, seed=4)
    spread = {random_request_positions(3, 10, seed=s) for s in range(20)}
    assert len(spread) > 5 and all(p[0] == 0 and len(p) == 3 for p in spread)
    result = run(ScheduleGate(positions=positions))
    assert result.ledger.requested_positions() == list(positions)
    assert [r.reason for r in result.ledger.requests] == ["first", "random"]
    with pytest.raises(ValueError, match="num_requests"):
        random_request_positions(0, 3, seed=0)


def test_random_request_positions_keep_their_draws_within_one_request_per_position():
    """Budgets up to one request per position draw exactly what they drew before repeats were
    allowed (0, then the rest without replacement), so existing seeded baselines are unchanged."""
    for seed in range(10):
        for num_requests, num_positions in ((1, 1), (1, 4), (2, 3), (3, 3), (4, 10)):
            rng = np.random.default_rng(seed)
            rest = rng.choice(np.arange(1, num_positions), size=num_requests - 1, replace=False)
            old = (0, *sorted(int(p) for p in rest))
            assert random_request_positions(num_requests, num_positions, seed=seed) == old


def test_random_request_positions_beyond_one_request_per_position_repeat_positions():
    draws = {random_request_positions(7, 3, seed=s) for s in range(20)}
    assert len(draws) > 3
    for positions in draws:
        # Every position once, the 4 extra drawn with replacement (0 included), sorted.
        assert len(positions) == 7 and list(positions) == sorted(positions)
        assert set(positions) == {0, 1, 2}
    assert any(p.count(0) > 1 for p in draws)
    assert random_request_positions(7, 3, seed=5) == random_request_positions(7, 3, seed=5)
    assert random_request_positions(3, 1, seed=0) == (0, 0, 0)


def test_schedule_gate_repeats_a_position_and_needs_position_0():
    gate = ScheduleGate(positions=(2, 0, 0))
    assert gate.positions == (0, 0, 2)
    result = run(gate)
    assert result.ledger.requested_positions() == [0, 0, 2]
    assert [r.reason for r in result.ledger.requests] == ["first", "random", "random"]
    # One visit per request (the second at position 0 is attempt 1), one for position 1.
    visits = [(v.position, v.attempt, v.gate, v.requested) for v in result.ledger.visits]
    assert visits == [
        (0, 0, "first", True),
        (0, 1, "random_requests", True),
        (1, 0, "random_requests", False),
        (2, 0, "random_requests", True),
    ]
    # The second request at position 0 adds the context's next demonstrations.
    sizes = [r.dataset_size_after for r in result.ledger.requests]
    assert sizes == [8 * 20, 16 * 20, 24 * 20]
    assert len({r.demo_seed for r in result.ledger.requests}) == 3
    assert [(p, n) for p, n, _ in result.evaluations] == [(0, 1), (0, 2), (1, 2), (2, 3)]
    with pytest.raises(ValueError, match="must include 0"):
        ScheduleGate(positions=(1, 2))
    with pytest.raises(ValueError, match="must include 0"):
        ScheduleGate(positions=())


def test_matching_random_schedule_has_the_budget_of_the_run():
    # The paper protocol with a detector that always fires: two requests at every position.
    active = run(
        DetectorGate(detector=DetectorConfig(c=1e-9, m=1, t_start=1), max_requests_per_context=2)
    )
    assert active.ledger.requested_positions() == [0, 0, 1, 1, 2, 2]
    schedules = {matching_random_schedule(active, seed=s).positions for s in range(10)}
    assert len(schedules) > 1
    assert all(len(p) == 6 and set(p) == {0, 1, 2} for p in schedules)
    gate = matching_random_schedule(active, seed=3)
    assert gate.positions == random_request_positions(6, 3, seed=3)
    baseline = run(gate)
    assert baseline.ledger.num_requests == active.ledger.num_requests
    assert baseline.ledger.requested_positions() == list(gate.positions)
    # Within one request per position: the old without-replacement draw.
    quiet = run(DetectorGate(detector=DetectorConfig(c=1e9, m=1, t_start=1)))
    assert matching_random_schedule(quiet, seed=0).positions == (0,)


def test_oracle_requests_when_the_policy_falls_short_of_the_expert():
    for fraction in (1.0, 0.5):
        result = run(OracleGate(fraction=fraction, num_episodes=2))
        oracle_visits = [v for v in result.ledger.visits if v.gate == "oracle"]
        assert [v.position for v in oracle_visits] == [1, 2]
        for v in oracle_visits:
            bar = v.reference_reward - (1 - fraction) * abs(v.reference_reward)
            assert v.requested == (v.episode_reward < bar)
        requested = [v.position for v in result.ledger.visits if v.requested]
        assert result.ledger.requested_positions() == requested
    # The policy trained on mass 60 is close to the expert on 65 and far from it on 5.
    assert requested == [0, 2]
    close, far = oracle_visits
    # Rewards are negative costs: "close" is within 10% of the expert's cost, "far" over twice it.
    assert close.episode_reward > close.reference_reward - 0.1 * abs(close.reference_reward)
    assert far.episode_reward < far.reference_reward - abs(far.reference_reward)


def test_random_actions_baseline_and_reward_summaries():
    random = evaluate_random_actions(DOMAIN, EVAL, num_episodes=2, seed=0, window=CONFIG.window)
    assert random.uncertainty is None and random.num_rows == 2 * len(EVAL)
    assert (np.abs(random.actions[random.active]) <= 1).all()
    per_context = mean_reward_by_context(random)
    assert list(per_context) == [c.id for c in EVAL]
    assert summed_mean_reward(random) == pytest.approx(sum(per_context.values()))
    learned = run(AlwaysGate()).evaluations[-1][2]
    assert summed_mean_reward(learned) > summed_mean_reward(random)


def test_derive_seed_is_stable_and_distinguishes_parts():
    assert derive_seed(0, "demos", "x", 1) == derive_seed(0, "demos", "x", 1)
    assert derive_seed(0, "demos", "x", 1) != derive_seed(0, "demos", "x", 2)
    assert 0 <= derive_seed(123, "a") < 2**31


def test_bad_input_raises_clear_errors():
    with pytest.raises(ValueError, match="sequence is empty"):
        run(AlwaysGate(), sequence=[])
    furuta = get_domain("Furuta").family.contexts()[0]
    with pytest.raises(ValueError, match="do not belong to domain"):
        run(AlwaysGate(), sequence=[furuta])
    with pytest.raises(ValueError, match="schedule positions"):
        run(ScheduleGate(positions=(0, 5)))
    with pytest.raises(ValueError, match="num_demos_per_request"):
        ActiveLearnerConfig(window=WindowConfig(), num_demos_per_request=0)
    with pytest.raises(ValueError, match="protocol"):
        DetectorGate(detector=DETECTOR, protocol="magic")
    with pytest.raises(ValueError, match="fraction"):
        OracleGate(fraction=1.5)


def test_demo_action_noise_gives_dart_demonstrations(monkeypatch):
    """``demo_action_noise`` reaches every request's demonstrations: noisy actions, clean labels."""
    collected = []
    real = lfd.learner.collect_demonstrations

    def spy(*args, **kwargs):
        episodes = real(*args, **kwargs)
        collected.append((kwargs["action_noise"], episodes))
        return episodes

    monkeypatch.setattr(lfd.learner, "collect_demonstrations", spy)
    noisy = run(AlwaysGate(), config=dataclasses.replace(CONFIG, demo_action_noise=0.3))
    assert [noise for noise, _ in collected] == [0.3, 0.3, 0.3]
    for _, episodes in collected:
        for ep in episodes:
            assert ep.expert_actions is not None and not np.array_equal(ep.actions, ep.targets)
    collected.clear()
    clean = run(AlwaysGate())
    assert [noise for noise, _ in collected] == [0.0, 0.0, 0.0]
    assert all(ep.expert_actions is None for _, episodes in collected for ep in episodes)
    # Same seeds and sizes, different data: different policies.
    sizes = [r.dataset_size_after for r in noisy.ledger.requests]
    assert sizes == [r.dataset_size_after for r in clean.ledger.requests]
    assert not np.array_equal(noisy.evaluations[-1][2].rewards, clean.evaluations[-1][2].rewards)
    with pytest.raises(ValueError, match="demo_action_noise"):
        ActiveLearnerConfig(window=WindowConfig(), demo_action_noise=-0.1)
    with pytest.raises(ValueError, match="demo_action_noise"):
        ActiveLearnerConfig(window=WindowConfig(), demo_action_noise=float("nan"))
    with pytest.raises(TypeError, match="demo_action_noise"):
        ActiveLearnerConfig(window=WindowConfig(), demo_action_noise="0.1")


def test_warm_retraining_continues_the_same_policy(monkeypatch):
    from inference.svi import SVIConfig
    from models import BBBConfig, BBBPolicy

    calls = []
    real_fit = lfd.learner.fit

    def spy(policy, inputs, targets, *, config, **kwargs):
        calls.append((id(policy), config.warm_start, inputs.shape[0]))
        return real_fit(policy, inputs, targets, config=config, **kwargs)

    monkeypatch.setattr(lfd.learner, "fit", spy)

    def make_bbb(input_dim, action_dim):
        return BBBPolicy(
            input_dim=input_dim, action_dim=action_dim, config=BBBConfig(hidden_sizes=(8,))
        )

    for retrain in ("warm", "scratch"):
        calls.clear()
        result = run_learner(
            DOMAIN,
            SEQUENCE[:2],
            AlwaysGate(),
            make_policy=make_bbb,
            fit_config=SVIConfig(num_epochs=2),
            config=replace(CONFIG, retrain=retrain, num_eval_episodes=0),
            seed=0,
        )
        # The first fit always starts from scratch and is recorded so.
        assert [r.retrain for r in result.ledger.requests] == ["scratch", retrain]
        (first, cold, n1), (second, warm, n2) = calls
        assert not cold and n2 == 2 * n1
        assert warm == (retrain == "warm") and (first == second) == (retrain == "warm")
    with pytest.raises(ValueError, match="warm_start field"):
        run(AlwaysGate(), config=replace(CONFIG, retrain="warm"))
