"""Fitting routines of the GP policies: records, restarts, NaN stop, config checks."""

from __future__ import annotations

import gpytorch
import pytest
import torch
from linear_operator.utils.cholesky import psd_safe_cholesky
from linear_operator.utils.errors import NanError
from linear_operator.utils.warnings import NumericalWarning

import inference.gp
from inference.fit import FitResult, NonFiniteLossError, fit
from inference.gp import ExactGPFitConfig, SparseGPFitConfig
from models.gp import ExactGPConfig, ExactGPPolicy, SparseGPConfig, SparseGPPolicy
from tests.models.policy_factories import make_sine_data, make_training_data


def test_lbfgs_fit_records_solver_jitter_convergence_and_hyperparameters():
    x, y = make_training_data(2, 2, num_rows=50)
    policy = ExactGPPolicy(input_dim=2, action_dim=2)
    result = fit(policy, x, y, config=ExactGPFitConfig(max_steps=30), seed=0, progress=False)
    assert isinstance(result, FitResult) and result.method == "exact-mll"
    d = result.details
    assert d["solver"] == d["solver_used"] == "cholesky"
    assert d["cholesky_jitter"] == 1e-8  # GPyTorch's float64 default, in force during the fit
    assert d["jitter_added"] == []
    assert d["restarts"][0]["iterations"] <= 30
    assert result.num_steps == d["restarts"][0]["evaluations"] == len(result.losses)
    assert result.losses[-1] < result.losses[0]
    assert len(d["hyperparameters"]["lengthscale"]) == 2  # A rows of D lengthscales
    assert policy.fit_record["method"] == "exact-mll"
    assert policy.fit_record["final_loss"] == pytest.approx(d["final_loss"])


def test_restarts_keep_the_best_and_are_seeded():
    x, y = make_sine_data(60)
    config = ExactGPFitConfig(max_steps=10, num_restarts=3)
    runs = []
    for seed in (0, 0, 1):
        policy = ExactGPPolicy(input_dim=1, action_dim=1)
        result = fit(policy, x, y, config=config, seed=seed, progress=False)
        finals = [r["final_loss"] for r in result.details["restarts"]]
        assert len(finals) == 3
        assert result.details["final_loss"] == min(finals)
        assert result.details["best_restart"] == finals.index(min(finals))
        runs.append(policy.hyperparameters()["lengthscale"])
    assert torch.equal(runs[0], runs[1])


def test_adam_fit_improves_the_marginal_likelihood_from_a_poor_start():
    """A near-white-noise start (the original code's lengthscale 0.01 is worse still)."""
    x, y = make_sine_data(80)
    config = ExactGPConfig(kernel="matern32", initial_lengthscale=0.05)
    policy = ExactGPPolicy(input_dim=1, action_dim=1, config=config)
    result = fit(policy, x, y, config=ExactGPFitConfig(optimizer="adam", max_steps=40))
    assert result.num_steps == 40 and result.details["optimizer"] == "adam"
    assert result.losses[-1] < result.losses[0] - 0.5


@pytest.mark.parametrize(("optimizer", "solver"), [("lbfgs", "cholesky"), ("adam", "cg")])
def test_exact_gp_fit_stops_with_a_clear_error_on_nan(monkeypatch, optimizer, solver):
    original = inference.gp.negative_log_marginal_likelihood
    calls = {"n": 0}

    def nan_after_two(policy):
        calls["n"] += 1
        value = original(policy)
        return value * float("nan") if calls["n"] > 2 else value

    monkeypatch.setattr(inference.gp, "negative_log_marginal_likelihood", nan_after_two)
    x, y = make_sine_data(30)
    policy = ExactGPPolicy(input_dim=1, action_dim=1, config=ExactGPConfig(solver=solver))
    with pytest.raises(NonFiniteLossError, match="nan at step 2"):
        fit(policy, x, y, config=ExactGPFitConfig(optimizer=optimizer, max_steps=5))


