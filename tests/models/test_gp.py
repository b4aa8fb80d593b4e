"""Exact and sparse GP policies: closed forms, solver pinning, OOD behaviour, fit quality, I/O."""

from __future__ import annotations

import json

import gpytorch
import numpy as np
import pytest
import torch

from inference.fit import fit
from inference.gp import ExactGPFitConfig, SparseGPFitConfig
from models.gp import (
    ExactGPConfig,
    ExactGPPolicy,
    SparseGPConfig,
    SparseGPPolicy,
    record_linear_algebra,
)
from models.io import load_policy, save_policy
from tests.models.policy_factories import make_sine_data

LENGTHSCALE = (0.7, 1.3)
OUTPUTSCALE = 1.5
NOISE = 0.05


def numpy_kernel(kind: str, a: np.ndarray, b: np.ndarray, lengthscale, outputscale) -> np.ndarray:
    """Textbook stationary kernels with ARD lengthscales (R&W eq. 2.16 and 4.14-4.17)."""
    diff = (a[:, None, :] - b[None, :, :]) / np.asarray(lengthscale)
    r2 = (diff**2).sum(-1)
    r = np.sqrt(r2)
    if kind == "rbf":
        k = np.exp(-0.5 * r2)
    elif kind == "matern12":
        k = np.exp(-r)
    elif kind == "matern32":
        k = (1 + np.sqrt(3) * r) * np.exp(-np.sqrt(3) * r)
    else:
        k = (1 + np.sqrt(5) * r + 5.0 / 3.0 * r2) * np.exp(-np.sqrt(5) * r)
    return outputscale * k


def numpy_gp_predict(kind, x, y, xs, lengthscale, outputscale, noise):
    """Rasmussen & Williams eq. 2.25-2.26 (zero mean) via a Cholesky factor (Algorithm 2.1)."""
    k = numpy_kernel(kind, x, x, lengthscale, outputscale) + noise * np.eye(len(x))
    ks = numpy_kernel(kind, xs, x, lengthscale, outputscale)
    chol = np.linalg.cholesky(k)
    alpha = np.linalg.solve(chol.T, np.linalg.solve(chol, y))
    mean = ks @ alpha
    v = np.linalg.solve(chol, ks.T)
    var = outputscale - (v**2).sum(0)
    return mean, var


def fixed_policy(kind: str = "rbf", *, solver: str = "cholesky", standardize: bool = False, **kw):
    config = ExactGPConfig(
        kernel=kind,
        mean="zero",
        initial_lengthscale=LENGTHSCALE,
        initial_outputscale=OUTPUTSCALE,
        initial_noise_variance=NOISE,
        standardize_inputs=standardize,
        standardize_targets=standardize,
        solver=solver,
        **kw,
    )
    return ExactGPPolicy(input_dim=2, action_dim=2, config=config, dtype=torch.float64)


