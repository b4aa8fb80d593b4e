"""A policy acting in the envs and its evaluation (lfd.evaluation)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lfd.evaluation import (
    evaluate_random_actions,
    make_policy_fn,
    mean_reward_by_context,
    summed_mean_reward,
)
from lfd.gates import AlwaysGate
from models.predictive import PredictiveDistribution
from tests.lfd.cheap_learner import CONFIG, DOMAIN, EVAL, SEQUENCE, WINDOW, run_cheap_learner


def test_random_actions_baseline_and_reward_summaries():
    random = evaluate_random_actions(DOMAIN, EVAL, num_episodes=2, seed=0, window=CONFIG.window)
    assert random.uncertainty is None and random.num_rows == 2 * len(EVAL)
    assert (np.abs(random.actions[random.active]) <= 1).all()
    per_context = mean_reward_by_context(random)
    assert list(per_context) == [c.id for c in EVAL]
    assert summed_mean_reward(random) == pytest.approx(sum(per_context.values()))
    learned = run_cheap_learner(AlwaysGate()).evaluations[-1][2]
    assert summed_mean_reward(learned) > summed_mean_reward(random)


def test_policy_fn_acts_with_the_mean_and_reports_the_chosen_std():
    mean = torch.tensor([[0.5], [-1.0]], dtype=torch.float32)
    total = torch.tensor([[0.3], [0.4]], dtype=torch.float32)
    epistemic = torch.tensor([[0.1], [0.2]], dtype=torch.float32)

    def controller(windows):
        assert windows.dtype == torch.float64 and windows.shape == (2, 6)
        return PredictiveDistribution(mean=mean, std=total, epistemic_std=epistemic)

    windows = np.zeros((2, 6), dtype=np.float32)
    for kind, std in (("total", total), ("epistemic", epistemic)):
        actions, sigma = make_policy_fn(controller, kind)(windows)
        assert actions.dtype == sigma.dtype == np.float64
        np.testing.assert_array_equal(actions, mean.double().numpy())
        np.testing.assert_array_equal(sigma, std.double().numpy())

    def without_epistemic(windows):
        return PredictiveDistribution(mean=mean, std=total)

    with pytest.raises(ValueError, match="reports no epistemic_std"):
        make_policy_fn(without_epistemic, "epistemic")(windows)


@pytest.mark.parametrize(
    ("make", "error", "message"),
    [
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
    ],
)
def test_bad_input_is_refused_naming_the_field(make, error, message):
    with pytest.raises(error, match=message):
        make()
