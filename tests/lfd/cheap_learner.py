"""The sliding-block setting the learner tests share, run with the cheap DistancePolicy.

Three contexts met in order (masses 60, 65, 5: similar, similar, different), five evaluation
masses, small learner settings and :func:`run_cheap_learner`, so a whole learner run takes
seconds and the tests exercise the loop's logic; the runs with a real BBB policy are in
``test_learner_bbb.py`` and ``test_learner_furuta.py``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from envs.contexts import Context
from envs.domains import get_domain
from envs.windows import WindowConfig
from lfd.config import ActiveLearnerConfig
from lfd.detector import DetectorConfig
from lfd.learner import run_learner
from lfd.results import LearnerResult
from tests.lfd.distance_policy import DistancePolicy

DOMAIN = get_domain("SlidingBlock")
FAMILY = DOMAIN.family
SEQUENCE = [FAMILY.make_context(mass=m) for m in (60.0, 65.0, 5.0)]
EVAL = [FAMILY.make_context(mass=m) for m in (5.0, 30.0, 60.0, 65.0, 100.0)]
WINDOW = WindowConfig(size=2)
CONFIG = ActiveLearnerConfig(
    window=WINDOW,
    num_demos_per_request=8,
    num_eval_episodes=3,
    omega_num_episodes=3,
    num_samples=4,
)
DETECTOR = DetectorConfig(c=4.0, m=5, t_start=10)
"""Quiet on mass 65 after training on 60, fires on mass 5."""
ALWAYS_FIRES = DetectorConfig(c=1e-9, m=1, t_start=1)
NEVER_FIRES = DetectorConfig(c=1e9, m=1, t_start=1)


def make_distance_policy(input_dim: int, action_dim: int) -> DistancePolicy:
    return DistancePolicy(input_dim=input_dim, action_dim=action_dim)


def run_cheap_learner(
    gate,
    *,
    sequence: Sequence[Context] = SEQUENCE,
    config: ActiveLearnerConfig = CONFIG,
    seed=0,
    eval_contexts: Sequence[Context] | None = EVAL,
    make_policy: Callable[[int, int], DistancePolicy] = make_distance_policy,
) -> LearnerResult:
    """``run_learner`` on the shared setting (``eval_contexts=None``: the domain's default)."""
    return run_learner(
        DOMAIN,
        sequence,
        gate,
        make_policy=make_policy,
        fit_config=None,
        config=config,
        seed=seed,
        eval_contexts=eval_contexts,
    )
