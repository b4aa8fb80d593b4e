"""The contract every policy family satisfies, run over every registered factory."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch
from torch import nn

from inference.fit import LossMonitor, NonFiniteLossError, fit
from models import Controller, PredictiveDistribution, PredictivePolicy
from models.io import load_policy, save_policy
from models.policy import NotFittedError, Policy
from tests.models.conftest import ACTION_DIM, INPUT_DIM
from tests.models.policy_factories import POLICY_FACTORIES, make_training_data

FAMILIES = sorted(POLICY_FACTORIES)


def test_every_family_has_a_factory():
    assert {"bbb", "mc_dropout", "exact_gp", "sparse_gp", "ensemble", "thakur2019"} <= set(
        FAMILIES
    ), FAMILIES


def query(n: int, dtype=torch.float64) -> torch.Tensor:
    g = torch.Generator().manual_seed(n)
    return (10.0 + 4.0 * torch.rand(n, INPUT_DIM, generator=g) - 2.0).to(dtype)


@pytest.mark.parametrize("name", FAMILIES)
def test_every_family_satisfies_the_protocols(name, fitted_policy):
    policy = fitted_policy(name)
    assert isinstance(policy, PredictivePolicy)
    assert policy.input_dim == INPUT_DIM and policy.action_dim == ACTION_DIM
    assert isinstance(policy.controller(num_samples=4, seed=0), Controller)


@pytest.mark.parametrize("name", FAMILIES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("num_rows", [1, 7])
@pytest.mark.parametrize("num_samples", [1, 16])
def test_predict_returns_the_contracts_shapes_and_dtypes(
    name, dtype, num_rows, num_samples, fitted_policy
):
    policy = fitted_policy(name, dtype)
    pd = policy.predict(query(num_rows, dtype), num_samples=num_samples, seed=1)
    assert isinstance(pd, PredictiveDistribution)
    assert pd.mean.shape == pd.std.shape == (num_rows, ACTION_DIM)
    assert pd.samples is not None and pd.samples.shape == (num_samples, num_rows, ACTION_DIM)
    assert pd.epistemic_std is not None and pd.epistemic_std.shape == (num_rows, ACTION_DIM)
    for t in (pd.mean, pd.std, pd.samples, pd.epistemic_std):
        assert t.dtype == dtype
        assert torch.isfinite(t).all()
        assert not t.requires_grad
    assert (pd.epistemic_std >= 0).all()
    # Total std includes the noise: never below the epistemic part (float rounding aside).
    assert (pd.std >= pd.epistemic_std * (1 - 1e-6)).all()
    assert pd.uncertainty().shape == (num_rows,)


@pytest.mark.parametrize("name", FAMILIES)
def test_predict_accepts_numpy_inputs(name, fitted_policy):
    policy = fitted_policy(name)
    x = query(5)
    a = policy.predict(x, num_samples=8, seed=3)
    b = policy.predict(x.numpy(), num_samples=8, seed=3)
    torch.testing.assert_close(a.mean, b.mean, rtol=0, atol=0)


@pytest.mark.parametrize("name", FAMILIES)
def test_same_seed_same_samples_and_global_rng_untouched(name, fitted_policy):
    policy = fitted_policy(name)
    x = query(7)
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    a = policy.predict(x, num_samples=16, seed=5)
    assert torch.equal(torch.random.get_rng_state(), before), "a seeded predict moved the RNG"
    b = policy.predict(x, num_samples=16, seed=5)
    c = policy.predict(x, num_samples=16, seed=6)
    torch.testing.assert_close(a.samples, b.samples, rtol=0, atol=0)
    torch.testing.assert_close(a.std, b.std, rtol=0, atol=0)
    assert not torch.equal(a.samples, c.samples)


@pytest.mark.parametrize("name", FAMILIES)
@pytest.mark.parametrize("training", [True, False])
@pytest.mark.parametrize("grad", [True, False])
def test_predict_leaves_modes_as_found(name, training, grad, fitted_policy):
    policy = fitted_policy(name)
    modules = [m for m in vars(policy).values() if isinstance(m, nn.Module)]
    if isinstance(policy, nn.Module):
        modules.append(policy)
    assert modules, "policies are expected to own torch modules"
    for module in modules:
        module.train(training)
    flags = [(m, m.training) for module in modules for m in module.modules()]
    torch.set_grad_enabled(grad)
    policy.predict(query(3), num_samples=4, seed=0)
    assert torch.is_grad_enabled() == grad
    assert all(m.training == flag for m, flag in flags)
    for module in modules:
        module.eval()


@pytest.mark.parametrize("name", FAMILIES)
@pytest.mark.parametrize("batch", [1, 5])
def test_controller_is_frozen_and_batched(name, batch, fitted_policy):
    policy = fitted_policy(name)
    controller = policy.controller(num_samples=16, seed=2)
    assert controller.num_samples == 16
    x = query(batch)
    first, second = controller(x), controller(x)
    assert first.mean.shape == first.std.shape == (batch, ACTION_DIM)
    torch.testing.assert_close(first.mean, second.mean, rtol=0, atol=0)
    torch.testing.assert_close(first.std, second.std, rtol=0, atol=0)
    # Row i of a batch equals evaluating row i alone: draws are shared across the batch.
    alone = controller(x[-1:])
    torch.testing.assert_close(first.mean[-1:], alone.mean, rtol=1e-6, atol=1e-9)
    torch.testing.assert_close(first.std[-1:], alone.std, rtol=1e-6, atol=1e-9)
    again = policy.controller(num_samples=16, seed=2)(x)
    torch.testing.assert_close(first.mean, again.mean, rtol=0, atol=0)


@pytest.mark.parametrize("name", FAMILIES)
def test_a_loaded_policy_predicts_bit_identically(name, tmp_path, fitted_policy):
    policy = fitted_policy(name)
    x = query(7)
    path = save_policy(policy, tmp_path / name)
    loaded = load_policy(path)
    assert type(loaded) is type(policy)
    a = policy.predict(x, num_samples=16, seed=9)
    b = loaded.predict(x, num_samples=16, seed=9)
    for u, v in ((a.mean, b.mean), (a.std, b.std), (a.samples, b.samples)):
        torch.testing.assert_close(u, v, rtol=0, atol=0)
    ca = policy.controller(num_samples=8, seed=1)(x)
    cb = loaded.controller(num_samples=8, seed=1)(x)
    torch.testing.assert_close(ca.mean, cb.mean, rtol=0, atol=0)


@pytest.mark.parametrize("name", FAMILIES)
def test_one_fitted_flag_one_not_fitted_error_and_one_saved_layout(name, tmp_path, fitted_policy):
    """Every family is a models.policy.Policy: not fitted until a fit records itself, the same
    error before that, and the same saved layout (format version 2) with the fit record."""
    factory = POLICY_FACTORIES[name]
    policy = factory.build(input_dim=INPUT_DIM, action_dim=ACTION_DIM, dtype=torch.float64)
    assert isinstance(policy, Policy) and not policy.is_fitted and policy.fit_record == {}
    message = rf"^{type(policy).__name__} is not fitted: call inference\.fit\(policy, inputs"
    with pytest.raises(NotFittedError, match=message):
        policy.predict(query(2), num_samples=2)
    with pytest.raises(NotFittedError, match=message):
        policy.controller(num_samples=2, seed=0)
    trained = fitted_policy(name)
    assert trained.is_fitted and trained.fit_record["method"]
    meta = json.loads((save_policy(trained, tmp_path / name) / "policy.json").read_text())
    assert meta["format_version"] == 2
    layout = {"input_dim", "action_dim", "dtype", "model", "fit_record", *policy.saved_sizes}
    assert set(meta["config"]) == layout
    assert meta["config"]["fit_record"] == json.loads(json.dumps(trained.fit_record))
    assert load_policy(tmp_path / name).fit_record == meta["config"]["fit_record"]


@pytest.mark.parametrize("name", FAMILIES)
def test_a_fit_that_stops_leaves_the_policy_unfitted(name, monkeypatch):
    """A fit clears the record before it trains, so a refit whose loss stops being finite
    (every routine's LossMonitor raises) leaves no stale fitted flag."""
    factory = POLICY_FACTORIES[name]
    policy = factory.build(input_dim=INPUT_DIM, action_dim=ACTION_DIM, dtype=torch.float64)
    x, y = make_training_data(INPUT_DIM, ACTION_DIM)
    fit(policy, x, y, config=factory.fit_config, seed=0, progress=False)
    assert policy.is_fitted

    def stop(self, loss):
        raise NonFiniteLossError("training loss became nan at step 0")

    monkeypatch.setattr(LossMonitor, "update", stop)
    with pytest.raises(NonFiniteLossError):
        fit(policy, x, y, config=factory.fit_config, seed=0, progress=False)
    assert not policy.is_fitted and policy.fit_record == {}


def test_a_policy_saved_in_format_version_1_is_refused_naming_the_version(tmp_path, fitted_policy):
    path = save_policy(fitted_policy("bbb"), tmp_path / "bbb")
    meta = json.loads((path / "policy.json").read_text())
    meta["format_version"] = 1
    (path / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"unsupported format version 1 .*reads format version 2"):
        load_policy(path)


@pytest.mark.parametrize("name", FAMILIES)
@pytest.mark.parametrize(
    ("inputs", "message"),
    [
        (torch.zeros(4, INPUT_DIM + 1), "columns"),
        (torch.full((2, INPUT_DIM), float("nan")), "NaN or inf"),
        (torch.full((2, INPUT_DIM), float("inf")), "NaN or inf"),
        (torch.zeros(0, INPUT_DIM), "empty"),
    ],
)
def test_bad_prediction_inputs_raise_value_error(name, inputs, message, fitted_policy):
    policy = fitted_policy(name)
    with pytest.raises(ValueError, match=message):
        policy.predict(inputs.double(), num_samples=4)
    with pytest.raises(ValueError, match=message):
        policy.controller(num_samples=4, seed=0)(inputs.double())


@pytest.mark.parametrize("name", FAMILIES)
@pytest.mark.parametrize(
    ("num_samples", "error"), [(0, ValueError), (-1, ValueError), (2.5, TypeError)]
)
def test_num_samples_below_one_or_not_an_int_raises(name, num_samples, error, fitted_policy):
    policy = fitted_policy(name)
    with pytest.raises(error, match="num_samples"):
        policy.predict(query(2), num_samples=num_samples)
    with pytest.raises(error, match="num_samples"):
        policy.controller(num_samples=num_samples, seed=0)


@pytest.mark.parametrize("name", FAMILIES)
@pytest.mark.parametrize(
    ("corrupt", "message"),
    [
        (lambda x, y: (x[:, :-1], y), "columns"),
        (lambda x, y: (x, y[:, :1]), "columns"),
        (lambda x, y: (x[:0], y[:0]), "empty"),
        (lambda x, y: (x.index_fill(0, torch.tensor([3]), float("nan")), y), "NaN or inf"),
        (lambda x, y: (x, y.index_fill(0, torch.tensor([0]), float("inf"))), "NaN or inf"),
        (lambda x, y: (x[:5], y[:4]), "rows"),
    ],
)
def test_bad_training_data_raises_value_error(name, corrupt, message):
    factory = POLICY_FACTORIES[name]
    policy = factory.build(input_dim=INPUT_DIM, action_dim=ACTION_DIM, dtype=torch.float64)
    x, y = make_training_data(INPUT_DIM, ACTION_DIM)
    x, y = corrupt(x, y)
    with pytest.raises(ValueError, match=message):
        fit(policy, x, y, config=factory.fit_config, seed=0, progress=False)


BAD_SEEDS = [-1, 1.5, True, "0"]


def _seed_error(seed) -> type[Exception]:
    """A negative integer is a ValueError; anything that is not an integer a TypeError."""
    return ValueError if isinstance(seed, int) and not isinstance(seed, bool) else TypeError


@pytest.mark.parametrize("name", FAMILIES)
@pytest.mark.parametrize("seed", BAD_SEEDS, ids=repr)
def test_bad_seeds_are_refused_by_predict_controller_and_fit(name, seed, fitted_policy):
    """Every entry point refuses a seed that is not a non-negative integer, naming the owner
    and the value: ``1.5`` or ``True`` would otherwise run seed 1, and a negative seed would
    fail inside NumPy or torch, if at all."""
    policy = fitted_policy(name)
    owner = type(policy).__name__
    value = re.escape(repr(seed))
    with pytest.raises(_seed_error(seed), match=rf"{owner}\.predict: seed.*{value}"):
        policy.predict(query(2), num_samples=4, seed=seed)
    with pytest.raises(_seed_error(seed), match=rf"{owner}\.controller: seed.*{value}"):
        policy.controller(num_samples=4, seed=seed)
    factory = POLICY_FACTORIES[name]
    fresh = factory.build(input_dim=INPUT_DIM, action_dim=ACTION_DIM, dtype=torch.float64)
    x, y = make_training_data(INPUT_DIM, ACTION_DIM)
    with pytest.raises(_seed_error(seed), match=rf"fit\({owner}\): seed.*{value}"):
        fit(fresh, x, y, config=factory.fit_config, seed=seed, progress=False)


@pytest.mark.parametrize("name", FAMILIES)
def test_controller_refuses_no_seed_and_numpy_seeds_equal_python_ones(name, fitted_policy):
    """The protocol's controller takes ``seed: int``: ``None`` would give unreproducible draws."""
    policy = fitted_policy(name)
    with pytest.raises(TypeError, match=r"controller.*seed.*None"):
        policy.controller(num_samples=4, seed=None)
    x = query(3)
    a = policy.predict(x, num_samples=4, seed=np.int64(7))
    b = policy.predict(x, num_samples=4, seed=7)
    torch.testing.assert_close(a.samples, b.samples, rtol=0, atol=0)
    ca = policy.controller(num_samples=np.int64(4), seed=np.int64(7))(x)
    cb = policy.controller(num_samples=4, seed=7)(x)
    torch.testing.assert_close(ca.std, cb.std, rtol=0, atol=0)
