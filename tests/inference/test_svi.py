"""SVI fitting: settings, minibatch scaling of the ELBO, the guides against Pyro's autoguides,
NaN stop, seeding, progress and the original code's snapshot selection."""

from __future__ import annotations

import math

import pyro
import pyro.distributions as dist
import pytest
import torch
from pyro.infer import Trace_ELBO
from pyro.infer.autoguide import AutoDelta, AutoNormal, init_to_value

from inference.fit import NonFiniteLossError, fit
from inference.svi import SVIConfig, default_svi_config, minibatch_elbo_loss, resolve_batching
from models.bbb import BBBConfig, BBBPolicy
from models.mc_dropout import MCDropoutConfig, MCDropoutPolicy
from models.thakur2019 import Thakur2019Config, Thakur2019Policy
from tests.models.policy_factories import make_sine_data

F64 = torch.float64


def small_bbb(**config) -> BBBPolicy:
    return BBBPolicy(
        input_dim=1, action_dim=1, config=BBBConfig(hidden_sizes=(8,), **config), dtype=F64
    )


def normalised_data(policy, num_rows: int = 40):
    x, y = make_sine_data(num_rows, dtype=F64)
    policy.input_normalizer.fit(x)
    policy.output_normalizer.fit(y)
    return policy.input_normalizer.transform(x), policy.output_normalizer.transform(y)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"num_epochs": 0}, ValueError, "num_epochs"),
        ({"num_steps": 0}, ValueError, "num_steps"),
        ({"batch_size": 0}, ValueError, "batch_size"),
        ({"batch_size": 8, "num_minibatches": 2}, ValueError, "at most one"),
        ({"num_particles": 1.5}, TypeError, "num_particles"),
        ({"learning_rate": -1e-3}, ValueError, "learning_rate"),
        ({"final_learning_rate": 0.0}, ValueError, "final_learning_rate"),
        ({"drop_remainder": "yes"}, TypeError, "drop_remainder"),
        ({"snapshot": "best"}, ValueError, "snapshot"),
        ({"loss": "torch"}, ValueError, "loss must be one of"),
        ({"warm_start": 1}, TypeError, "warm_start"),
        ({"learning_rate": float("inf")}, ValueError, "learning_rate must be a finite number"),
        ({"loss": 1}, TypeError, "loss must be one of"),
    ],
)
def test_config_refuses_wrong_types_and_values(kwargs, error, message):
    with pytest.raises(error, match=message):
        SVIConfig(**kwargs)


def test_batching_follows_the_original_rule():
    original = SVIConfig.thakur2019()
    assert resolve_batching(original, 205) == (10, 20)  # floor(205 / 20), remainder dropped
    assert resolve_batching(SVIConfig(num_minibatches=20), 205) == (10, 21)  # remainder kept
    assert resolve_batching(SVIConfig(batch_size=64), 100) == (64, 2)
    assert resolve_batching(SVIConfig(batch_size=500), 100) == (100, 1)
    assert resolve_batching(SVIConfig(), 100) == (100, 1)
    with pytest.raises(ValueError, match="exceeds the 10 training rows"):
        resolve_batching(SVIConfig(num_minibatches=20), 10)


def test_thakur2019_defaults_are_the_originals():
    config = default_svi_config(Thakur2019Policy(input_dim=2, action_dim=1))
    assert config == SVIConfig.thakur2019()
    assert (config.num_epochs, config.num_minibatches, config.drop_remainder) == (10001, 20, True)
    assert (config.learning_rate, config.num_particles, config.analytic_kl) == (1e-3, 1, False)
    assert config.snapshot == "best_minibatch_mse"
    assert default_svi_config(small_bbb()) == SVIConfig()


def _guide_draws_and_log_lik(policy, z, t):
    """Trace one guide draw and compute the Gaussian log likelihood of rows by hand."""
    values = policy.guide()
    w0, b0 = values["layers.0.weight"], values["layers.0.bias"]
    w1, b1 = values["layers.1.weight"], values["layers.1.bias"]
    f = torch.relu(z @ w0.T + b0) @ w1.T + b1
    return values, dist.Normal(f, policy.model.noise_scale).log_prob(t).sum(-1)


def _analytic_kl(policy):
    total = 0.0
    for _, loc, scale, _ in policy.guide.sites():
        prior = dist.Normal(torch.zeros_like(loc), policy.config.prior_scale)
        total = total + torch.distributions.kl_divergence(dist.Normal(loc, scale), prior).sum()
    return total


