"""The thakur2019 preset: the original code's 25 one-draw variational members, checked piece by
piece against the original's ``BBBNNRegression.py`` (the repository is cited in
``models.thakur2019``)."""

from __future__ import annotations

import json
import math

import pyro
import pyro.distributions as dist
import pytest
import torch
import torch.nn.functional as F

from inference.fit import fit
from inference.svi import SVIConfig, minibatch_elbo_loss
from models.io import load_policy, save_policy
from models.thakur2019 import Thakur2019Config, Thakur2019Policy
from tests.models.policy_factories import make_sine_data

F64 = torch.float64


def test_preset_has_the_originals_structure_and_initialisation():
    policy = Thakur2019Policy(input_dim=43, action_dim=6, dtype=F64)  # HalfCheetah, window 2
    c = policy.config
    assert (c.num_members, c.hidden_sizes, c.activation) == (25, (90, 30, 10), "relu")
    assert (c.prior_scale, c.noise_scale, c.likelihood_weight) == (0.4, 10.0, 1e16)
    g = policy.guide
    assert [tuple(w.shape) for w in g.weight_loc] == [
        (25, 90, 43),
        (25, 30, 90),
        (25, 10, 30),
        (25, 6, 10),
    ]
    assert [tuple(b.shape) for b in g.bias_rho] == [(25, 90), (25, 30), (25, 10), (25, 6)]
    assert all(float(layer.prior_scale) == 0.4 for layer in policy.model.layers)
    assert policy.model.complexity_weight == 1e-16  # the KL term relative to the likelihood
    assert policy.model.num_members == 25 and policy.model.max_plate_nesting == 2
    # The likelihood std of 10 is fixed (a buffer, not a learned parameter).
    assert "model.log_noise_scale" not in dict(policy.named_parameters())
    torch.testing.assert_close(policy.model.noise_scale, torch.full((6,), 10.0, dtype=F64))
    # mu = 0; rho ~ TruncatedNormal(-3, 1/sqrt(fan_in)) (weights), (-3, 1) (biases), cut at 2 std.
    assert all(torch.equal(p, torch.zeros_like(p)) for p in (*g.weight_loc, *g.bias_loc))
    for w_rho, b_rho in zip(g.weight_rho, g.bias_rho, strict=True):
        half_width = 2 / math.sqrt(w_rho.shape[-1])
        assert ((w_rho - (-3.0)).abs() <= half_width).all()
        assert ((b_rho - (-3.0)).abs() <= 2.0).all()
    rho = torch.cat([p.detach().flatten() for p in g.weight_rho])
    assert abs(float(rho.mean()) + 3.0) < 0.01
    assert abs(float(F.softplus(torch.tensor(-3.0))) - 0.0486) < 1e-4  # sigma ~ 0.049
    # num_params per member as the original prints it (7066 for 43 -> 90 -> 30 -> 10 -> 6).
    per_member = sum(p[0].numel() for p in (*g.weight_loc, *g.bias_loc))
    assert per_member == 7066


def test_draw_s_uses_member_s_mod_num_members():
    policy = Thakur2019Policy(
        input_dim=2, action_dim=1, config=Thakur2019Config(hidden_sizes=(4,)), dtype=F64
    )
    g = policy.guide
    with torch.no_grad():
        for p in (*g.weight_loc, *g.bias_loc):
            p.normal_()
        for p in (*g.weight_rho, *g.bias_rho):
            p.fill_(-60.0)  # sigma ~ 1e-26: a draw is its member's mean
    assert policy.member_of_draw(30).tolist() == [*range(25), *range(5)]
    weights = policy.draw_weights(30)
    for (w, b), w_loc, b_loc in zip(weights, g.weight_loc, g.bias_loc, strict=True):
        members = torch.arange(30) % 25
        torch.testing.assert_close(w, w_loc[members].detach(), rtol=0, atol=1e-20)
        torch.testing.assert_close(b, b_loc[members].detach(), rtol=0, atol=1e-20)


