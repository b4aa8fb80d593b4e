"""The learner settings (lfd.config): every field is checked, naming it."""

from __future__ import annotations

import pytest

from lfd.config import ActiveLearnerConfig
from tests.lfd.cheap_learner import WINDOW


@pytest.mark.parametrize(
    ("fields", "error", "message"),
    [
        pytest.param(
            {"num_demos_per_request": 0},
            ValueError,
            "ActiveLearnerConfig: num_demos_per_request",
            id="num_demos_per_request-zero",
        ),
        pytest.param(
            {"num_eval_episodes": 1.5},
            TypeError,
            "ActiveLearnerConfig: num_eval_episodes",
            id="num_eval_episodes-float",
        ),
        pytest.param(
            {"num_eval_episodes": "2"},
            TypeError,
            "ActiveLearnerConfig: num_eval_episodes",
            id="num_eval_episodes-str",
        ),
        pytest.param(
            {"num_eval_episodes": True},
            TypeError,
            "ActiveLearnerConfig: num_eval_episodes",
            id="num_eval_episodes-bool",
        ),
        pytest.param(
            {"num_eval_episodes": -1},
            ValueError,
            "ActiveLearnerConfig: num_eval_episodes",
            id="num_eval_episodes-negative",
        ),
        pytest.param(
            {"num_samples": True},
            TypeError,
            "ActiveLearnerConfig: num_samples",
            id="num_samples-bool",
        ),
        pytest.param(
            {"horizon": 2.5}, TypeError, "ActiveLearnerConfig: horizon", id="horizon-float"
        ),
        pytest.param(
            {"retrain": 1},
            TypeError,
            "ActiveLearnerConfig: retrain must be one of",
            id="retrain-int",
        ),
        pytest.param(
            {"uncertainty": "aleatoric"},
            ValueError,
            "ActiveLearnerConfig: uncertainty must be one of",
            id="uncertainty-unknown",
        ),
        pytest.param(
            {"demo_action_noise": -0.1},
            ValueError,
            "ActiveLearnerConfig: demo_action_noise",
            id="demo_action_noise-negative",
        ),
        pytest.param(
            {"demo_action_noise": float("nan")},
            ValueError,
            "ActiveLearnerConfig: demo_action_noise",
            id="demo_action_noise-nan",
        ),
        pytest.param(
            {"demo_action_noise": "0.1"},
            TypeError,
            "ActiveLearnerConfig: demo_action_noise",
            id="demo_action_noise-str",
        ),
        pytest.param(
            {"demo_action_noise": True},
            TypeError,
            "ActiveLearnerConfig: demo_action_noise",
            id="demo_action_noise-bool",
        ),
    ],
)
def test_a_bad_field_is_refused_naming_it(fields, error, message):
    """A wrong type is a TypeError, a wrong value a ValueError; both name the field."""
    with pytest.raises(error, match=message):
        ActiveLearnerConfig(window=WINDOW, **fields)
