"""When a learner requests (lfd.gates): each gate's decisions in a run, and its arguments."""

from __future__ import annotations

import numpy as np
import pytest

from lfd.detector import DetectorConfig
from lfd.gates import (
    AlwaysGate,
    DetectorGate,
    OracleGate,
    ScheduleGate,
    matching_random_schedule,
    random_request_positions,
)
from lfd.ledger import replay_visits
from tests.lfd.cheap_learner import ALWAYS_FIRES, DETECTOR, NEVER_FIRES, run_cheap_learner


def test_paper_protocol_restarts_the_episode_after_a_request():
    result = run_cheap_learner(DetectorGate(detector=DETECTOR, protocol="paper"))
    visits = [(v.position, v.attempt, v.requested) for v in result.ledger.visits]
    # After every request (the unconditional first one included) the episode restarts in the
    # same context with the retrained policy.
    assert visits == [(0, 0, True), (0, 1, False), (1, 0, False), (2, 0, True), (2, 1, False)]
    assert result.ledger.requested_positions() == [0, 2]


def test_paper_protocol_restarts_in_the_first_context_too():
    """Algorithm 1 restarts the episode (line 5, ``t <- 0``) after every retraining, the
    unconditional first one included: Omega = 0 stands for a detector firing there, and a firing
    is followed by a restart in the same context, so a first context the policy is still unsure
    on gets its further requests. With a detector that always fires and a cap of 2, position 0
    gets two requests and one capped restart, like the others."""
    gate = DetectorGate(detector=ALWAYS_FIRES, protocol="paper", max_requests_per_context=2)
    result = run_cheap_learner(gate)
    visits = [(v.position, v.attempt, v.fired, v.requested) for v in result.ledger.visits]
    assert visits[:3] == [(0, 0, False, True), (0, 1, True, True), (0, 2, True, False)]
    assert result.ledger.requested_positions() == [0, 0, 1, 1, 2, 2]
    # The restarts at position 0 are recorded probes, so the replay reproduces them too.
    replayed = replay_visits(result.ledger.visits, ALWAYS_FIRES)
    assert replayed == [(v.fired, v.fire_step) for v in result.ledger.visits]
    # The original code's protocol keeps its single unconditional training at position 0.
    code = run_cheap_learner(DetectorGate.thakur2019_code(c=1e-9, m=1, t_start=1))
    assert [(v.position, v.attempt) for v in code.ledger.visits] == [(0, 0), (1, 0), (2, 0)]


def test_paper_protocol_caps_requests_per_context():
    result = run_cheap_learner(DetectorGate(detector=ALWAYS_FIRES, max_requests_per_context=2))
    per_position = [r.position for r in result.ledger.requests]
    assert per_position.count(0) == per_position.count(1) == per_position.count(2) == 2
    capped = [v for v in result.ledger.visits if v.fired and not v.requested]
    assert [v.position for v in capped] == [0, 1, 2]  # one capped probe at each position


def test_the_original_codes_protocol_needs_the_max_rule():
    """The original code's one-probe protocol combines Omega with the max over the trained
    contexts: a gate pairing it with the paper's mean rule is refused, with the fix in the message,
    and ``DetectorGate.thakur2019_code`` builds the right one."""
    with pytest.raises(ValueError, match=r"omega_rule='max'.*thakur2019_code"):
        DetectorGate(detector=DetectorConfig(), protocol="thakur2019-code")
    gate = DetectorGate.thakur2019_code()
    assert gate == DetectorGate(
        detector=DetectorConfig(omega_rule="max"), protocol="thakur2019-code"
    )
    custom = DetectorGate.thakur2019_code(c=2.0, m=3, t_start=4)
    assert custom.detector == DetectorConfig(c=2.0, m=3, t_start=4, omega_rule="max")
    # The paper protocol takes either rule.
    assert DetectorGate(detector=DetectorConfig(omega_rule="max")).protocol == "paper"


def test_naive_learner_requests_every_context_in_order():
    result = run_cheap_learner(AlwaysGate())
    assert result.ledger.requested_positions() == [0, 1, 2]
    assert [(v.gate, v.requested, v.num_steps) for v in result.ledger.visits] == [
        ("first", True, 0),
        ("naive", True, 0),
        ("naive", True, 0),
    ]
    sizes = [r.dataset_size_after for r in result.ledger.requests]
    assert sizes == [8 * 20, 16 * 20, 24 * 20]


def test_random_request_baseline_uses_the_given_budget():
    positions = random_request_positions(2, 3, seed=4)
    assert positions[0] == 0 and len(positions) == 2 and len(set(positions)) == 2
    assert positions == random_request_positions(2, 3, seed=4)
    spread = {random_request_positions(3, 10, seed=s) for s in range(20)}
    assert len(spread) > 5 and all(p[0] == 0 and len(p) == 3 for p in spread)
    result = run_cheap_learner(ScheduleGate(positions=positions))
    assert result.ledger.requested_positions() == list(positions)
    assert [r.reason for r in result.ledger.requests] == ["first", "random"]
    with pytest.raises(ValueError, match="num_requests"):
        random_request_positions(0, 3, seed=0)


