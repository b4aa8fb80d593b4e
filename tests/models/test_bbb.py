"""Bayes-by-Backprop: ground truth against Bayesian linear regression, fit quality, OOD growth."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pyro
import pytest
import torch
import torch.nn.functional as F
from pyro.infer import Predictive

from inference.fit import fit
from inference.svi import SVIConfig
from models.bbb import BBBConfig, BBBPolicy, bbb_paper_config
from models.bnn import ACTIVATIONS
from models.mlp_controller import StackedMLPController, mean_and_population_std
from models.normalization import Standardizer
from models.predictive import PredictiveDistribution
from tests.models.policy_factories import make_sine_data

F64 = torch.float64


def make_orthogonal_design(num_rows: int = 16) -> torch.Tensor:
    """Two +-1 columns, orthogonal to each other and to the bias column (zero mean, unit
    population std, so the input standardiser is exactly the identity)."""
    i = torch.arange(num_rows)
    return torch.stack([(-1.0) ** i, (-1.0) ** (i // 2)], 1).to(F64)


def test_bbb_matches_the_closed_form_bayesian_linear_regression_posterior():
    """No hidden layer, fixed noise: the mean-field family contains the exact posterior.

    With input columns orthogonal to each other and to the bias, ``Phi^T Phi = N I``, so the
    posterior covariance ``(Phi^T Phi / sigma^2 + I / alpha^2)^-1`` is diagonal and the optimal
    mean-field guide is the exact posterior. The policy standardises the targets, so the closed
    form is computed in its normalised units and mapped back. Tolerances (SVI noise after 250
    steps of 16 particles with a decaying learning rate): posterior means within 0.02, stds within
    5 %, predictive mean within 0.03 output stds and predictive std within 3 %.
    """
    x = make_orthogonal_design()
    g = torch.Generator().manual_seed(0)
    y = 0.5 + 1.0 * x[:, :1] - 2.0 * x[:, 1:] + 0.7 * torch.randn(16, 1, generator=g, dtype=F64)
    alpha, sigma = 0.3, 0.5  # prior std and known noise std, normalised units
    config = BBBConfig(
        hidden_sizes=(), prior_scale=alpha, noise_scale=sigma, learn_noise=False, init_scale=0.05
    )
    policy = BBBPolicy(input_dim=2, action_dim=1, config=config, dtype=F64)
    fit(
        policy,
        x,
        y,
        config=SVIConfig(
            num_epochs=250, num_particles=16, learning_rate=0.05, final_learning_rate=1e-3
        ),
        seed=0,
        progress=False,
    )
    assert torch.equal(policy.input_normalizer.loc, torch.zeros(2, dtype=F64))
    assert torch.equal(policy.input_normalizer.scale, torch.ones(2, dtype=F64))
    loc_y, scale_y = policy.output_normalizer.loc, policy.output_normalizer.scale
    y_norm = (y - loc_y) / scale_y

    phi = torch.cat([torch.ones(16, 1, dtype=F64), x], 1)  # (bias, w1, w2)
    precision = phi.T @ phi / sigma**2 + torch.eye(3, dtype=F64) / alpha**2
    cov = torch.linalg.inv(precision)
    mean = cov @ phi.T @ y_norm[:, 0] / sigma**2
    assert torch.allclose(cov, torch.diag(cov.diag())), (
        "the design must make the posterior diagonal"
    )

    guide = policy.guide
    loc = torch.cat([guide.bias_loc[0].flatten(), guide.weight_loc[0].flatten()]).detach()
    std = torch.cat(
        [F.softplus(guide.bias_rho[0]).flatten(), F.softplus(guide.weight_rho[0]).flatten()]
    ).detach()
    torch.testing.assert_close(loc, mean, atol=0.02, rtol=0)
    torch.testing.assert_close(std, cov.diag().sqrt(), rtol=0.05, atol=0)

    queries = torch.tensor([[0.0, 0.0], [1.0, -1.0], [2.0, -3.0], [-4.0, 1.0]], dtype=F64)
    phi_q = torch.cat([torch.ones(4, 1, dtype=F64), queries], 1)
    true_mean = phi_q @ mean * scale_y + loc_y
    true_epistemic = (phi_q @ cov * phi_q).sum(1).sqrt() * scale_y
    true_std = ((phi_q @ cov * phi_q).sum(1) + sigma**2).sqrt() * scale_y
    pd = policy.predict(queries, num_samples=20_000, seed=0)
    torch.testing.assert_close(pd.mean[:, 0], true_mean, atol=0.03 * float(scale_y), rtol=0)
    torch.testing.assert_close(pd.std[:, 0], true_std, rtol=0.03, atol=0)
    torch.testing.assert_close(pd.epistemic_std[:, 0], true_epistemic, rtol=0.06, atol=0)


@pytest.fixture(scope="module")
def sine_bbb():
    """BBB fitted once on the noisy sine (200 points, noise 0.1) for the fit and OOD tests."""
    pyro.clear_param_store()
    x, y = make_sine_data(200, noise_std=0.1, dtype=F64, seed=0)
    policy = BBBPolicy(
        input_dim=1, action_dim=1, config=BBBConfig(hidden_sizes=(32, 32)), dtype=F64
    )
    result = fit(
        policy,
        x,
        y,
        config=SVIConfig(num_epochs=300, learning_rate=3e-2, final_learning_rate=3e-3),
        seed=0,
        progress=False,
    )
    return policy, x, y, result


def test_bbb_fits_a_noisy_sine_to_the_noise_level(sine_bbb):
    """Predictive-mean RMSE < 0.15 against the noisy targets (noise std 0.1) and < 0.1 against
    the true function; the learned noise is of the order of the true one."""
    policy, x, y, _ = sine_bbb
    pd = policy.predict(x, num_samples=500, seed=0)
    assert (pd.mean - y).square().mean().sqrt() < 0.15
    grid = torch.linspace(-1, 1, 101, dtype=F64)[:, None]
    truth = torch.sin(3 * grid)
    assert (policy.predict(grid, num_samples=500, seed=0).mean - truth).square().mean().sqrt() < 0.1
    noise = float(policy.model.noise_scale.detach() * policy.output_normalizer.scale)
    assert 0.05 < noise < 0.25


def test_bbb_epistemic_std_grows_out_of_distribution(sine_bbb, record_property):
    """At x = 3 (trained on [-1, 1]) the epistemic std is at least 3x its mean over [-1, 1]."""
    policy, *_ = sine_bbb
    grid = torch.linspace(-1, 1, 101, dtype=F64)[:, None]
    inside = policy.predict(grid, num_samples=1000, seed=1).epistemic_std.mean()
    outside = policy.predict(torch.tensor([[3.0]], dtype=F64), num_samples=1000, seed=1)
    ratio = float(outside.epistemic_std.mean() / inside)
    record_property("bbb_ood_ratio", ratio)
    print(f"BBB epistemic std ratio x=3 / mean over [-1, 1]: {ratio:.2f}")
    assert ratio >= 3.0


def test_predict_agrees_with_pyro_predictive(sine_bbb):
    """The batched evaluator computes the Pyro model's posterior predictive (Monte Carlo tier)."""
    policy, *_ = sine_bbb
    x = torch.tensor([[-0.8], [0.1], [0.9], [2.0]], dtype=F64)
    z = policy.input_normalizer.transform(x)
    with torch.no_grad(), pyro.validation_enabled(False):
        torch.manual_seed(0)
        draws = Predictive(policy.model, guide=policy.guide, num_samples=4000, parallel=True)(z)
    obs = policy.output_normalizer.inverse(draws["obs"].reshape(4000, 4, 1))
    pd = policy.predict(x, num_samples=4000, seed=0)
    torch.testing.assert_close(pd.mean, obs.mean(0), atol=0.1 * float(pd.std.max()), rtol=0)
    torch.testing.assert_close(pd.std, obs.std(0), rtol=0.1, atol=0)
    assert len(pyro.get_param_store()) == 0, "the model must not use Pyro's global param store"