@pytest.mark.parametrize(
    ("kernel", "mean"),
    [("rbf", "constant"), ("matern12", "zero"), ("matern32", "constant"), ("matern52", "constant")],
)
def test_custom_cholesky_loss_equals_gpytorch_mll_value_and_gradient(kernel, mean):
    # Distinct lengthscales per dimension and output, and a repeated training row (a zero
    # off-diagonal distance, where Matern 1/2's derivative in the distance is unbounded).
    x, y = make_training_data(3, 2, num_rows=80)
    x[1], y[1] = x[0], y[0]
    policy = ExactGPPolicy(
        input_dim=3, action_dim=2, config=ExactGPConfig(kernel=kernel, mean=mean)
    )
    fit(policy, x, y, config=ExactGPFitConfig(max_steps=3), progress=False)
    factor = torch.tensor([[0.5, 1.0, 2.0], [3.0, 0.7, 1.3]], dtype=policy.dtype)
    model = policy.model
    kernel_module = model.covar_module.base_kernel
    kernel_module.lengthscale = kernel_module.lengthscale.detach() * factor.unsqueeze(1)
    model.likelihood.noise = torch.tensor([[0.05], [0.2]], dtype=policy.dtype)
    model.train()
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
    values, grads = [], []
    with policy.solver_settings():
        for loss_fn in (
            lambda: -mll(model(policy.train_inputs_z), policy.train_targets_z).sum(),
            lambda: inference.gp.negative_log_marginal_likelihood(policy),
        ):
            model.zero_grad()
            loss = loss_fn()
            loss.backward()
            values.append(loss.detach())
            grads.append([p.grad.clone() for p in model.parameters()])
    model.eval()
    assert len(grads[0]) == len(list(model.parameters())) >= 3
    # GPyTorch's distance of the repeated row is sqrt(roundoff), about 1e-8, where Matern 1/2
    # (not differentiable at 0) feels it; elsewhere the two agree to a few ulps.
    rtol = 1e-7 if kernel == "matern12" else 1e-12
    torch.testing.assert_close(values[0], values[1], rtol=rtol, atol=1e-14)
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b, rtol=rtol, atol=1e-14)


def test_the_loss_through_linear_operators_factor_equals_gpytorchs(monkeypatch):
    # Where potrf fails the factor comes from psd_safe_cholesky, in its own memory order: the
    # solves and the inverse must read it as well. potrf is made to fail on a PD batch.
    real = inference.gp._lapack

    def failing_potrf(name, factor):
        return (lambda a, **kw: (a, 1)) if name == "potrf" else real(name, factor)

    x, y = make_training_data(3, 2, num_rows=50)
    policy = ExactGPPolicy(input_dim=3, action_dim=2, config=ExactGPConfig(kernel="matern32"))
    fit(policy, x, y, config=ExactGPFitConfig(max_steps=2), progress=False)
    model = policy.model
    model.train()
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
    results = []
    monkeypatch.setattr(inference.gp, "_lapack", failing_potrf)  # GPyTorch's loss never calls it
    with policy.solver_settings():
        for loss_fn in (
            lambda: -mll(model(policy.train_inputs_z), policy.train_targets_z).sum(),
            lambda: inference.gp.negative_log_marginal_likelihood(policy),
        ):
            model.zero_grad()
            loss = loss_fn()
            loss.backward()
            results.append((loss.detach(), [p.grad.clone() for p in model.parameters()]))
    model.eval()
    (v0, g0), (v1, g1) = results
    torch.testing.assert_close(v0, v1, rtol=1e-12, atol=1e-14)
    for a, b in zip(g0, g1, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-14)


def test_in_place_factor_falls_back_to_linear_operators_jitter_and_nan_rules():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 6, 6, generator=g, dtype=torch.float64)
    spd = x @ x.mT + 6.0 * torch.eye(6, dtype=torch.float64)
    torch.testing.assert_close(
        inference.gp._factor_in_place(spd.clone()).tril(), torch.linalg.cholesky(spd)
    )
    # The middle matrix is rank one: potrf stops there, and the whole batch goes to
    # psd_safe_cholesky, which warns and adds jitter to it alone.
    batch = spd.clone()
    batch[1] = torch.ones(6, 6, dtype=torch.float64)
    with pytest.warns(NumericalWarning, match="added jitter"):
        factor = inference.gp._factor_in_place(batch.clone())
    with pytest.warns(NumericalWarning, match="added jitter"):
        expected = psd_safe_cholesky(batch)
    torch.testing.assert_close(factor, expected)
    torch.testing.assert_close(factor[0], torch.linalg.cholesky(spd[0]))
    batch[2, 0, 0] = float("nan")
    with pytest.raises(NanError):
        inference.gp._factor_in_place(batch)


