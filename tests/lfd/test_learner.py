"""The learner loop (lfd.learner.run_learner) on the sliding block with the cheap policy.

The policy is tests/lfd/distance_policy.py (ridge regression whose uncertainty is the distance to
the training windows), so these tests exercise the loop's logic in seconds; the runs with a real
BBB policy are in test_learner_bbb.py and test_learner_furuta.py. What each gate decides is in
test_gates.py.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace

import numpy as np
import pytest

import lfd.learner
from envs.domains import get_domain
from lfd.detector import DetectorConfig
from lfd.evaluation import summed_mean_reward
from lfd.gates import AlwaysGate, DetectorGate, ScheduleGate
from lfd.learner import run_learner
from lfd.ledger import VisitRecord
from tests.lfd.cheap_learner import (
    ALWAYS_FIRES,
    CONFIG,
    DETECTOR,
    DOMAIN,
    FAMILY,
    NEVER_FIRES,
    SEQUENCE,
    run_cheap_learner,
)
from tests.lfd.distance_policy import DistancePolicy


def test_active_learner_skips_the_similar_context_and_requests_the_different_one():
    # The original code's protocol with its max rule (only one context is trained before the
    # probes here, so max and mean give the same Omega).
    result = run_cheap_learner(
        DetectorGate.thakur2019_code(c=DETECTOR.c, m=DETECTOR.m, t_start=DETECTOR.t_start)
    )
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


def test_same_seed_gives_identical_ledgers_and_evaluations():
    gate = DetectorGate(detector=DETECTOR)
    first, second = run_cheap_learner(gate), run_cheap_learner(gate)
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
    other = run_cheap_learner(gate, seed=1)
    assert not np.array_equal(other.evaluations[0][2].rewards, first.evaluations[0][2].rewards)
    # The arrays compared above do depend on the seed.
    assert not np.array_equal(other.ledger.visits[1].trace, first.ledger.visits[1].trace)
    assert not np.array_equal(
        other.ledger.visits[1].omega_inputs, first.ledger.visits[1].omega_inputs
    )


def test_learners_requesting_the_same_context_get_the_same_demonstrations():
    active = run_cheap_learner(DetectorGate(detector=DETECTOR))
    naive = run_cheap_learner(AlwaysGate())
    assert active.ledger.requests[0].demo_seed == naive.ledger.requests[0].demo_seed
    assert active.ledger.requests[1].demo_seed == naive.ledger.requests[2].demo_seed
    # The first retraining sees the same data with the same fit seed: the same policy.
    np.testing.assert_array_equal(active.evaluations[0][2].rewards, naive.evaluations[0][2].rewards)


def test_demo_action_noise_gives_dart_demonstrations(monkeypatch):
    """``demo_action_noise`` reaches every request's demonstrations: noisy actions, clean labels."""
    collected = []
    real = lfd.learner.collect_demonstrations

    def spy(*args, **kwargs):
        episodes = real(*args, **kwargs)
        collected.append((kwargs["action_noise"], episodes))
        return episodes

    monkeypatch.setattr(lfd.learner, "collect_demonstrations", spy)
    noisy = run_cheap_learner(AlwaysGate(), config=replace(CONFIG, demo_action_noise=0.3))
    assert [noise for noise, _ in collected] == [0.3, 0.3, 0.3]
    for _, episodes in collected:
        for ep in episodes:
            assert ep.expert_actions is not None and not np.array_equal(ep.actions, ep.targets)
    collected.clear()
    clean = run_cheap_learner(AlwaysGate())
    assert [noise for noise, _ in collected] == [0.0, 0.0, 0.0]
    assert all(ep.expert_actions is None for _, episodes in collected for ep in episodes)
    # Same seeds and sizes, different data: different policies.
    sizes = [r.dataset_size_after for r in noisy.ledger.requests]
    assert sizes == [r.dataset_size_after for r in clean.ledger.requests]
    assert not np.array_equal(noisy.evaluations[-1][2].rewards, clean.evaluations[-1][2].rewards)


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
        run_cheap_learner(AlwaysGate(), config=replace(CONFIG, retrain="warm"))


def test_every_requested_policy_is_evaluated():
    """The policy is evaluated after every request and at the end of every position, once per
    distinct (position, requests so far). Under the paper protocol a position can make several
    requests: here each makes two, and the policy right after each of the six requests (the
    paper's Fig. 4 metric, "the controller after k requests") has its own evaluation."""
    gate = DetectorGate(detector=ALWAYS_FIRES, protocol="paper", max_requests_per_context=2)
    result = run_cheap_learner(gate)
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
    result = run_cheap_learner(DetectorGate(detector=NEVER_FIRES))
    assert result.ledger.requested_positions() == [0]
    assert [(p, n) for p, n, _ in result.evaluations] == [(0, 1), (1, 1), (2, 1)]
    first = result.evaluations[0][2]
    assert all(evaluation is first for _, _, evaluation in result.evaluations)
    # Rolling out again gives exactly that result.
    again = run_cheap_learner(DetectorGate(detector=NEVER_FIRES))
    np.testing.assert_array_equal(again.evaluations[0][2].rewards, first.rewards)