def test_controller_uses_the_same_draws_as_predict(sine_bbb):
    policy, *_ = sine_bbb
    x = torch.linspace(-2, 2, 9, dtype=F64)[:, None]
    pd = policy.predict(x, num_samples=32, seed=4)
    controller = policy.controller(num_samples=32, seed=4)
    out = controller(x)
    torch.testing.assert_close(out.mean, pd.mean, rtol=0, atol=0)
    torch.testing.assert_close(out.epistemic_std, pd.epistemic_std, rtol=0, atol=0)
    torch.testing.assert_close(out.std, pd.std, rtol=0, atol=0)
    one = controller(x[3])  # one observation as a D vector
    torch.testing.assert_close(one.mean, out.mean[3:4], rtol=1e-12, atol=1e-12)


def test_controller_output_passes_the_value_checks_it_skips_and_overflow_is_an_error(sine_bbb):
    """The controller checks its stds with one sum instead of PredictiveDistribution's value
    checks: what it returns passes those checks, and a network that overflows is still a
    ValueError naming the non-finite std."""
    policy, *_ = sine_bbb
    controller = policy.controller(num_samples=16, seed=0)
    # 1 output (std_mean), 13 and 40 (two passes; action_dim is 1).
    for rows in (1, 2, 13, 40):
        out = controller(torch.linspace(-2, 2, rows, dtype=F64)[:, None])
        assert out.samples is None and out.mean.shape == out.std.shape == (rows, 1)
        assert torch.isfinite(out.std).all() and (out.std >= out.epistemic_std).all()
        PredictiveDistribution(mean=out.mean, std=out.std, epistemic_std=out.epistemic_std)
    for rows in ([[1e300]], [[1e300], [-1e300]], [[1e300]] * 13):
        with pytest.raises(ValueError, match="std contains NaN or inf"):
            controller(torch.tensor(rows, dtype=F64))