@pytest.mark.parametrize("analytic_kl", [True, False])
def test_minibatch_elbo_scales_the_likelihood_by_n_over_b_and_counts_the_kl_once(analytic_kl):
    """With the same weight draw (same seed): loss(batch) = KL - (N / B) log lik(batch), so the
    mean over a partition of the data into minibatches is exactly the full-data loss."""
    policy = small_bbb(init_scale=0.2)
    z, t = normalised_data(policy, 40)
    config = SVIConfig(analytic_kl=analytic_kl)
    torch.manual_seed(7)
    full = minibatch_elbo_loss(policy, z, t, num_data=40, config=config)
    batch_losses = []
    for idx in torch.arange(40).reshape(4, 10):
        torch.manual_seed(7)  # the guide draws first, so every call sees the same weights
        loss = minibatch_elbo_loss(
            policy, z[idx], t[idx], num_data=40, subsample=idx, config=config
        )
        torch.manual_seed(7)
        values, log_lik = _guide_draws_and_log_lik(policy, z[idx], t[idx])
        if analytic_kl:
            kl = _analytic_kl(policy)
        else:  # log q - log p at the same draw
            kl = sum(
                dist.Normal(loc, scale).log_prob(values[name]).sum()
                - dist.Normal(0.0, policy.config.prior_scale).log_prob(values[name]).sum()
                for name, loc, scale, _ in policy.guide.sites()
            )
        torch.testing.assert_close(loss, kl - 40 / 10 * log_lik.sum(), rtol=1e-12, atol=1e-10)
        batch_losses.append(loss)
    torch.testing.assert_close(torch.stack(batch_losses).mean(), full, rtol=1e-12, atol=1e-10)
    # ... and the full-data loss is the full-data negative ELBO estimate (KL once, scale 1).
    torch.manual_seed(7)
    _, log_lik = _guide_draws_and_log_lik(policy, z, t)
    if analytic_kl:
        torch.testing.assert_close(full, _analytic_kl(policy) - log_lik.sum(), rtol=1e-12, atol=0)


def test_hand_written_guides_give_pyros_autoguide_elbo():
    """The mean-field guide is AutoNormal's family and the point guide AutoDelta's: with equal
    parameters and seeds the two give the same Trace_ELBO loss."""
    policy = small_bbb(init_scale=0.1)
    z, t = normalised_data(policy, 30)
    locs = {name: loc.detach().clone() for name, loc, _, _ in policy.guide.sites()}
    with pyro.settings.context(module_local_params=True):
        auto = AutoNormal(policy.model, init_loc_fn=init_to_value(values=locs), init_scale=0.1)
        auto(z, t)  # builds its prototype
        elbo = Trace_ELBO(max_plate_nesting=1)
        torch.manual_seed(5)
        theirs = elbo.differentiable_loss(policy.model, auto, z, t)
        torch.manual_seed(5)
        ours = elbo.differentiable_loss(policy.model, policy.guide, z, t)
        torch.testing.assert_close(ours, theirs, rtol=1e-10, atol=0)

        dropout = MCDropoutPolicy(
            input_dim=1, action_dim=1, config=MCDropoutConfig(hidden_sizes=(8,)), dtype=F64
        )
        dropout.eval()  # compare the MAP objectives without dropout noise
        points = {
            f"layers.{i}.{kind}": p.detach().clone()
            for kind, params in (
                ("weight", dropout.guide.weight_loc),
                ("bias", dropout.guide.bias_loc),
            )
            for i, p in enumerate(params)
        }
        delta = AutoDelta(dropout.model, init_loc_fn=init_to_value(values=points))
        delta(z, t)
        theirs = elbo.differentiable_loss(dropout.model, delta, z, t)
        ours = elbo.differentiable_loss(dropout.model, dropout.guide, z, t)
        torch.testing.assert_close(ours, theirs, rtol=1e-10, atol=0)
    assert len(pyro.get_param_store()) == 0


def test_vectorised_particles_average_the_single_particle_losses():
    """num_particles = P evaluates P draws in one batch; their loss is the mean of P losses."""
    policy = small_bbb(init_scale=0.3)
    z, t = normalised_data(policy, 20)
    with torch.no_grad():
        torch.manual_seed(0)
        config = SVIConfig(num_particles=64)
        batched = minibatch_elbo_loss(policy, z, t, num_data=20, config=config)
        torch.manual_seed(1)
        single = torch.stack(
            [minibatch_elbo_loss(policy, z, t, num_data=20, config=SVIConfig()) for _ in range(64)]
        )
    # Monte Carlo tier: both estimate the same expectation.
    assert abs(float(batched - single.mean())) < 4 * float(single.std()) / math.sqrt(64) + 1e-6


