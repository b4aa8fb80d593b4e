"""The active learner with a real BBB policy on the sliding block: [similar, similar, different].

The active learner requests on the first and third contexts (the second is similar enough to the
first for the detector to stay quiet), the naive learner on the first and second, and after two
requests the active learner does better summed over all evaluation contexts.
"""

from __future__ import annotations

import pytest

from envs.domains import get_domain
from envs.windows import WindowConfig
from inference.svi import SVIConfig
from lfd.active import (
    ActiveLearnerConfig,
    AlwaysGate,
    DetectorGate,
    run_learner,
    summed_mean_reward,
)
from lfd.detector import DetectorConfig
from models import BBBConfig, BBBPolicy


def reward_after_two_requests(result) -> float:
    return summed_mean_reward(result.evaluation_after_requests(2))


@pytest.mark.slow
def test_sliding_block_active_learner_beats_naive_after_two_requests():
    domain = get_domain("SlidingBlock")
    family = domain.family
    sequence = [family.make_context(mass=m) for m in (60.0, 65.0, 5.0)]
    evaluation = [family.make_context(mass=m) for m in (1, 5, 10, 20, 40, 60, 65, 80, 100)]
    config = ActiveLearnerConfig(
        window=WindowConfig(size=2),
        demo_initial_states="thakur2019-grid",  # each request adds the original's 36 episodes
        num_eval_episodes=4,
        omega_num_episodes=4,
        num_samples=50,
    )

    def make_policy(input_dim: int, action_dim: int) -> BBBPolicy:
        return BBBPolicy(
            input_dim=input_dim,
            action_dim=action_dim,
            config=BBBConfig(hidden_sizes=(50, 50), init_scale=1e-3, noise_scale=0.01),
        )

    fit_config = SVIConfig(num_epochs=300, batch_size=128)

    def run(gate, contexts):
        return run_learner(
            domain,
            contexts,
            gate,
            make_policy=make_policy,
            fit_config=fit_config,
            config=config,
            seed=0,
            eval_contexts=evaluation,
        )

    detector = DetectorConfig(c=3.0, m=5, t_start=3)
    active = run(DetectorGate(detector=detector, protocol="paper"), sequence)
    # The naive learner's second request is at position 1: the third context adds nothing here.
    naive = run(AlwaysGate(), sequence[:2])
    assert active.ledger.requested_positions()[:2] == [0, 2]
    assert naive.ledger.requested_positions() == [0, 1]
    assert reward_after_two_requests(active) > reward_after_two_requests(naive)