def test_random_request_positions_within_one_request_per_position_draw_without_replacement():
    """A budget of at most one request per position is position 0 and the rest drawn uniformly
    without replacement, first and alone from the seed, so those draws do not depend on how larger
    budgets draw their repeats."""
    for seed in range(10):
        for num_requests, num_positions in ((1, 1), (1, 4), (2, 3), (3, 3), (4, 10)):
            rng = np.random.default_rng(seed)
            rest = rng.choice(np.arange(1, num_positions), size=num_requests - 1, replace=False)
            expected = (0, *sorted(int(p) for p in rest))
            assert random_request_positions(num_requests, num_positions, seed=seed) == expected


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
    result = run_cheap_learner(gate)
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
    active = run_cheap_learner(DetectorGate(detector=ALWAYS_FIRES, max_requests_per_context=2))
    assert active.ledger.requested_positions() == [0, 0, 1, 1, 2, 2]
    schedules = {matching_random_schedule(active, seed=s).positions for s in range(10)}
    assert len(schedules) > 1
    assert all(len(p) == 6 and set(p) == {0, 1, 2} for p in schedules)
    gate = matching_random_schedule(active, seed=3)
    assert gate.positions == random_request_positions(6, 3, seed=3)
    baseline = run_cheap_learner(gate)
    assert baseline.ledger.num_requests == active.ledger.num_requests
    assert baseline.ledger.requested_positions() == list(gate.positions)
    # Within one request per position: the without-replacement draw.
    quiet = run_cheap_learner(DetectorGate(detector=NEVER_FIRES))
    assert matching_random_schedule(quiet, seed=0).positions == (0,)


def test_oracle_requests_when_the_policy_falls_short_of_the_expert():
    for fraction in (1.0, 0.5):
        result = run_cheap_learner(OracleGate(fraction=fraction, num_episodes=2))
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


@pytest.mark.parametrize(
    ("make", "error", "message"),
    [
        pytest.param(
            lambda: DetectorGate(detector=DETECTOR, protocol="magic"),
            ValueError,
            "DetectorGate: protocol",
            id="protocol-unknown",
        ),
        pytest.param(
            lambda: DetectorGate(detector=DetectorConfig(), protocol=None),
            TypeError,
            "DetectorGate: protocol",
            id="protocol-none",
        ),
        pytest.param(
            lambda: DetectorGate(detector=DetectorConfig(), max_requests_per_context=1.5),
            TypeError,
            "DetectorGate: max_requests_per_context",
            id="max_requests_per_context-float",
        ),
        pytest.param(
            lambda: DetectorGate(detector=DetectorConfig(), max_requests_per_context="2"),
            TypeError,
            "DetectorGate: max_requests_per_context",
            id="max_requests_per_context-str",
        ),
        pytest.param(
            lambda: DetectorGate(detector=DetectorConfig(), max_requests_per_context=True),
            TypeError,
            "DetectorGate: max_requests_per_context",
            id="max_requests_per_context-bool",
        ),
        pytest.param(
            lambda: DetectorGate(detector={"c": 1.5}),
            TypeError,
            "DetectorGate: detector",
            id="detector-dict",
        ),
        pytest.param(
            lambda: OracleGate(num_episodes=2.5),
            TypeError,
            "OracleGate: num_episodes",
            id="oracle-num_episodes-float",
        ),
        pytest.param(
            lambda: OracleGate(num_episodes=True),
            TypeError,
            "OracleGate: num_episodes",
            id="oracle-num_episodes-bool",
        ),
        pytest.param(
            lambda: OracleGate(fraction=1.5), ValueError, "OracleGate: fraction", id="fraction-big"
        ),
        pytest.param(
            lambda: OracleGate(fraction=0.0), ValueError, "OracleGate: fraction", id="fraction-zero"
        ),
        pytest.param(
            lambda: OracleGate(fraction="x"), TypeError, "OracleGate: fraction", id="fraction-str"
        ),
        pytest.param(
            lambda: OracleGate(fraction=True), TypeError, "OracleGate: fraction", id="fraction-bool"
        ),
        pytest.param(
            lambda: ScheduleGate(positions=("a",)),
            TypeError,
            "ScheduleGate: positions",
            id="positions-str-item",
        ),
        pytest.param(
            lambda: ScheduleGate(positions=(0, True)),
            TypeError,
            "ScheduleGate: positions",
            id="positions-bool-item",
        ),
        pytest.param(
            lambda: ScheduleGate(positions=(0, -1)),
            ValueError,
            "ScheduleGate: positions",
            id="positions-negative",
        ),
        pytest.param(
            lambda: ScheduleGate(positions=0),
            TypeError,
            "ScheduleGate: positions",
            id="positions-int",
        ),
        pytest.param(
            lambda: random_request_positions(1.5, 3, seed=0),
            TypeError,
            "random_request_positions: num_requests",
            id="num_requests-float",
        ),
        pytest.param(
            lambda: random_request_positions(2, 3, seed=1.5),
            TypeError,
            "random_request_positions: seed",
            id="schedule-seed-float",
        ),
    ],
)
def test_bad_gate_arguments_are_refused_naming_the_field(make, error, message):
    """A wrong type is a TypeError, a wrong value a ValueError; both name the gate and field."""
    with pytest.raises(error, match=message):
        make()
