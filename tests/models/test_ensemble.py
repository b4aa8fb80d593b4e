"""Deep ensemble: mixture formulas, sampling, the batched controller, fit quality, OOD, I/O."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from inference.ensemble import DeepEnsembleFitConfig
from inference.fit import fit
from models.ensemble import DeepEnsembleConfig, DeepEnsemblePolicy
from models.io import load_policy, save_policy
from tests.models.policy_factories import make_sine_data, make_training_data


def small_ensemble(num_members: int = 4, *, dtype=torch.float64, seed: int = 0, steps: int = 40):
    policy = DeepEnsemblePolicy(
        input_dim=3,
        action_dim=2,
        config=DeepEnsembleConfig(num_members=num_members, hidden_sizes=(8, 8)),
        dtype=dtype,
    )
    x, y = make_training_data(3, 2, dtype=dtype)
    fit(policy, x, y, config=DeepEnsembleFitConfig(num_steps=steps, batch_size=16), seed=seed)
    return policy


def member_by_member(policy: DeepEnsemblePolicy, x: torch.Tensor):
    """Each member evaluated on its own, with plain ``F.linear``, in action units (NumPy out)."""
    z = (x - policy.input_normalizer.loc) / policy.input_normalizer.scale
    means, variances = [], []
    weights, biases = policy.network.weights, policy.network.biases
    for k in range(policy.num_members):
        h = z
        for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
            h = F.linear(h, w[k].detach().T, b[k, 0].detach())
            if i < len(weights) - 1:
                h = F.relu(h)
        mean, raw = h[:, :2], h[:, 2:]
        var = F.softplus(raw) + policy.config.min_variance
        s, loc = policy.output_normalizer.scale, policy.output_normalizer.loc
        means.append((mean * s + loc).detach().numpy())
        variances.append((var * s**2).detach().numpy())
    return np.stack(means), np.stack(variances)


def test_mixture_moments_match_a_direct_computation():
    policy = small_ensemble()
    x = torch.randn(6, 3, dtype=torch.float64) + 10.0
    pd = policy.predict(x, num_samples=2, seed=0)
    means, variances = member_by_member(policy, x)
    mixture_mean = means.mean(0)
    epistemic_var = ((means - mixture_mean) ** 2).mean(0)  # population variance over members
    total_var = variances.mean(0) + epistemic_var
    np.testing.assert_allclose(pd.mean.numpy(), mixture_mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(pd.epistemic_std.numpy() ** 2, epistemic_var, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(pd.std.numpy() ** 2, total_var, rtol=1e-10, atol=1e-14)
    member_means, member_vars = policy.member_moments(x)
    np.testing.assert_allclose(member_means.numpy(), means, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(member_vars.numpy(), variances, rtol=1e-10, atol=1e-14)


def test_samples_are_mixture_draws_stratified_over_members():
    policy = small_ensemble(num_members=3)
    x = torch.randn(2, 3, dtype=torch.float64) + 10.0
    pd = policy.predict(x, num_samples=6000, seed=1)
    # Monte Carlo tier: sample moments against the closed-form mixture moments.
    torch.testing.assert_close(pd.samples.mean(0), pd.mean, atol=0.1 * pd.std.max(), rtol=0)
    torch.testing.assert_close(pd.samples.std(0), pd.std, rtol=0.1, atol=0)
    # Pull the members far apart with tiny noise, so each draw's member can be read off.
    with torch.no_grad():
        head = policy.network.biases[-1]
        head[:, 0, :2] += 100.0 * torch.arange(3, dtype=torch.float64)[:, None]
        head[:, 0, 2:] = -30.0
    means, _ = policy.member_moments(x)

    def members_of(samples):  # S x N x A -> S member indices (checked equal across rows)
        idx = (samples[:, None] - means[None]).abs().sum(-1).argmin(1)  # S x N
        assert (idx == idx[:, :1]).all()
        return idx[:, 0]

    for seed in range(5):
        counts = torch.bincount(members_of(policy.predict(x, num_samples=7, seed=seed).samples))
        assert sorted(counts.tolist()) == [2, 2, 3]  # S = 7 over K = 3: as even as possible
    firsts = [
        int(members_of(policy.predict(x, num_samples=1, seed=s).samples)[0]) for s in range(60)
    ]
    assert set(firsts) == {0, 1, 2}  # a single draw's member is random, not always member 0


def test_controller_uses_all_members_or_a_seeded_subset():
    policy = small_ensemble(num_members=5)
    x = torch.randn(4, 3, dtype=torch.float64) + 10.0
    full = policy.controller(num_samples=25, seed=0)
    assert full.num_samples == 25 and full.members.tolist() == [0, 1, 2, 3, 4]
    pd = policy.predict(x, num_samples=1)
    out = full(x)
    torch.testing.assert_close(out.mean, pd.mean, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(out.std, pd.std, rtol=1e-12, atol=1e-12)
    subset = policy.controller(num_samples=2, seed=3)
    assert len(subset.members) == 2
    means, _ = policy.member_moments(x)
    torch.testing.assert_close(subset(x).mean, means[subset.members].mean(0), rtol=1e-12, atol=0)
    assert policy.controller(num_samples=2, seed=3).members.tolist() == subset.members.tolist()


def test_batched_training_trains_each_member_as_if_alone():
    """Member 0 of a 3-member ensemble equals a 1-member ensemble with the same seed: the summed
    loss and per-member data orders keep the members independent."""
    three, one = small_ensemble(num_members=3, steps=30), small_ensemble(num_members=1, steps=30)
    for w3, w1 in zip(three.network.weights, one.network.weights, strict=True):
        torch.testing.assert_close(w3[0], w1[0], rtol=1e-9, atol=1e-11)
    assert not torch.allclose(three.network.weights[0][0], three.network.weights[0][1])


@pytest.fixture(scope="module")
def sine_ensemble():
    x, y = make_sine_data(200, noise_std=0.1, seed=0)
    policy = DeepEnsemblePolicy(
        input_dim=1,
        action_dim=1,
        config=DeepEnsembleConfig(num_members=5, hidden_sizes=(32, 32)),
        dtype=torch.float64,
    )
    config = DeepEnsembleFitConfig(num_steps=800, batch_size=64, learning_rate=3e-3)
    fit(policy, x, y, config=config, seed=0, progress=False)
    return policy


def test_fits_a_noisy_sine_to_the_noise_level(sine_ensemble):
    """Same bounds as the GP test: RMSE <= 0.05 against the noiseless sine, <= 0.12 against
    fresh noisy targets (noise std 0.1), and a predicted std near the noise level."""
    grid = torch.linspace(-1.0, 1.0, 201, dtype=torch.float64)[:, None]
    pd = sine_ensemble.predict(grid, num_samples=1)
    assert (pd.mean - torch.sin(3 * grid)).square().mean().sqrt() <= 0.05
    x_new, y_new = make_sine_data(200, noise_std=0.1, seed=1)
    heldout = sine_ensemble.predict(x_new, num_samples=1).mean - y_new
    assert heldout.square().mean().sqrt() <= 0.12
    assert 0.07 <= pd.std.mean() <= 0.14


def test_epistemic_std_grows_out_of_distribution(sine_ensemble):
    inside = sine_ensemble.predict(
        torch.linspace(-1.0, 1.0, 101, dtype=torch.float64)[:, None], num_samples=1
    ).epistemic_std.mean()
    outside = sine_ensemble.predict(torch.tensor([[3.0]], dtype=torch.float64), num_samples=1)
    ratio = (outside.epistemic_std.mean() / inside).item()
    assert ratio >= 3.0, ratio


def test_float32_is_the_default_and_save_load_is_bitwise(tmp_path):
    policy = DeepEnsemblePolicy(input_dim=3, action_dim=2)
    assert policy.dtype == torch.float32 and policy.num_members == 5
    x, y = make_training_data(3, 2, dtype=torch.float32)
    fit(policy, x, y, config=DeepEnsembleFitConfig(num_steps=5, batch_size=16, bootstrap=True))
    loaded = load_policy(save_policy(policy, tmp_path / "ens"))
    assert loaded.config == policy.config and loaded.fit_record == policy.fit_record
    q = torch.randn(3, 3) + 10.0
    a, b = policy.predict(q, num_samples=7, seed=4), loaded.predict(q, num_samples=7, seed=4)
    assert torch.equal(a.samples, b.samples) and torch.equal(a.std, b.std)
    assert a.mean.dtype == torch.float32


def test_bootstrap_changes_the_members_and_is_seeded():
    x, y = make_training_data(3, 2)
    weights = []
    for bootstrap, seed in ((False, 0), (True, 0), (True, 0), (True, 1)):
        policy = DeepEnsemblePolicy(
            input_dim=3, action_dim=2, config=DeepEnsembleConfig(num_members=2), dtype=torch.float64
        )
        config = DeepEnsembleFitConfig(num_steps=10, batch_size=16, bootstrap=bootstrap)
        fit(policy, x, y, config=config, seed=seed)
        weights.append(policy.network.weights[0].detach().clone())
    assert not torch.equal(weights[0], weights[1])
    assert torch.equal(weights[1], weights[2])
    assert not torch.equal(weights[2], weights[3])


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"num_members": 0}, ValueError, "num_members"),
        ({"hidden_sizes": [8]}, TypeError, "hidden_sizes"),
        ({"hidden_sizes": (8, 0)}, ValueError, "hidden_sizes"),
        ({"activation": "gelu"}, ValueError, "activation"),
        ({"min_variance": 0.0}, ValueError, "min_variance"),
        ({"num_members": 2.0}, TypeError, "num_members"),
        ({"min_variance": float("inf")}, ValueError, "min_variance must be a finite number"),
        ({"standardize_targets": 0}, TypeError, "standardize_targets must be True or False"),
    ],
)
def test_config_refuses_wrong_types_and_values(kwargs, error, message):
    with pytest.raises(error, match=message):
        DeepEnsembleConfig(**kwargs)


def test_an_unfitted_policy_and_a_wrong_config_type_are_refused():
    policy = DeepEnsemblePolicy(input_dim=2, action_dim=1)
    with pytest.raises(ValueError, match="not fitted"):
        policy.predict(torch.zeros(1, 2), num_samples=1)
    with pytest.raises(ValueError, match="not fitted"):
        policy.controller(num_samples=1, seed=0)
    with pytest.raises(TypeError, match="DeepEnsembleConfig"):
        DeepEnsemblePolicy(input_dim=2, action_dim=1, config=object())
    with pytest.raises(ValueError, match="input_dim"):
        DeepEnsemblePolicy(input_dim=0, action_dim=1)