def two_output_data(num_rows: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    x = 2.0 * torch.rand(num_rows, 2, generator=g, dtype=torch.float64) - 1.0
    y = torch.stack([torch.sin(3 * x[:, 0]) * x[:, 1], torch.cos(2 * x.sum(1))], 1)
    return x, y + 0.1 * torch.randn(num_rows, 2, generator=g, dtype=torch.float64)


@pytest.mark.parametrize("kind", ["rbf", "matern12", "matern32", "matern52"])
def test_exact_gp_with_fixed_hyperparameters_matches_the_textbook_equations(kind):
    x, y = two_output_data(40)
    xs = torch.linspace(-1.5, 1.5, 9, dtype=torch.float64)[:, None].expand(9, 2) * torch.tensor(
        [1.0, -0.5], dtype=torch.float64
    )
    policy = fixed_policy(kind)
    result = fit(policy, x, y, config=ExactGPFitConfig(max_steps=0), seed=0, progress=False)
    assert result.num_steps == 0 and result.details["optimizer"] == "none"
    pd = policy.predict(xs, num_samples=3, seed=0)
    ctrl = policy.controller(num_samples=3, seed=0)(xs)
    for a in range(2):
        mean, var = numpy_gp_predict(
            kind, x.numpy(), y[:, a].numpy(), xs.numpy(), LENGTHSCALE, OUTPUTSCALE, NOISE
        )
        for out in (pd, ctrl):
            np.testing.assert_allclose(out.mean[:, a].numpy(), mean, rtol=0, atol=1e-8)
            np.testing.assert_allclose(out.epistemic_std[:, a].numpy() ** 2, var, atol=1e-8)
            np.testing.assert_allclose(out.std[:, a].numpy() ** 2, var + NOISE, atol=1e-8)


def test_exact_gp_standardisation_is_accounted_for_in_action_units():
    """With z-scoring on, the GP runs on standardised data; outputs come back in action units."""
    x, y = two_output_data(40)
    x = 5.0 * x + 3.0
    y = torch.stack([10.0 * y[:, 0] - 2.0, 0.1 * y[:, 1]], 1)
    policy = fixed_policy(standardize=True)
    fit(policy, x, y, config=ExactGPFitConfig(max_steps=0), seed=0, progress=False)
    xs = torch.tensor([[3.5, 2.0], [0.0, 9.0], [3.0, 3.0]], dtype=torch.float64)
    pd = policy.predict(xs, num_samples=1)
    x_loc, x_scale = x.mean(0), x.std(0, correction=0)
    y_loc, y_scale = y.mean(0), y.std(0, correction=0)
    xz, xsz = ((x - x_loc) / x_scale).numpy(), ((xs - x_loc) / x_scale).numpy()
    for a in range(2):
        yz = ((y[:, a] - y_loc[a]) / y_scale[a]).numpy()
        mean, var = numpy_gp_predict("rbf", xz, yz, xsz, LENGTHSCALE, OUTPUTSCALE, NOISE)
        s = y_scale[a].item()
        np.testing.assert_allclose(pd.mean[:, a].numpy(), mean * s + y_loc[a].item(), atol=1e-8)
        # Variances scale by the output scale squared (the original code used the scale itself).
        np.testing.assert_allclose(pd.std[:, a].numpy() ** 2, (var + NOISE) * s**2, rtol=1e-8)
    torch.testing.assert_close(policy.noise_std(), NOISE**0.5 * y_scale, rtol=1e-12, atol=0)


def test_pinned_solvers_beyond_800_points_are_recorded_and_agree():
    """GPyTorch switches to CG above 800 points unless told; both solvers here are pinned."""
    x, y = two_output_data(1000, seed=1)
    xs = torch.tensor([[0.1, -0.2], [0.9, 0.9], [2.0, -1.0]], dtype=torch.float64)
    chol, cg = fixed_policy(), fixed_policy(solver="cg")
    r_chol = fit(chol, x, y, config=ExactGPFitConfig(max_steps=0), seed=0, progress=False)
    r_cg = fit(cg, x, y, config=ExactGPFitConfig(max_steps=0), seed=0, progress=False)
    assert r_chol.details["solver_used"] == "cholesky"
    assert r_chol.details["linear_algebra"]["largest"]["cholesky"] == 1000
    assert "cg" not in r_chol.details["linear_algebra"]["counts"]
    assert r_cg.details["solver"] == r_cg.details["solver_used"] == "cg"
    assert r_cg.details["linear_algebra"]["largest"].get("cholesky", 0) < 1000
    with record_linear_algebra() as used:
        pd_cg = cg.predict(xs, num_samples=1)
    assert used.solver_used == "cg"
    with record_linear_algebra() as used:
        pd_chol = chol.predict(xs, num_samples=1)
    assert used.solver_used == "cholesky" and "cg" not in used.counts
    for a in range(2):
        mean, var = numpy_gp_predict(
            "rbf", x.numpy(), y[:, a].numpy(), xs.numpy(), LENGTHSCALE, OUTPUTSCALE, NOISE
        )
        np.testing.assert_allclose(pd_chol.mean[:, a].numpy(), mean, atol=1e-8)
        np.testing.assert_allclose(pd_chol.epistemic_std[:, a].numpy() ** 2, var, atol=1e-8)
        # CG is iterative (residual tolerance 1e-4): close, not exact.
        np.testing.assert_allclose(pd_cg.mean[:, a].numpy(), mean, atol=1e-3)
        np.testing.assert_allclose(pd_cg.std[:, a].numpy() ** 2, var + NOISE, atol=1e-3)
    # The saved config carries the solver and what ran.
    meta = cg.config_dict()
    assert meta["model"]["solver"] == "cg" and meta["fit_record"]["solver_used"] == "cg"


def test_gpytorch_default_would_switch_to_cg_silently():
    """The pitfall the pinned solver avoids (gpytorch #1757): default settings, 1000 points."""
    x, y = two_output_data(1000, seed=1)
    policy = fixed_policy()
    fit(policy, x, y, config=ExactGPFitConfig(max_steps=0), seed=0, progress=False)
    model = policy.model
    model.train()
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
    with record_linear_algebra() as used, torch.no_grad():
        mll(model(policy.train_inputs_z), policy.train_targets_z)
    model.eval()
    assert used.solver_used == "cg"


@pytest.mark.parametrize("kind", ["rbf", "matern52"])
def test_exact_gp_controller_equals_predict(kind):
    x, y = make_sine_data(120)
    policy = ExactGPPolicy(input_dim=1, action_dim=1, config=ExactGPConfig(kernel=kind))
    fit(policy, x, y, config=ExactGPFitConfig(max_steps=20), seed=0, progress=False)
    xs = torch.linspace(-2.0, 2.0, 33, dtype=torch.float64)[:, None]
    pd = policy.predict(xs, num_samples=1)
    ctrl = policy.controller(num_samples=8, seed=0)
    assert ctrl.num_samples == 8 and ctrl.solver == "cholesky"
    out = ctrl(xs)
    torch.testing.assert_close(out.mean, pd.mean, rtol=0, atol=1e-6)
    torch.testing.assert_close(out.std, pd.std, rtol=0, atol=1e-6)
    torch.testing.assert_close(out.epistemic_std, pd.epistemic_std, rtol=0, atol=1e-6)
    assert out.samples is None


def test_sparse_gp_controller_equals_predict():
    x, y = make_sine_data(200)
    policy = SparseGPPolicy(input_dim=1, action_dim=1, config=SparseGPConfig(num_inducing=12))
    fit(policy, x, y, config=SparseGPFitConfig(num_steps=60, learning_rate=0.05), progress=False)
    xs = torch.linspace(-3.0, 3.0, 41, dtype=torch.float64)[:, None]
    pd = policy.predict(xs, num_samples=1)
    out = policy.controller(num_samples=4, seed=0)(xs)
    torch.testing.assert_close(out.mean, pd.mean, rtol=0, atol=1e-6)
    torch.testing.assert_close(out.std, pd.std, rtol=0, atol=1e-6)
    torch.testing.assert_close(out.epistemic_std, pd.epistemic_std, rtol=0, atol=1e-6)


def fitted_sine_policies():
    x, y = make_sine_data(200, noise_std=0.1, seed=0)
    exact = ExactGPPolicy(input_dim=1, action_dim=1)
    fit(exact, x, y, seed=0, progress=False)
    sparse = SparseGPPolicy(input_dim=1, action_dim=1, config=SparseGPConfig(num_inducing=16))
    fit(sparse, x, y, config=SparseGPFitConfig(num_steps=150, learning_rate=0.05), progress=False)
    return {"exact": exact, "sparse": sparse}


@pytest.fixture(scope="module")
def sine_policies():
    return fitted_sine_policies()


@pytest.mark.parametrize("name", ["exact", "sparse"])
def test_fits_a_noisy_sine_to_the_noise_level(sine_policies, name):
    """RMSE bounds: <= 0.05 against the noiseless sine (half the noise std), <= 0.12 against
    fresh noisy targets (the noise level itself is 0.1), and a learned noise std near 0.1."""
    policy = sine_policies[name]
    grid = torch.linspace(-1.0, 1.0, 201, dtype=torch.float64)[:, None]
    truth_rmse = (policy.predict(grid, num_samples=1).mean - torch.sin(3 * grid)).square()
    assert truth_rmse.mean().sqrt() <= 0.05
    x_new, y_new = make_sine_data(200, noise_std=0.1, seed=1)
    heldout = (policy.predict(x_new, num_samples=1).mean - y_new).square().mean().sqrt()
    assert heldout <= 0.12
    assert 0.08 <= policy.noise_std().item() <= 0.13


@pytest.mark.parametrize("name", ["exact", "sparse"])
def test_epistemic_std_grows_out_of_distribution(sine_policies, name):
    policy = sine_policies[name]
    inside = policy.predict(
        torch.linspace(-1.0, 1.0, 101, dtype=torch.float64)[:, None], num_samples=1
    ).epistemic_std.mean()
    outside = policy.predict(torch.tensor([[3.0]], dtype=torch.float64), num_samples=1)
    ratio = (outside.epistemic_std.mean() / inside).item()
    assert ratio >= 3.0, ratio


def test_exact_gp_float32_agrees_with_float64():
    x, y = make_sine_data(100)
    xs = torch.linspace(-1.2, 1.2, 13, dtype=torch.float64)[:, None]
    outs = {}
    for dtype in (torch.float32, torch.float64):
        policy = ExactGPPolicy(input_dim=1, action_dim=1, dtype=dtype)
        fit(policy, x, y, config=ExactGPFitConfig(max_steps=15), progress=False)
        outs[dtype] = policy.predict(xs.to(dtype), num_samples=2, seed=0)
        assert outs[dtype].mean.dtype == dtype
    torch.testing.assert_close(
        outs[torch.float32].mean.double(), outs[torch.float64].mean, atol=2e-3, rtol=0
    )
    torch.testing.assert_close(
        outs[torch.float32].std.double(), outs[torch.float64].std, atol=2e-3, rtol=0
    )


def test_save_load_keeps_training_data_solver_and_controller(tmp_path):
    x, y = two_output_data(50)
    policy = fixed_policy("matern32", solver="cg", standardize=True)
    fit(policy, x, y, config=ExactGPFitConfig(max_steps=3, optimizer="adam"), progress=False)
    path = save_policy(policy, tmp_path / "gp")
    meta = json.loads((path / "policy.json").read_text())
    assert meta["kind"] == "exact_gp"
    assert meta["config"]["model"]["solver"] == "cg"
    assert meta["config"]["fit_record"]["solver_used"] == "cg"
    assert meta["config"]["num_train_points"] == 50
    loaded = load_policy(path)
    assert loaded.config == policy.config
    assert torch.equal(loaded.train_inputs_z, policy.train_inputs_z)
    xs = torch.tensor([[0.0, 0.5], [1.0, -1.0]], dtype=torch.float64)
    a, b = policy.predict(xs, num_samples=5, seed=3), loaded.predict(xs, num_samples=5, seed=3)
    assert torch.equal(a.mean, b.mean) and torch.equal(a.std, b.std)
    assert torch.equal(a.samples, b.samples)
    # The CG controller forms no factorisation: it runs the same CG path as predict.
    ctrl = loaded.controller(num_samples=4, seed=0)
    assert ctrl.solver == "cg"
    c = ctrl(xs)
    assert torch.equal(c.mean, b.mean) and torch.equal(c.std, b.std) and c.samples is None


def test_sparse_gp_save_load_and_inducing_points(tmp_path):
    x, y = two_output_data(60)
    policy = SparseGPPolicy(input_dim=2, action_dim=2, config=SparseGPConfig(num_inducing=100))
    result = fit(policy, x, y, config=SparseGPFitConfig(num_steps=5), progress=False)
    # More inducing points than data: capped at N.
    assert policy.num_inducing == 60 and result.details["num_inducing"] == 60
    loaded = load_policy(save_policy(policy, tmp_path / "svgp"))
    assert loaded.num_inducing == 60
    xs = torch.tensor([[0.0, 0.5], [1.0, -1.0]], dtype=torch.float64)
    a = policy.controller(num_samples=1, seed=0)(xs)
    b = loaded.controller(num_samples=1, seed=0)(xs)
    assert torch.equal(a.mean, b.mean) and torch.equal(a.std, b.std)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"kernel": "cosine"}, ValueError, "kernel"),
        ({"solver": "lu"}, ValueError, "solver"),
        ({"initial_lengthscale": -1.0}, ValueError, "initial_lengthscale"),
        ({"initial_lengthscale": ()}, ValueError, "initial_lengthscale"),
        ({"initial_noise_variance": 1e-5}, ValueError, "must exceed noise_variance_floor"),
        ({"noise_variance_floor": 0.0}, ValueError, "noise_variance_floor"),
        ({"max_cg_iterations": 0}, ValueError, "max_cg_iterations"),
        ({"standardize_inputs": 1}, TypeError, "standardize_inputs"),
        ({"kernel": 1}, TypeError, "kernel"),
        ({"initial_lengthscale": [1.0]}, TypeError, "initial_lengthscale must be a number"),
        ({"initial_outputscale": float("inf")}, ValueError, "initial_outputscale must be a finite"),
        ({"max_cg_iterations": 10.0}, TypeError, "max_cg_iterations must be an integer"),
    ],
)
def test_exact_gp_config_refuses_wrong_types_and_values(kwargs, error, message):
    with pytest.raises(error, match=message):
        ExactGPConfig(**kwargs)


