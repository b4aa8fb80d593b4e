"""The active learner in one import: the loop, its gates, its settings, results and evaluation.

``from lfd.active import ActiveLearnerConfig, DetectorGate, run_learner`` is the import the README
uses; each name lives in the module of its idea:

* :mod:`lfd.learner`: :func:`run_learner`, the loop of the paper's Algorithm 1 and its baselines;
* :mod:`lfd.gates`: when to request (:class:`DetectorGate`, :class:`ConformalGate`,
  :class:`QuantileGate`, :class:`AlwaysGate`, :class:`ScheduleGate`, :class:`OracleGate`) and
  the random-request budgets (:func:`random_request_positions`, :func:`matching_random_schedule`);
* :mod:`lfd.config`: :class:`ActiveLearnerConfig`, the settings every learner shares;
* :mod:`lfd.results`: :class:`LearnerResult`, what a run produced;
* :mod:`lfd.evaluation`: the policy as an env callable (:func:`make_policy_fn`), seeded
  evaluations (:func:`evaluate_policy`, :func:`evaluate_random_actions`) and their reward
  summaries (:func:`mean_reward_by_context`, :func:`summed_mean_reward`);
* :mod:`lfd.seeds`: :func:`derive_seed`.

The detector is :mod:`lfd.detector` and the request ledger :mod:`lfd.ledger`.
"""

from __future__ import annotations

from lfd.config import ActiveLearnerConfig
from lfd.evaluation import (
    evaluate_policy,
    evaluate_random_actions,
    make_policy_fn,
    mean_reward_by_context,
    summed_mean_reward,
)
from lfd.gates import (
    AlwaysGate,
    ConformalGate,
    DetectorGate,
    OracleGate,
    QuantileGate,
    ScheduleGate,
    matching_random_schedule,
    random_request_positions,
)
from lfd.learner import run_learner
from lfd.results import LearnerResult
from lfd.seeds import derive_seed

__all__ = [
    "ActiveLearnerConfig",
    "AlwaysGate",
    "ConformalGate",
    "DetectorGate",
    "LearnerResult",
    "OracleGate",
    "QuantileGate",
    "ScheduleGate",
    "derive_seed",
    "evaluate_policy",
    "evaluate_random_actions",
    "make_policy_fn",
    "matching_random_schedule",
    "mean_reward_by_context",
    "random_request_positions",
    "run_learner",
    "summed_mean_reward",
]
