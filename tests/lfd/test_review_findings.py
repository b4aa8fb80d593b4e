"""Findings of the review of lfd/ (detector, ledger, active learner), one test per finding.

Each test says what it shows; every finding listed here is fixed and its test is a plain test.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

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
    make_policy_fn,
    random_request_positions,
    run_learner,
    summed_mean_reward,
)
from lfd.detector import DetectorConfig, UncertaintyDetector, compute_omega, replay_detector
from lfd.ledger import replay_visits
from tests.lfd.distance_policy import DistancePolicy

DOMAIN = get_domain("SlidingBlock")
FAMILY = DOMAIN.family
SEQUENCE = [FAMILY.make_context(mass=m) for m in (60.0, 65.0, 5.0)]
CONFIG = ActiveLearnerConfig(
    window=WindowConfig(size=2),
    num_demos_per_request=8,
    num_eval_episodes=2,
    omega_num_episodes=2,
    num_samples=4,
)
ALWAYS_FIRES = DetectorConfig(c=1e-9, m=1, t_start=1)


def run(gate, *, sequence=SEQUENCE, config=CONFIG, seed=0, **kwargs):
    return run_learner(
        DOMAIN,
        sequence,
        gate,
        make_policy=lambda d, a: DistancePolicy(input_dim=d, action_dim=a),
        fit_config=None,
        config=config,
        seed=seed,
        **kwargs,
    )


def test_paper_protocol_restarts_in_the_first_context_too():
    """Finding: under the paper protocol the first context was trained once and left without the
    restart that Algorithm 1 (line 5, ``t <- 0``) makes after every retraining. The module's own
    argument for training it unconditionally is that Omega = 0 makes the detector fire there, and a
    firing is followed by a restart in the same context; without it a first context the policy is
    still unsure on (e.g. c near 1) never gets its further requests. With a detector that always
    fires and a cap of 2, position 0 must get two requests and one capped restart, like the
    others."""
    gate = DetectorGate(detector=ALWAYS_FIRES, protocol="paper", max_requests_per_context=2)
    result = run(gate)
    visits = [(v.position, v.attempt, v.fired, v.requested) for v in result.ledger.visits]
    assert visits[:3] == [(0, 0, False, True), (0, 1, True, True), (0, 2, True, False)]
    assert result.ledger.requested_positions() == [0, 0, 1, 1, 2, 2]
    # The restarts at position 0 are recorded probes, so the replay reproduces them too.
    replayed = replay_visits(result.ledger.visits, ALWAYS_FIRES)
    assert replayed == [(v.fired, v.fire_step) for v in result.ledger.visits]
    # The original code's protocol keeps its single unconditional training at position 0.
    code = run(DetectorGate.thakur2019_code(c=1e-9, m=1, t_start=1))
    assert [(v.position, v.attempt) for v in code.ledger.visits] == [(0, 0), (1, 0), (2, 0)]


@pytest.mark.parametrize("seed", [1.5, True, "0", -1])
def test_run_learner_rejects_a_seed_that_is_not_a_non_negative_int(seed):
    """Finding: ``derive_seed`` ran ``int()`` over its integer parts, so ``run_learner(seed=1.5)``
    silently ran seed 1 (and ``True`` seed 1); a string seed was hashed like a name, and a negative
    one failed deep inside NumPy after the first fit had been set up. Every seed of the run derives
    from this one, so a wrong one must be refused up front with a message naming it."""
    error = ValueError if isinstance(seed, int) and not isinstance(seed, bool) else TypeError
    with pytest.raises(error, match="seed"):
        run(DetectorGate(detector=ALWAYS_FIRES), seed=seed)


def test_derive_seed_refuses_parts_it_would_truncate():
    """Finding (same cause): ``derive_seed(1.5, ...) == derive_seed(1, ...)``."""
    with pytest.raises(TypeError, match="derive_seed"):
        derive_seed(1.5, "fit")
    with pytest.raises(TypeError, match="derive_seed"):
        derive_seed(True, "fit")
    with pytest.raises(ValueError, match="derive_seed"):
        derive_seed(-1, "fit")
    assert derive_seed(np.int64(3), "fit") == derive_seed(3, "fit")


def test_every_requested_policy_is_evaluated():
    """Finding (fixed): the issue asks for an evaluation "after every context step (or request)",
    but ``run_learner`` evaluated once per position. Under the paper protocol a position can make
    several requests, and the policies in between are never evaluated: here positions make two
    requests each, so no evaluation has exactly 1, 3 or 5 requests, and the paper's Fig. 4
    metric ("the controller right after the 2nd request") is undefined whenever the 2nd request
    is not the last one at its position (the issue checks then fail with "never had exactly two
    requests" instead of comparing anything). Now every request and every position is evaluated,
    once per distinct (position, requests so far)."""
    gate = DetectorGate(detector=ALWAYS_FIRES, protocol="paper", max_requests_per_context=2)
    result = run(gate)
    keys = [(position, n) for position, n, _ in result.evaluations]
    assert keys == [(0, 1), (0, 2), (1, 3), (1, 4), (2, 5), (2, 6)]
    assert len(set(keys)) == len(keys)
    # The evaluation after request k is a fresh rollout of the policy retrained k times.
    rewards = [summed_mean_reward(result.evaluation_after_requests(k)) for k in range(1, 7)]
    assert len(set(rewards)) > 1
    assert result.evaluation_after_position(1) is result.evaluation_after_requests(4)
    with pytest.raises(ValueError, match="no evaluation after 7 requests"):
        result.evaluation_after_requests(7)
    with pytest.raises(TypeError, match="LearnerResult: num_requests"):
        result.evaluation_after_requests(True)
    with pytest.raises(TypeError, match="LearnerResult: position"):
        result.evaluation_after_position(1.0)


def test_a_position_without_a_request_reuses_the_last_evaluation():
    """The policy does not change at a position without a request, and every evaluation uses the
    same seeds, so its entry is the previous evaluation (not a second identical rollout)."""
    result = run(DetectorGate(detector=DetectorConfig(c=1e9, m=1, t_start=1)))
    assert result.ledger.requested_positions() == [0]
    assert [(p, n) for p, n, _ in result.evaluations] == [(0, 1), (1, 1), (2, 1)]
    first = result.evaluations[0][2]
    assert all(evaluation is first for _, _, evaluation in result.evaluations)
    # Rolling out again gives exactly that result.
    again = run(DetectorGate(detector=DetectorConfig(c=1e9, m=1, t_start=1)))
    np.testing.assert_array_equal(again.evaluations[0][2].rewards, first.rewards)


def test_replay_honours_the_omega_rule_it_is_given():
    """Finding: the issue asks to replay any (c, m, t_start, Omega rule) on a run's traces, but
    ``replay_visits`` took Omega as recorded and ignored ``config.omega_rule``, so replaying a
    "max" run with the "mean" rule silently gave the "max" answer. The run now keeps, per visit,
    the trained contexts' mean uncertainties behind its Omega, and the replay recombines them with
    the rule it is given."""
    detector = DetectorConfig(c=1.0, m=3, t_start=1, omega_rule="max")
    sequence = [FAMILY.make_context(mass=m) for m in (60.0, 5.0, 30.0, 100.0)]
    result = run(DetectorGate(detector=detector, protocol="thakur2019-code"), sequence=sequence)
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


def test_the_original_codes_protocol_needs_the_max_rule():
    """Finding: ``DetectorGate(protocol="thakur2019-code")`` with the default ``DetectorConfig``
    (omega_rule "mean") silently ran the original's one-probe protocol with the paper's Omega,
    though the original code's Omega is the max over the trained contexts. Such a gate is refused,
    with the fix in the message, and ``DetectorGate.thakur2019_code`` builds the right one."""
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


def test_default_evaluation_is_on_all_listed_contexts_of_the_domain():
    """Finding: issue 5 asks for evaluation "on all contexts of the domain", but ``run_learner``
    evaluated only the distinct contexts of the sequence unless told otherwise. The default is now
    the domain's listed contexts (the sliding block's masses 1..100); ``eval_contexts=`` still
    overrides it."""
    config = replace(CONFIG, num_eval_episodes=1)
    listed = [c.id for c in FAMILY.contexts()]
    assert len(listed) == 100
    result = run(AlwaysGate(), sequence=SEQUENCE[:2], config=config)
    for _, _, evaluation in result.evaluations:
        assert list(dict.fromkeys(evaluation.context_ids.tolist())) == listed
    chosen = [FAMILY.make_context(mass=m) for m in (5.0, 100.0)]
    result = run(AlwaysGate(), sequence=SEQUENCE[:2], config=config, eval_contexts=chosen)
    ids = result.evaluations[-1][2].context_ids.tolist()
    assert list(dict.fromkeys(ids)) == [c.id for c in chosen]


def _bad_run(**kwargs):
    arguments = dict(sequence=SEQUENCE, gate=AlwaysGate())
    arguments.update(kwargs)
    gate = arguments.pop("gate")
    return run(gate, config=replace(CONFIG, num_eval_episodes=0), **arguments)


WINDOW = WindowConfig(size=2)
TRACES = np.ones((3, 4))


@pytest.mark.parametrize(
    ("make", "error", "message"),
    [
        pytest.param(
            lambda: ActiveLearnerConfig(window=WINDOW, num_eval_episodes=1.5),
            TypeError,
            "ActiveLearnerConfig: num_eval_episodes",
            id="num_eval_episodes-float",
        ),
        pytest.param(
            lambda: ActiveLearnerConfig(window=WINDOW, num_eval_episodes="2"),
            TypeError,
            "ActiveLearnerConfig: num_eval_episodes",
            id="num_eval_episodes-str",
        ),
        pytest.param(
            lambda: ActiveLearnerConfig(window=WINDOW, num_eval_episodes=True),
            TypeError,
            "ActiveLearnerConfig: num_eval_episodes",
            id="num_eval_episodes-bool",
        ),
        pytest.param(
            lambda: ActiveLearnerConfig(window=WINDOW, num_eval_episodes=-1),
            ValueError,
            "ActiveLearnerConfig: num_eval_episodes",
            id="num_eval_episodes-negative",
        ),
        pytest.param(
            lambda: ActiveLearnerConfig(window=WINDOW, num_samples=True),
            TypeError,
            "ActiveLearnerConfig: num_samples",
            id="num_samples-bool",
        ),
        pytest.param(
            lambda: ActiveLearnerConfig(window=WINDOW, horizon=2.5),
            TypeError,
            "ActiveLearnerConfig: horizon",
            id="horizon-float",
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
            lambda: DetectorConfig(c="1"), TypeError, "DetectorConfig: c must be", id="c-str"
        ),
        pytest.param(
            lambda: DetectorConfig(c=None), TypeError, "DetectorConfig: c must be", id="c-none"
        ),
        pytest.param(
            lambda: DetectorConfig(c=True), TypeError, "DetectorConfig: c must be", id="c-bool"
        ),
        pytest.param(
            lambda: DetectorConfig(m=True), TypeError, "DetectorConfig: m must be", id="m-bool"
        ),
        pytest.param(
            lambda: DetectorConfig(t_start=1.0),
            TypeError,
            "DetectorConfig: t_start must be",
            id="t_start-float",
        ),
        pytest.param(
            lambda: ActiveLearnerConfig(window=WINDOW, retrain=1),
            TypeError,
            "ActiveLearnerConfig: retrain must be one of",
            id="retrain-int",
        ),
        pytest.param(
            lambda: ActiveLearnerConfig(window=WINDOW, uncertainty="aleatoric"),
            ValueError,
            "ActiveLearnerConfig: uncertainty must be one of",
            id="uncertainty-unknown",
        ),
        pytest.param(
            lambda: ActiveLearnerConfig(window=WINDOW, demo_action_noise=True),
            TypeError,
            "ActiveLearnerConfig: demo_action_noise",
            id="demo_action_noise-bool",
        ),
        pytest.param(
            lambda: DetectorGate(detector=DetectorConfig(), protocol=None),
            TypeError,
            "DetectorGate: protocol",
            id="protocol-none",
        ),
        pytest.param(
            lambda: DetectorConfig(omega_rule=0),
            TypeError,
            "DetectorConfig: omega_rule",
            id="rule-int",
        ),
        pytest.param(
            lambda: OracleGate(fraction=0.0), ValueError, "OracleGate: fraction", id="fraction-zero"
        ),
        pytest.param(
            lambda: replay_detector(TRACES, DetectorConfig(), omega=0.1, lengths=[5, 1, 1]),
            ValueError,
            r"replay_detector: lengths must be an integer in \[0, 4\]",
            id="lengths-too-long",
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
            lambda: compute_omega([0.1], None), TypeError, "compute_omega: rule", id="rule-none"
        ),
        pytest.param(
            lambda: make_policy_fn(None, "aleatoric"),
            ValueError,
            "make_policy_fn: uncertainty must be one of",
            id="policy-fn-uncertainty",
        ),
        pytest.param(
            lambda: evaluate_random_actions(
                DOMAIN, SEQUENCE, num_episodes=1, seed=0.5, window=WINDOW
            ),
            TypeError,
            "evaluate_random_actions: seed",
            id="random-actions-seed-float",
        ),
        pytest.param(
            lambda: derive_seed(0, "fit", 2.0),
            TypeError,
            "derive_seed: parts must be an integer",
            id="derive_seed-float-part",
        ),
        pytest.param(
            lambda: _bad_run(sequence=["60", "65"]),
            TypeError,
            "run_learner: sequence must hold Context objects",
            id="sequence-of-strings",
        ),
        pytest.param(
            lambda: _bad_run(sequence="60"),
            TypeError,
            "run_learner: sequence must be a sequence of Context objects",
            id="sequence-string",
        ),
        pytest.param(
            lambda: _bad_run(eval_contexts=[SEQUENCE[0], 5.0]),
            TypeError,
            "run_learner: eval_contexts must hold Context objects",
            id="eval_contexts-of-numbers",
        ),
        pytest.param(
            lambda: _bad_run(eval_contexts=[]),
            ValueError,
            "run_learner: eval_contexts is empty",
            id="eval_contexts-empty",
        ),
        pytest.param(
            lambda: _bad_run(eval_contexts=[get_domain("Furuta").family.contexts()[0]]),
            ValueError,
            "do not belong to domain",
            id="eval_contexts-foreign",
        ),
    ],
)
def test_bad_input_gives_a_clear_error_naming_the_field(make, error, message):
    """Finding: bad values reached NumPy or Python internals (``"2" < 0``, ``np.isfinite("1")``,
    ``c.domain`` on a string, a broadcast of Omega to the wrong length, a replay of zero traces
    failing in ``UncertaintyDetector``) or were silently truncated (``lengths=[2.7]`` replayed 2
    steps), and bools passed for ints. Each is now refused up front by a TypeError (wrong type) or
    ValueError (value out of range) that names the function or class and the field."""
    with pytest.raises(error, match=message):
        make()


def test_the_controller_is_frozen_once_per_fit():
    """Finding: every probe, Omega update and evaluation froze a fresh controller from the same
    policy and seed (weight draws, for an exact GP a Cholesky factor), three or more times per
    request. Now one controller per fit serves them all (controllers draw nothing per call, so
    the results are the same; the BBB and Furuta issue checks ran unchanged)."""
    built = []

    class CountingPolicy(DistancePolicy):
        def controller(self, *, num_samples, seed):
            built.append(seed)
            return super().controller(num_samples=num_samples, seed=seed)

    gate = DetectorGate(detector=ALWAYS_FIRES, protocol="paper", max_requests_per_context=2)
    result = run_learner(
        DOMAIN,
        SEQUENCE,
        gate,
        make_policy=lambda d, a: CountingPolicy(input_dim=d, action_dim=a),
        fit_config=None,
        config=CONFIG,
        seed=0,
    )
    assert result.ledger.num_requests == 6
    assert len(built) == result.ledger.num_requests