def test_sparse_gp_fit_stops_with_a_clear_error_on_nan(monkeypatch):
    calls = {"n": 0}
    original = gpytorch.mlls.VariationalELBO.forward

    def nan_after_three(self, *args, **kwargs):
        calls["n"] += 1
        value = original(self, *args, **kwargs)
        return value * float("nan") if calls["n"] > 3 else value

    monkeypatch.setattr(gpytorch.mlls.VariationalELBO, "forward", nan_after_three)
    x, y = make_sine_data(30)
    policy = SparseGPPolicy(input_dim=1, action_dim=1, config=SparseGPConfig(num_inducing=5))
    with pytest.raises(NonFiniteLossError, match="nan at step 3"):
        fit(policy, x, y, config=SparseGPFitConfig(num_steps=10))


def test_sparse_gp_fit_details_and_inducing_init():
    x, y = make_training_data(3, 2, num_rows=120)
    for init in ("kmeans", "subset"):
        policy = SparseGPPolicy(input_dim=3, action_dim=2, config=SparseGPConfig(num_inducing=10))
        config = SparseGPFitConfig(num_steps=8, batch_size=50, inducing_init=init)
        result = fit(policy, x, y, config=config, seed=0)
        d = result.details
        assert result.method == "svgp-elbo" and result.num_steps == 8
        assert d["solver_used"] == "cholesky" and d["linear_algebra"]["largest"]["cholesky"] == 10
        assert d["num_inducing"] == 10 and d["batch_size"] == 50
        assert d["num_epochs"] == pytest.approx(8 * 50 / 120)
        assert d["jitter"] == 1e-6  # GPyTorch's float64 variational jitter
        inducing = policy.hyperparameters()["inducing_points"]
        assert inducing.shape == (2, 10, 3)


def test_a_subset_initialisation_starts_at_training_points():
    x, y = make_training_data(3, 1, num_rows=40)
    policy = SparseGPPolicy(
        input_dim=3,
        action_dim=1,
        config=SparseGPConfig(num_inducing=6, learn_inducing_locations=False),
    )
    fit(policy, x, y, config=SparseGPFitConfig(num_steps=2, inducing_init="subset"))
    z = policy.input_normalizer.transform(x)
    inducing = policy.hyperparameters()["inducing_points"][0]
    assert all(((z - row).abs().amax(1) < 1e-12).any() for row in inducing)


@pytest.mark.parametrize(
    ("cls", "kwargs", "error", "message"),
    [
        (ExactGPFitConfig, {"optimizer": "sgd"}, ValueError, "optimizer"),
        (ExactGPFitConfig, {"max_steps": -1}, ValueError, "max_steps"),
        (ExactGPFitConfig, {"num_restarts": 0}, ValueError, "num_restarts"),
        (ExactGPFitConfig, {"learning_rate": 0.0}, ValueError, "learning_rate"),
        (
            ExactGPFitConfig,
            {"restart_lengthscale_factor": 0.5},
            ValueError,
            "restart_lengthscale_factor",
        ),
        (SparseGPFitConfig, {"num_steps": 0}, ValueError, "num_steps"),
        (SparseGPFitConfig, {"batch_size": 0}, ValueError, "batch_size"),
        (SparseGPFitConfig, {"inducing_init": "grid"}, ValueError, "inducing_init"),
        (
            ExactGPFitConfig,
            {"learning_rate": float("inf")},
            ValueError,
            "learning_rate must be a finite",
        ),
        (ExactGPFitConfig, {"tolerance_grad": float("nan")}, ValueError, "tolerance_grad"),
        (ExactGPFitConfig, {"max_steps": 1.0}, TypeError, "max_steps must be an integer"),
        (SparseGPFitConfig, {"inducing_init": 0}, TypeError, "inducing_init"),
    ],
)
def test_fit_config_refuses_wrong_types_and_values(cls, kwargs, error, message):
    with pytest.raises(error, match=message):
        cls(**kwargs)


def test_wrong_fit_config_type_raises_type_error():
    x, y = make_sine_data(10)
    with pytest.raises(TypeError, match="ExactGPFitConfig"):
        fit(ExactGPPolicy(input_dim=1, action_dim=1), x, y, config=SparseGPFitConfig())
    with pytest.raises(TypeError, match="SparseGPFitConfig"):
        fit(SparseGPPolicy(input_dim=1, action_dim=1), x, y, config=ExactGPFitConfig())