def test_sparse_gp_config_and_the_gp_constructors_refuse_bad_arguments():
    with pytest.raises(ValueError, match="num_inducing"):
        SparseGPConfig(num_inducing=0)
    with pytest.raises(ValueError, match="variational_distribution"):
        SparseGPConfig(variational_distribution="full")
    with pytest.raises(TypeError, match="learn_inducing_locations must be True or False"):
        SparseGPConfig(learn_inducing_locations=1)
    with pytest.raises(TypeError, match="num_inducing must be an integer"):
        SparseGPConfig(num_inducing=16.0)
    with pytest.raises(ValueError, match="initial_lengthscale has 3 values"):
        ExactGPPolicy(
            input_dim=2, action_dim=1, config=ExactGPConfig(initial_lengthscale=(1.0, 1.0, 1.0))
        )
    with pytest.raises(TypeError, match="ExactGPConfig"):
        ExactGPPolicy(input_dim=2, action_dim=1, config=SparseGPConfig())
    with pytest.raises(ValueError, match="dtype"):
        SparseGPPolicy(input_dim=2, action_dim=1, dtype=torch.float16)
    for policy in (
        ExactGPPolicy(input_dim=2, action_dim=1),
        SparseGPPolicy(input_dim=2, action_dim=1),
    ):
        with pytest.raises(ValueError, match="not fitted"):
            policy.predict(torch.zeros(1, 2), num_samples=1)
        with pytest.raises(ValueError, match="not fitted"):
            policy.controller(num_samples=1, seed=0)


@pytest.mark.parametrize("family", ["exact", "sparse"])
def test_loading_a_state_into_a_used_policy_leaves_no_stale_cache(family):
    """GPyTorch clears its prediction caches on load_state_dict; this guards that it stays so."""
    x, y = make_sine_data(60)
    xs = torch.linspace(-1.0, 1.0, 5, dtype=torch.float64)[:, None]
    policies = []
    for seed in (0, 1):
        if family == "exact":
            policy = ExactGPPolicy(input_dim=1, action_dim=1)
            fit(policy, x + seed, y, config=ExactGPFitConfig(max_steps=5), progress=False)
        else:
            policy = SparseGPPolicy(
                input_dim=1, action_dim=1, config=SparseGPConfig(num_inducing=8)
            )
            fit(policy, x + seed, y, config=SparseGPFitConfig(num_steps=5), seed=seed)
        policies.append(policy)
    first, second = policies
    first.predict(xs, num_samples=1)  # fills GPyTorch's caches
    first.load_state_dict(second.state_dict())
    a, b = first.predict(xs, num_samples=1), second.predict(xs, num_samples=1)
    assert torch.equal(a.mean, b.mean) and torch.equal(a.std, b.std)