def _hand_written_loss_parts(policy, z, t, num_data):
    """Trace the guide (one draw per member) and compute log q, log p and the log likelihood by
    hand, with plain torch, at those draws."""
    values = policy.guide()
    log_q = log_p = 0.0
    for name, loc, scale, event_dim in policy.guide.sites():
        value = values[name].squeeze(-event_dim - 1)  # drop the data plate's slot
        log_q = log_q + dist.Normal(loc, scale).log_prob(value).sum()
        log_p = log_p + dist.Normal(0.0, policy.config.prior_scale).log_prob(value).sum()
    h = z
    num_layers = len(policy.model.layers)
    for i in range(num_layers):
        w = values[f"layers.{i}.weight"].squeeze(-3)
        b = values[f"layers.{i}.bias"].squeeze(-2)
        h = torch.matmul(h, w.transpose(-1, -2)) + b.unsqueeze(-2)
        if i < num_layers - 1:
            h = torch.relu(h)
    log_lik = dist.Normal(h, policy.config.noise_scale).log_prob(t).sum()  # members x batch x A
    return log_q, log_p, log_lik


def test_likelihood_weight_1e16_makes_the_kl_term_vanish():
    """loss = (log q - log p) / 1e16 - (N / B) log lik, summed over batch, outputs and members,
    i.e. the original's 1e16-weighted objective divided by 1e16; its gradient is the pure
    likelihood gradient (the KL part is 16 orders of magnitude below it)."""
    x, y = make_sine_data(40, dtype=F64)
    policy = Thakur2019Policy(
        input_dim=1, action_dim=1, config=Thakur2019Config(hidden_sizes=(8,)), dtype=F64
    )
    policy.input_normalizer.fit(x)
    policy.output_normalizer.fit(y)
    z, t = policy.input_normalizer.transform(x), policy.output_normalizer.transform(y)
    idx = torch.arange(8, 18)
    config = SVIConfig.thakur2019()
    assert not config.analytic_kl  # Monte Carlo complexity term at the forward pass's draws

    torch.manual_seed(3)
    loss = minibatch_elbo_loss(policy, z[idx], t[idx], num_data=40, subsample=idx, config=config)
    torch.manual_seed(3)
    log_q, log_p, log_lik = _hand_written_loss_parts(policy, z[idx], t[idx], 40)
    expected = (log_q - log_p) / 1e16 - 40 / 10 * log_lik
    torch.testing.assert_close(loss, expected, rtol=1e-12, atol=0)

    params = list(policy.guide.parameters())
    total = torch.cat([g.flatten() for g in torch.autograd.grad(loss, params)])
    likelihood_only = torch.cat(
        [g.flatten() for g in torch.autograd.grad(-40 / 10 * log_lik, params)]
    )
    kl_share = (total - likelihood_only).abs().max() / likelihood_only.abs().max()
    assert kl_share < 1e-14, float(kl_share)

    # Control: with likelihood_weight = 1 (a proper ELBO) the KL gradient is far from negligible.
    proper = Thakur2019Policy(
        input_dim=1,
        action_dim=1,
        config=Thakur2019Config(hidden_sizes=(8,), likelihood_weight=1.0),
        dtype=F64,
    )
    proper.load_state_dict(policy.state_dict())
    torch.manual_seed(3)
    loss = minibatch_elbo_loss(proper, z[idx], t[idx], num_data=40, subsample=idx, config=config)
    total = torch.cat(
        [g.flatten() for g in torch.autograd.grad(loss, list(proper.guide.parameters()))]
    )
    assert (total - likelihood_only).abs().max() / likelihood_only.abs().max() > 1e-3


@pytest.fixture(scope="module")
def sine_thakur():
    """The preset (25 members, 90-30-10, zero means) fitted on the noisy sine, in float32. Full
    batch and a larger learning rate than the original's 1e-3 keep the test short."""
    pyro.clear_param_store()
    x, y = make_sine_data(200, noise_std=0.1, dtype=torch.float32, seed=0)
    policy = Thakur2019Policy(input_dim=1, action_dim=1, dtype=torch.float32)
    config = SVIConfig.thakur2019(num_epochs=150, num_minibatches=1, learning_rate=3e-2)
    result = fit(policy, x, y, config=config, seed=0, progress=False)
    return policy, x, y, result