def test_nan_loss_stops_the_fit_with_a_clear_error():
    policy = small_bbb()
    x, y = make_sine_data(40, dtype=F64)
    with pytest.raises(NonFiniteLossError, match=r"training loss became (nan|inf) at step 1"):
        fit(policy, x, y, config=SVIConfig(num_epochs=50, learning_rate=1e30), seed=0)
    with pytest.raises(ValueError, match="not fitted"):
        policy.predict(x, num_samples=2)


def test_fit_is_seeded_and_leaves_the_global_rng_alone():
    x, y = make_sine_data(40, dtype=F64)
    config = SVIConfig(num_epochs=6, batch_size=16, num_particles=2)
    states = []
    for seed in (3, 3, 4):
        policy = small_bbb()
        torch.manual_seed(99)
        before = torch.random.get_rng_state()
        result = fit(policy, x, y, config=config, seed=seed, progress=False)
        assert torch.equal(torch.random.get_rng_state(), before)
        assert result.num_steps == 6 * 3 == len(result.losses)
        assert result.details["batches_per_epoch"] == 3 and result.details["batch_size"] == 16
        states.append(policy.state_dict())
    for name in states[0]:
        assert torch.equal(states[0][name], states[1][name]), name
    assert not torch.equal(states[0]["guide.weight_loc.0"], states[2]["guide.weight_loc.0"])


def test_num_steps_fixes_the_budget_whatever_the_data_size():
    """A step budget cuts the last epoch short, and the steps it takes are the same steps an
    epoch budget takes (the same shuffles and draws), so it is the epoch fit stopped early."""
    x, y = make_sine_data(64, dtype=F64)
    by_epochs = fit(small_bbb(), x, y, config=SVIConfig(num_epochs=7, batch_size=16), seed=2)
    by_steps = fit(small_bbb(), x, y, config=SVIConfig(num_steps=25, batch_size=16), seed=2)
    assert by_steps.num_steps == len(by_steps.losses) == 25
    assert by_steps.losses == by_epochs.losses[:25]
    assert (by_steps.details["num_epochs"], by_steps.details["epochs_seen"]) == (7, 25 / 4)
    # Ten times the data: the same 25 steps, now a fraction of one epoch.
    x10, y10 = make_sine_data(640, dtype=F64)
    more = fit(small_bbb(), x10, y10, config=SVIConfig(num_steps=25, batch_size=16), seed=2)
    assert more.num_steps == 25 and more.details["epochs_seen"] == pytest.approx(25 / 40)
    # A budget of whole epochs is the epoch fit itself.
    whole = fit(small_bbb(), x, y, config=SVIConfig(num_steps=28, batch_size=16), seed=2)
    assert whole.losses == by_epochs.losses


def test_fit_shows_progress(capsys):
    x, y = make_sine_data(20, dtype=F64)
    fit(small_bbb(), x, y, config=SVIConfig(num_epochs=3), seed=0, progress=True)
    assert "SVI BBBPolicy" in capsys.readouterr().err


def test_fit_rejects_bad_settings():
    x, y = make_sine_data(20, dtype=F64)
    with pytest.raises(TypeError, match="SVIConfig"):
        fit(small_bbb(), x, y, config=BBBConfig(), seed=0)
    with pytest.raises(ValueError, match="seed"):
        fit(small_bbb(), x, y, config=SVIConfig(num_epochs=1), seed=-1)
    with pytest.raises(ValueError, match="exceeds"):
        fit(small_bbb(), x[:5], y[:5], config=SVIConfig(num_minibatches=20), seed=0)


def test_best_minibatch_mse_snapshot_keeps_the_parameters_of_the_best_step():
    """Full batch (one step per epoch): the snapshot equals a run stopped at the best step."""
    x, y = make_sine_data(30, dtype=F64)
    config = Thakur2019Config(num_members=5, hidden_sizes=(8,), init_loc="fan_in_uniform")

    def run(num_epochs: int, snapshot: str):
        policy = Thakur2019Policy(input_dim=1, action_dim=1, config=config, dtype=F64)
        svi = SVIConfig.thakur2019(
            num_epochs=num_epochs, num_minibatches=1, learning_rate=5e-2, snapshot=snapshot
        )
        return policy, fit(policy, x, y, config=svi, seed=0, progress=False)

    best, result = run(60, "best_minibatch_mse")
    mse = result.details["minibatch_mse"]
    step = result.details["best_step"]
    assert len(mse) == 60 and mse[step] == min(mse) == result.details["best_minibatch_mse"]
    assert 0 < step < 59, "the check needs a best step in the middle of the run"
    stopped, _ = run(step, "final")  # the parameters before step `step`'s update
    for name, value in best.state_dict().items():
        assert torch.equal(value, stopped.state_dict()[name]), name
    last, _ = run(60, "final")
    assert not torch.equal(last.guide.weight_loc[0], best.guide.weight_loc[0])
