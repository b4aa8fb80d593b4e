"""The one-import entry point (lfd.active): every public name of the learner, from its home."""

from __future__ import annotations

import importlib

import lfd.active

HOMES = {
    "lfd.config": ["ActiveLearnerConfig"],
    "lfd.evaluation": [
        "evaluate_policy",
        "evaluate_random_actions",
        "make_policy_fn",
        "mean_reward_by_context",
        "summed_mean_reward",
    ],
    "lfd.gates": [
        "AlwaysGate",
        "ConformalGate",
        "DetectorGate",
        "OracleGate",
        "QuantileGate",
        "ScheduleGate",
        "matching_random_schedule",
        "random_request_positions",
    ],
    "lfd.learner": ["run_learner"],
    "lfd.results": ["LearnerResult"],
    "lfd.seeds": ["derive_seed"],
}


def test_lfd_active_exports_each_public_name_from_its_home_module():
    exported = sorted(name for names in HOMES.values() for name in names)
    assert sorted(lfd.active.__all__) == exported
    for home, names in HOMES.items():
        module = importlib.import_module(home)
        for name in names:
            assert name in module.__all__, (home, name)
            assert getattr(lfd.active, name) is getattr(module, name), (home, name)