@pytest.mark.parametrize("noise", [math.inf, math.nan])
@pytest.mark.parametrize("rows", [1, 13])
def test_controller_with_a_non_finite_noise_std_raises(noise, rows):
    """The controller's one sum is of the total std: a finite epistemic std with an inf or NaN
    noise std (a noise scale of 1e20 in float32, or a NaN loaded from disk) does not pass."""
    g = torch.Generator().manual_seed(0)
    weights = [
        (torch.randn(4, 5, 1, generator=g, dtype=F64), torch.randn(4, 5, generator=g, dtype=F64)),
        (torch.randn(4, 1, 5, generator=g, dtype=F64), torch.randn(4, 1, generator=g, dtype=F64)),
    ]
    controller = StackedMLPController(
        weights,
        activation="relu",
        input_normalizer=Standardizer(1, dtype=F64),
        output_normalizer=Standardizer(1, dtype=F64),
        noise_var=torch.tensor([noise], dtype=F64),
    )
    x = torch.linspace(-1, 1, rows, dtype=F64)[:, None]
    assert torch.isfinite(controller.evaluate(x)).all()
    with pytest.raises(ValueError, match="std contains NaN or inf"):
        controller(x)


@pytest.mark.parametrize("activation", ["relu", "tanh", "sigmoid", "elu", "gelu"])
@pytest.mark.parametrize("hidden", [(90, 30, 10), (20, 15, 3), (2, 3, 4), (7,), ()])
@pytest.mark.parametrize("rows", [1, 3])
def test_controller_equals_a_loop_over_draws_whatever_the_padding(activation, hidden, rows):
    """The controller's one GEMM for the first layer and its zero-padded narrow layers give what
    evaluating each draw on its own gives (sigmoid: a padded unit outputs 0.5, which must not
    leak into the next layer)."""
    g = torch.Generator().manual_seed(len(hidden) + rows)
    sizes, num_samples = [5, *hidden, 3], 8
    weights = [
        (
            torch.randn(num_samples, out, inp, generator=g, dtype=F64),
            torch.randn(num_samples, out, generator=g, dtype=F64),
        )
        for inp, out in itertools.pairwise(sizes)
    ]
    data_x = 2 * torch.randn(50, 5, generator=g, dtype=F64) + 1
    data_y = 3 * torch.randn(50, 3, generator=g, dtype=F64) - 2
    x_norm = Standardizer(5, dtype=F64).fit(data_x)
    y_norm = Standardizer(3, dtype=F64).fit(data_y)
    noise_var = torch.tensor([0.1, 0.2, 0.3], dtype=F64)
    controller = StackedMLPController(
        weights,
        activation=activation,
        input_normalizer=x_norm,
        output_normalizer=y_norm,
        noise_var=noise_var,
    )
    # 30 x 10 and 20 x 15 are padded (to 14 and 20 units), 2 x 3 is not (it would take 200).
    padded_widths = {(90, 30, 10): [30, 14, 3], (20, 15, 3): [20, 3, 3]}
    stored = [w.shape[-1] for w, _ in controller._padded_layers]
    assert stored == padded_widths.get(hidden, [w.shape[1] for w, _ in weights[1:]])
    assert controller.padded_max_rows == {(90, 30, 10): 1, (20, 15, 3): 1}.get(hidden, 0)
    x = data_x[:rows]
    outputs = []
    for s in range(num_samples):
        h = x_norm.transform(x)
        for i, (w, b) in enumerate(weights):
            h = F.linear(h, w[s], b[s])
            if i < len(weights) - 1:
                h = ACTIVATIONS[activation](h)
        outputs.append(y_norm.inverse(h))
    f = torch.stack(outputs)
    for padded in (None, True, False):
        torch.testing.assert_close(controller.evaluate(x, padded=padded), f, rtol=1e-12, atol=0)
    out = controller(x)
    torch.testing.assert_close(out.mean, f.mean(0), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(out.epistemic_std, f.std(0, correction=0), rtol=1e-10, atol=1e-12)
    total = (f.var(0, correction=0) + noise_var * y_norm.scale**2).sqrt()
    torch.testing.assert_close(out.std, total, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("activation", ["relu", "elu"])
def test_padding_never_turns_a_finite_result_non_finite(activation):
    """A unit that overflows to +inf times a padded unit's zero weight is NaN, where the
    unpadded network squashes it (relu(-inf) = 0, elu(-inf) = -1): the controller recomputes
    without padding before deciding the result is not finite."""
    g = torch.Generator().manual_seed(1)
    sizes, num_samples = [3, 30, 10, 2], 4
    weights = [
        (
            torch.randn(num_samples, out, inp, generator=g, dtype=F64),
            torch.randn(num_samples, out, generator=g, dtype=F64),
        )
        for inp, out in itertools.pairwise(sizes)
    ]
    weights[0][0][:, :, 0] = 0.0
    weights[0][0][:, 0, 0] = 1e10  # unit 0 of layer 1 overflows to +inf on input 1e300
    weights[1][0][:, :, 0] = -weights[1][0][:, :, 0].abs() - 0.1  # ... and feeds -inf onwards
    controller = StackedMLPController(
        weights,
        activation=activation,
        input_normalizer=Standardizer(3, dtype=F64),
        output_normalizer=Standardizer(2, dtype=F64),
        noise_var=None,
    )
    x = torch.tensor([[1e300, 0.5, -0.2]], dtype=F64)
    assert controller.padded_max_rows == 1
    assert not torch.isfinite(controller.evaluate(x, padded=True)).all()
    unpadded = controller.evaluate(x, padded=False)
    assert torch.isfinite(unpadded).all()
    out = controller(x)
    torch.testing.assert_close(out.mean, unpadded.mean(0), rtol=1e-12, atol=0)


def test_predict_in_chunks_equals_one_chunk(sine_bbb, monkeypatch):
    """predict evaluates long inputs in chunks (the last one may be a single row)."""
    policy, *_ = sine_bbb
    x = torch.linspace(-2, 2, 7, dtype=F64)[:, None]
    whole = policy.predict(x, num_samples=16, seed=3)
    width = max(policy.model.layer_sizes)
    monkeypatch.setattr(type(policy), "max_elements_per_chunk", 3 * 16 * width)  # 3 + 3 + 1
    chunked = policy.predict(x, num_samples=16, seed=3)
    for a, b in ((whole.mean, chunked.mean), (whole.std, chunked.std)):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=0)
    torch.testing.assert_close(whole.samples, chunked.samples, rtol=1e-12, atol=0)


@pytest.mark.parametrize("shape", [(1, 6), (2, 6), (3, 6), (16, 6), (5, 2, 3)])
def test_population_moments_agree_with_numpy_on_both_routes(shape):
    f = torch.randn(100, *shape, generator=torch.Generator().manual_seed(0), dtype=F64) * 3 + 7
    mean, std = mean_and_population_std(f)
    np.testing.assert_allclose(mean.numpy(), f.numpy().mean(0), rtol=1e-12)
    np.testing.assert_allclose(std.numpy(), f.numpy().std(0, ddof=0), rtol=1e-12)


def test_two_policies_never_share_state():
    x, y = make_sine_data(50, dtype=F64)
    config = SVIConfig(num_epochs=5)
    a = BBBPolicy(input_dim=1, action_dim=1, config=BBBConfig(hidden_sizes=(8,)), dtype=F64)
    b = BBBPolicy(input_dim=1, action_dim=1, config=BBBConfig(hidden_sizes=(8,)), dtype=F64)
    fit(a, x, y, config=config, seed=0, progress=False)
    before = {k: v.clone() for k, v in a.state_dict().items()}
    fit(b, x, 2 * y, config=config, seed=1, progress=False)
    assert len(pyro.get_param_store()) == 0
    for name, value in a.state_dict().items():
        assert torch.equal(value, before[name]), f"fitting b changed a's {name}"
    assert not torch.equal(a.guide.weight_loc[0], b.guide.weight_loc[0])


def test_unfitted_policy_refuses_to_predict():
    policy = BBBPolicy(input_dim=2, action_dim=1)
    with pytest.raises(ValueError, match="not fitted"):
        policy.predict(torch.zeros(1, 2), num_samples=2)
    with pytest.raises(ValueError, match="not fitted"):
        policy.controller(num_samples=2, seed=0)


def test_paper_config_is_the_paper_intended_bbb():
    config = bbb_paper_config()
    assert config.prior_scale == 1.0  # N(0, I)
    assert config.hidden_sizes == (90, 30, 10) and config.activation == "relu"
    assert config.learn_noise
    policy = BBBPolicy(input_dim=43, action_dim=6, config=config)
    assert policy.model.complexity_weight == 1.0 and policy.model.num_members is None
    assert [tuple(w.shape) for w in policy.guide.weight_loc] == [
        (90, 43),
        (30, 90),
        (10, 30),
        (6, 10),
    ]


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"hidden_sizes": [8]}, TypeError, "hidden_sizes"),
        ({"hidden_sizes": (0,)}, ValueError, "hidden_sizes"),
        ({"activation": "swish"}, ValueError, "activation"),
        ({"prior_scale": 0.0}, ValueError, "prior_scale"),
        ({"noise_scale": float("nan")}, ValueError, "noise_scale"),
        ({"init_scale": -1.0}, ValueError, "init_scale"),
        ({"learn_noise": 1}, TypeError, "learn_noise"),
        ({"hidden_sizes": (8, 2.0)}, TypeError, r"hidden_sizes\[1\] must be an integer"),
        ({"prior_scale": "1"}, TypeError, "prior_scale must be a number"),
        ({"activation": 3}, TypeError, "activation"),
    ],
)
def test_config_refuses_wrong_types_and_values(kwargs, error, message):
    with pytest.raises(error, match=message):
        BBBConfig(**kwargs)


def test_constructor_refuses_bad_dims_dtype_config_and_positional_fields():
    with pytest.raises(ValueError, match="input_dim"):
        BBBPolicy(input_dim=0, action_dim=1)
    with pytest.raises(ValueError, match="dtype"):
        BBBPolicy(input_dim=1, action_dim=1, dtype=torch.float16)
    with pytest.raises(TypeError, match="BBBConfig"):
        BBBPolicy(input_dim=1, action_dim=1, config=SVIConfig())
    with pytest.raises(TypeError):
        BBBConfig((8,))  # keyword-only
