"""Deep-ensemble training: determinism, NaN stop, records, config checks."""

from __future__ import annotations

import pytest
import torch

from inference.ensemble import DeepEnsembleFitConfig, gaussian_nll
from inference.fit import NonFiniteLossError, fit
from models.ensemble import DeepEnsembleConfig, DeepEnsemblePolicy
from tests.models.policy_factories import make_sine_data


def ensemble(num_members: int = 3) -> DeepEnsemblePolicy:
    return DeepEnsemblePolicy(
        input_dim=1,
        action_dim=1,
        config=DeepEnsembleConfig(num_members=num_members, hidden_sizes=(16,)),
        dtype=torch.float64,
    )


def test_same_seed_same_ensemble_and_records():
    x, y = make_sine_data(100)
    config = DeepEnsembleFitConfig(num_steps=20, batch_size=32)
    a, b, c = ensemble(), ensemble(), ensemble()
    result = fit(a, x, y, config=config, seed=3)
    fit(b, x, y, config=config, seed=3)
    fit(c, x, y, config=config, seed=4)
    for wa, wb, wc in zip(a.network.weights, b.network.weights, c.network.weights, strict=True):
        assert torch.equal(wa, wb) and not torch.equal(wa, wc)
    assert result.method == "deep-ensemble-nll" and result.num_steps == 20
    assert len(result.details["member_final_losses"]) == 3
    assert result.details["num_epochs"] == pytest.approx(20 * 32 / 100)


def test_loss_decreases_and_is_the_gaussian_nll():
    x, y = make_sine_data(100)
    result = fit(ensemble(), x, y, config=DeepEnsembleFitConfig(num_steps=200, learning_rate=1e-2))
    assert sum(result.losses[-10:]) / 10 < sum(result.losses[:10]) / 10 - 0.5
    mean = torch.zeros(2, 3, 1, dtype=torch.float64)
    var = torch.full((2, 3, 1), 4.0, dtype=torch.float64)
    target = torch.ones(2, 3, 1, dtype=torch.float64)
    expected = torch.distributions.Normal(0.0, 2.0).log_prob(torch.tensor(1.0)).neg()
    torch.testing.assert_close(gaussian_nll(mean, var, target), expected.expand(2).double())


def test_divergent_training_stops_with_a_clear_error():
    """Unstandardised targets of order 1e25 square to inf in float32: a finite dataset whose
    loss is not; the fit must stop at once, naming the step."""
    x, y = make_sine_data(100, dtype=torch.float32)
    policy = DeepEnsemblePolicy(
        input_dim=1, action_dim=1, config=DeepEnsembleConfig(standardize_targets=False)
    )
    with pytest.raises(NonFiniteLossError, match="training loss became inf at step 0"):
        fit(policy, x, 1e25 * y, config=DeepEnsembleFitConfig(num_steps=5))
    # A step size far too large diverges too (float32, two hidden layers).
    policy = DeepEnsemblePolicy(
        input_dim=1, action_dim=1, config=DeepEnsembleConfig(num_members=3, hidden_sizes=(16, 16))
    )
    with pytest.raises(NonFiniteLossError, match="training loss became"):
        fit(policy, x, y, config=DeepEnsembleFitConfig(num_steps=50, learning_rate=1e6))


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"num_steps": 0}, ValueError, "num_steps"),
        ({"batch_size": 0}, ValueError, "batch_size"),
        ({"learning_rate": -1.0}, ValueError, "learning_rate"),
        ({"weight_decay": -1.0}, ValueError, "weight_decay"),
        ({"bootstrap": "yes"}, TypeError, "bootstrap"),
        ({"num_steps": True}, TypeError, "num_steps"),
        ({"learning_rate": float("nan")}, ValueError, "learning_rate must be a finite number"),
    ],
)
def test_fit_config_refuses_wrong_types_and_values(kwargs, error, message):
    with pytest.raises(error, match=message):
        DeepEnsembleFitConfig(**kwargs)


def test_wrong_config_type_raises_type_error():
    x, y = make_sine_data(10)
    with pytest.raises(TypeError, match="DeepEnsembleFitConfig"):
        fit(ensemble(), x, y, config=object())
