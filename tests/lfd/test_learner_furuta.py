"""The active learner with a real BBB policy on the Furuta pendulum: [similar, similar, different].

The sequence is tip weights 0 g, 10 g, 70 g (listed contexts "0", "1", "5"). A BBB policy that
imitates the 0 g expert also swings up and balances the 10 g pendulum, with the same uncertainty,
and fails on the 70 g one, with about three times the mean uncertainty
(benchmarks/results/furuta_transfer.json). So the active learner (paper protocol) requests on the
first and third contexts, the naive learner on the first and second, and after two requests the
active learner does better summed over all seven listed contexts (4 episodes each).

Detector settings, chosen from recorded traces: with these learner settings and seeds 0..4, the
probes at positions 1 and 2 of runs whose detector never fires, replayed offline with
``lfd.detector.replay_detector``. With ``m = 10`` and ``t_start = 150`` (1.5 s: the swing-up is
over for the trained tip by then) the largest smoothed sigma relative to Omega was 0.84..1.13 on
the 10 g probe and 3.3..4.8 on the 70 g probe; ``c = 2`` sits near the geometric middle of that
gap. Earlier the swing-up itself is uncertain on every context (up to 4.5 on the 10 g probe before
step 100), which is why the decision waits. The 100 g context is not used as the "different" one:
after training on 0 g and 100 g the restarted probe on 100 g kept firing (three requests there).

Seeds 0..4 all pass (the test fixes seed 0, the one with the smallest margin: summed mean reward
-2029 active against -2278 naive; seeds 1..4: -1380/-2099, -1219/-2433, -1227/-2332,
-1302/-2266). Both learners together take 52..59 s on the shared, loaded 2-core machine (about
42 s of CPU).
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
    LearnerResult,
    run_learner,
    summed_mean_reward,
)
from lfd.detector import DetectorConfig
from models import BBBConfig, BBBPolicy

SEED = 0
SEQUENCE_LABELS = ("0", "1", "5")  # tip weights 0 g, 10 g, 70 g
DETECTOR = DetectorConfig(c=2.0, m=10, t_start=150)
CONFIG = ActiveLearnerConfig(
    window=WindowConfig(size=2),
    num_demos_per_request=20,
    demo_action_noise=0.2,  # DART: without it, cloned policies never swing up
    num_eval_episodes=4,
    omega_num_episodes=2,
    num_samples=25,
)
FIT_CONFIG = SVIConfig(num_epochs=60, batch_size=512, learning_rate=1e-2, final_learning_rate=1e-3)


def make_policy(input_dim: int, action_dim: int) -> BBBPolicy:
    return BBBPolicy(
        input_dim=input_dim,
        action_dim=action_dim,
        config=BBBConfig(hidden_sizes=(128, 128), init_scale=1e-3, noise_scale=0.01),
    )


def run_active_and_naive(seed: int) -> tuple[LearnerResult, LearnerResult]:
    """The active (detector, paper protocol) and naive learners on the issue's sequence."""
    domain = get_domain("Furuta")
    contexts = {c.label: c for c in domain.family.contexts()}
    sequence = [contexts[label] for label in SEQUENCE_LABELS]

    def run(gate, visited):
        return run_learner(
            domain,
            visited,
            gate,
            make_policy=make_policy,
            fit_config=FIT_CONFIG,
            config=CONFIG,
            seed=seed,
            eval_contexts=list(contexts.values()),
        )

    active = run(DetectorGate(detector=DETECTOR, protocol="paper"), sequence)
    # The naive learner's second request is at position 1: the third context adds nothing here.
    naive = run(AlwaysGate(), sequence[:2])
    return active, naive


def reward_after_two_requests(result: LearnerResult) -> float:
    return summed_mean_reward(result.evaluation_after_requests(2))


@pytest.mark.slow
def test_furuta_active_learner_beats_naive_after_two_requests():
    active, naive = run_active_and_naive(SEED)
    assert active.ledger.requested_positions()[:2] == [0, 2]
    assert naive.ledger.requested_positions() == [0, 1]
    assert reward_after_two_requests(active) > reward_after_two_requests(naive)