def test_thakur2019_fits_a_noisy_sine(sine_thakur):
    """Mean of the 25 members: RMSE < 0.15 against the noisy targets (noise std 0.1) and < 0.12
    against the true function (the zero-mean initialisation learns slowly)."""
    policy, x, y, result = sine_thakur
    assert result.details["snapshot"] == "best_minibatch_mse"
    assert (policy.predict(x, num_samples=25, seed=0).mean - y).square().mean().sqrt() < 0.15
    grid = torch.linspace(-1, 1, 101)[:, None]
    pd = policy.predict(grid, num_samples=25, seed=0)
    assert pd.mean.dtype == torch.float32
    assert (pd.mean - torch.sin(3 * grid)).square().mean().sqrt() < 0.12


def test_predictive_is_the_population_spread_of_the_members_without_noise(
    sine_thakur, record_property
):
    policy, *_ = sine_thakur
    x = torch.linspace(-1, 3, 9)[:, None]
    pd = policy.predict(x, num_samples=25, seed=2)
    assert torch.equal(pd.std, pd.epistemic_std)  # no observation-noise term
    torch.testing.assert_close(pd.mean, pd.samples.mean(0))
    # Population variance (ddof = 0) of the 25 member outputs, as tf.nn.moments.
    torch.testing.assert_close(pd.std, pd.samples.std(0, correction=0))
    controller = policy.controller(num_samples=25, seed=2)
    out = controller(x)
    assert torch.equal(out.std, out.epistemic_std)
    torch.testing.assert_close(out.mean, pd.mean, rtol=0, atol=0)
    ratio = float(pd.epistemic_std[-1, 0] / pd.epistemic_std[:5].mean())
    record_property("thakur2019_ood_ratio", ratio)
    print(f"thakur2019 std ratio x=3 / mean over [-1, 1]: {ratio:.2f}")


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"num_members": 0}, ValueError, "num_members"),
        ({"likelihood_weight": 0.0}, ValueError, "likelihood_weight"),
        ({"init_loc": "random"}, ValueError, "init_loc"),
        ({"init_rho_mean": float("inf")}, ValueError, "init_rho_mean"),
        ({"hidden_sizes": (90, -1)}, ValueError, "hidden_sizes"),
        ({"num_members": 2.5}, TypeError, "num_members must be an integer"),
        ({"init_loc": None}, TypeError, "init_loc"),
    ],
)
def test_config_refuses_wrong_types_and_values(kwargs, error, message):
    with pytest.raises(error, match=message):
        Thakur2019Config(**kwargs)


def test_save_load_round_trip_of_the_fitted_preset(sine_thakur, tmp_path):
    """float32, 25 members: the loaded policy predicts bitwise what the saved one did; the config
    is JSON and the weights safetensors (nothing pickled)."""
    policy, *_ = sine_thakur
    path = save_policy(policy, tmp_path / "thakur")
    meta = json.loads((path / "policy.json").read_text())
    assert meta["kind"] == "thakur2019" and meta["config"]["dtype"] == "float32"
    assert meta["config"]["model"]["likelihood_weight"] == 1e16
    assert meta["config"]["model"]["hidden_sizes"] == [90, 30, 10]
    loaded = load_policy(path)
    assert isinstance(loaded, Thakur2019Policy) and loaded.is_fitted
    assert loaded.config == policy.config and loaded.dtype == torch.float32
    x = torch.linspace(-2, 2, 11)[:, None]
    a, b = policy.predict(x, num_samples=50, seed=3), loaded.predict(x, num_samples=50, seed=3)
    assert torch.equal(a.samples, b.samples) and torch.equal(a.std, b.std)
    assert torch.equal(
        policy.controller(num_samples=25, seed=1)(x).std,
        loaded.controller(num_samples=25, seed=1)(x).std,
    )
