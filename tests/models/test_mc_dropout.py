"""MC-dropout: fit quality, masks as draws (batched equals the module's dropout), OOD report."""

from __future__ import annotations

import pyro
import pytest
import torch
from pyro import poutine

from inference.fit import fit
from inference.svi import SVIConfig
from models.mc_dropout import MCDropoutConfig, MCDropoutPolicy
from models.validation import seeded
from tests.models.policy_factories import make_sine_data

F64 = torch.float64


@pytest.fixture(scope="module")
def sine_dropout():
    """MC-dropout fitted once on the noisy sine (200 points, noise 0.1)."""
    pyro.clear_param_store()
    x, y = make_sine_data(200, noise_std=0.1, dtype=F64, seed=0)
    policy = MCDropoutPolicy(
        input_dim=1,
        action_dim=1,
        config=MCDropoutConfig(hidden_sizes=(32, 32), dropout_rate=0.1),
        dtype=F64,
    )
    fit(
        policy,
        x,
        y,
        config=SVIConfig(num_epochs=300, learning_rate=3e-2, final_learning_rate=3e-3),
        seed=0,
        progress=False,
    )
    return policy, x, y


def test_mc_dropout_fits_a_noisy_sine_to_the_noise_level(sine_dropout):
    """Predictive-mean RMSE < 0.15 against the noisy targets (noise std 0.1) and < 0.1 against
    the true function."""
    policy, x, y = sine_dropout
    assert (policy.predict(x, num_samples=500, seed=0).mean - y).square().mean().sqrt() < 0.15
    grid = torch.linspace(-1, 1, 101, dtype=F64)[:, None]
    pd = policy.predict(grid, num_samples=500, seed=0)
    assert (pd.mean - torch.sin(3 * grid)).square().mean().sqrt() < 0.1


def test_mc_dropout_ood_ratio_is_reported(sine_dropout, record_property):
    """Reported, not asserted: ReLU MC-dropout need not grow its uncertainty away from the data
    (Foong et al. 2019). Only finiteness and positivity are checked."""
    policy, *_ = sine_dropout
    grid = torch.linspace(-1, 1, 101, dtype=F64)[:, None]
    inside = policy.predict(grid, num_samples=1000, seed=1).epistemic_std.mean()
    outside = policy.predict(torch.tensor([[3.0]], dtype=F64), num_samples=1000, seed=1)
    ratio = float(outside.epistemic_std.mean() / inside)
    record_property("mc_dropout_ood_ratio", ratio)
    print(f"MC-dropout epistemic std ratio x=3 / mean over [-1, 1]: {ratio:.2f}")
    assert torch.isfinite(torch.tensor(ratio)) and ratio > 0


def test_predict_draws_are_dropout_masks_folded_into_the_weights(sine_dropout):
    """Exact: predict's draws equal the network evaluated with explicit masks on hidden units."""
    policy, *_ = sine_dropout
    x = torch.linspace(-1.5, 1.5, 7, dtype=F64)[:, None]
    num_samples = 64
    with seeded(11):
        masks = policy.draw_dropout_masks(num_samples)
    assert [tuple(m.shape) for m in masks] == [(num_samples, 32), (num_samples, 32)]
    keep = 1 - policy.config.dropout_rate
    assert set(torch.unique(masks[0]).tolist()) <= {0.0, 1 / keep}

    g = policy.guide
    h = policy.input_normalizer.transform(x)
    h = torch.relu(h @ g.weight_loc[0].T + g.bias_loc[0]).unsqueeze(0) * masks[0].unsqueeze(1)
    h = torch.relu(h @ g.weight_loc[1].T + g.bias_loc[1]) * masks[1].unsqueeze(1)
    f = policy.output_normalizer.inverse(h @ g.weight_loc[2].T + g.bias_loc[2]).detach()

    pd = policy.predict(x, num_samples=num_samples, seed=11)
    torch.testing.assert_close(pd.mean, f.mean(0), rtol=0, atol=1e-12)
    torch.testing.assert_close(pd.epistemic_std, f.std(0, correction=0), rtol=0, atol=1e-12)
    noise = policy.model.noise_scale.detach() * policy.output_normalizer.scale
    torch.testing.assert_close(pd.std, (pd.epistemic_std.square() + noise.square()).sqrt())


def test_batched_masks_match_the_models_own_dropout(sine_dropout):
    """Monte Carlo tier: the Pyro model run with its dropout layers active (the MAP weights
    substituted, everything else deterministic) gives the same predictive mean and spread."""
    policy, *_ = sine_dropout
    x = torch.tensor([[-0.9], [0.0], [0.7], [2.5]], dtype=F64)
    num_samples = 4000
    z = policy.input_normalizer.transform(x).repeat(num_samples, 1)
    point = {
        name: value.detach()
        for i, (w, b) in enumerate(zip(policy.guide.weight_loc, policy.guide.bias_loc, strict=True))
        for name, value in ((f"layers.{i}.weight", w), (f"layers.{i}.bias", b))
    }
    policy.model.train()  # dropout on; the model has no other stochastic or mode-dependent layer
    with torch.no_grad():
        torch.manual_seed(0)
        f = poutine.condition(policy.model, data=point)(z)
    policy.model.eval()
    f = policy.output_normalizer.inverse(f).reshape(num_samples, 4, 1)
    pd = policy.predict(x, num_samples=num_samples, seed=0)
    scale = float(pd.epistemic_std.max())
    torch.testing.assert_close(pd.mean, f.mean(0), rtol=0, atol=0.1 * scale)
    torch.testing.assert_close(pd.epistemic_std, f.std(0), rtol=0.1, atol=0)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"hidden_sizes": ()}, ValueError, "at least one hidden layer"),
        ({"dropout_rate": 0.0}, ValueError, "dropout_rate"),
        ({"dropout_rate": 1.0}, ValueError, "dropout_rate"),
        ({"prior_scale": -1.0}, ValueError, "prior_scale"),
        ({"activation": "none"}, ValueError, "activation"),
        ({"dropout_rate": "0.1"}, TypeError, "dropout_rate must be a number"),
        ({"learn_noise": None}, TypeError, "learn_noise must be True or False"),
    ],
)
def test_config_refuses_wrong_types_and_values(kwargs, error, message):
    with pytest.raises(error, match=message):
        MCDropoutConfig(**kwargs)