def test_default_evaluation_is_on_all_listed_contexts_of_the_domain():
    """Without ``eval_contexts`` the policy is evaluated on the domain's listed contexts (the
    sliding block's masses 1..100), not only on those of the sequence; ``eval_contexts=``
    overrides it."""
    config = replace(CONFIG, num_eval_episodes=1)
    listed = [c.id for c in FAMILY.contexts()]
    assert len(listed) == 100
    result = run_cheap_learner(
        AlwaysGate(), sequence=SEQUENCE[:2], config=config, eval_contexts=None
    )
    for _, _, evaluation in result.evaluations:
        assert list(dict.fromkeys(evaluation.context_ids.tolist())) == listed
    chosen = [FAMILY.make_context(mass=m) for m in (5.0, 100.0)]
    result = run_cheap_learner(
        AlwaysGate(), sequence=SEQUENCE[:2], config=config, eval_contexts=chosen
    )
    ids = result.evaluations[-1][2].context_ids.tolist()
    assert list(dict.fromkeys(ids)) == [c.id for c in chosen]


def test_the_controller_is_frozen_once_per_fit():
    """One controller per fit serves Omega, every probe and every evaluation until the next fit:
    controllers draw nothing per call, so freezing a new one (weight draws; an exact GP's
    Cholesky factor) for each would only repeat the same work."""
    built = []

    class CountingPolicy(DistancePolicy):
        def controller(self, *, num_samples, seed):
            built.append(seed)
            return super().controller(num_samples=num_samples, seed=seed)

    gate = DetectorGate(detector=ALWAYS_FIRES, protocol="paper", max_requests_per_context=2)
    result = run_cheap_learner(
        gate, make_policy=lambda d, a: CountingPolicy(input_dim=d, action_dim=a)
    )
    assert result.ledger.num_requests == 6
    assert len(built) == result.ledger.num_requests


@pytest.mark.parametrize("seed", [1.5, True, "0", -1])
def test_run_learner_refuses_a_seed_that_is_not_a_non_negative_int(seed):
    """Every seed of the run derives from this one, so a float, bool or string seed (a TypeError)
    or a negative one (a ValueError) is refused before any work, naming it."""
    error = ValueError if isinstance(seed, int) and not isinstance(seed, bool) else TypeError
    with pytest.raises(error, match="seed"):
        run_cheap_learner(DetectorGate(detector=ALWAYS_FIRES), seed=seed)


def _run_without_evaluations(**kwargs):
    arguments = {"sequence": SEQUENCE, "gate": AlwaysGate()}
    arguments.update(kwargs)
    gate = arguments.pop("gate")
    return run_cheap_learner(gate, config=replace(CONFIG, num_eval_episodes=0), **arguments)


@pytest.mark.parametrize(
    ("make", "error", "message"),
    [
        pytest.param(
            lambda: _run_without_evaluations(sequence=[]),
            ValueError,
            "run_learner: sequence is empty",
            id="sequence-empty",
        ),
        pytest.param(
            lambda: _run_without_evaluations(sequence=[get_domain("Furuta").family.contexts()[0]]),
            ValueError,
            "run_learner: sequence item 0: .*belongs to another domain",
            id="sequence-foreign",
        ),
        pytest.param(
            lambda: _run_without_evaluations(gate=ScheduleGate(positions=(0, 5))),
            ValueError,
            "run_learner: schedule positions",
            id="schedule-positions-beyond-sequence",
        ),
        pytest.param(
            lambda: _run_without_evaluations(sequence=["60", "heavy"]),
            ValueError,
            "run_learner: sequence item 1: .*heavy",
            id="sequence-unknown-label",
        ),
        pytest.param(
            lambda: _run_without_evaluations(sequence="60"),
            TypeError,
            "run_learner: sequence must be a sequence of contexts",
            id="sequence-string",
        ),
        pytest.param(
            lambda: _run_without_evaluations(eval_contexts=[SEQUENCE[0], 5.0]),
            TypeError,
            "run_learner: eval_contexts item 1: .*context must be",
            id="eval_contexts-of-numbers",
        ),
        pytest.param(
            lambda: _run_without_evaluations(eval_contexts=[]),
            ValueError,
            "run_learner: eval_contexts is empty",
            id="eval_contexts-empty",
        ),
        pytest.param(
            lambda: _run_without_evaluations(
                eval_contexts=[get_domain("Furuta").family.contexts()[0]]
            ),
            ValueError,
            "run_learner: eval_contexts item 0: .*belongs to another domain",
            id="eval_contexts-foreign",
        ),
        pytest.param(
            lambda: _run_without_evaluations(gate=DetectorConfig()),
            TypeError,
            "run_learner: unknown gate DetectorConfig",
            id="gate-not-a-gate",
        ),
    ],
)
def test_bad_run_arguments_are_refused_naming_the_field(make, error, message):
    """Refused up front by a TypeError (wrong type) or a ValueError (wrong value) naming
    ``run_learner`` and the argument, before any demonstration is collected."""
    with pytest.raises(error, match=message):
        make()


def test_contexts_may_be_given_in_any_form_the_domain_resolves():
    from lfd.learner import _check_contexts

    domain = get_domain("SlidingBlock")
    mass = domain.family.make_context
    resolved = _check_contexts("run_learner", "sequence", ["60", {"mass": 65.0}, 4], domain)
    assert resolved == [mass(mass=60.0), mass(mass=65.0), mass(mass=5.0)]
    assert [c.label for c in resolved] == ["60", "65", "5"]
