"""Normalisation, input validation and the save/load registry."""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from safetensors.torch import save_file
from torch import nn

from checks import check_num_samples, check_seed
from inference.fit import LossMonitor, NonFiniteLossError, fit
from models.io import (
    config_from_dict,
    config_to_dict,
    dtype_from_name,
    dtype_to_name,
    load_policy,
    register_policy_kind,
    save_policy,
)
from models.normalization import Standardizer
from models.seeding import seed_everything
from models.validation import as_tensor_2d, preserved_modes, seeded
from tests.models.policy_factories import POLICY_FACTORIES


def test_standardizer_matches_population_statistics_and_inverts():
    x = torch.randn(50, 3, dtype=torch.float64) * torch.tensor([1.0, 10.0, 0.1]) + 4.0
    s = Standardizer(3, dtype=torch.float64).fit(x)
    z = s.transform(x)
    torch.testing.assert_close(z.mean(0), torch.zeros(3, dtype=torch.float64), atol=1e-12, rtol=0)
    torch.testing.assert_close(z.std(0, correction=0), torch.ones(3, dtype=torch.float64))
    torch.testing.assert_close(s.inverse(z), x)
    torch.testing.assert_close(s.inverse_std(torch.ones(3, dtype=torch.float64)), s.scale)


def test_standardizer_constant_features_follow_the_original_rule():
    x = torch.tensor([[0.0, 5.0, -2.0], [0.0, 5.0, -2.0]], dtype=torch.float64)
    s = Standardizer(3, dtype=torch.float64).fit(x)
    torch.testing.assert_close(s.scale, torch.tensor([1.0, 5.0, 2.0], dtype=torch.float64))
    assert torch.equal(s.transform(x), torch.zeros_like(x))


def test_standardizer_rejects_bad_data():
    with pytest.raises(ValueError, match="empty"):
        Standardizer(2).fit(torch.zeros(0, 2))
    with pytest.raises(ValueError, match=r"N x 2"):
        Standardizer(2).fit(torch.zeros(3, 3))


def test_as_tensor_2d_messages():
    assert as_tensor_2d(np.ones(3), width=3, name="x", dtype=torch.float32).shape == (1, 3)
    with pytest.raises(ValueError, match="x must have 3 columns, got 2"):
        as_tensor_2d(torch.ones(4, 2), width=3, name="x", dtype=torch.float32)
    with pytest.raises(ValueError, match=r"x contain NaN or inf \(first bad rows: \[1\]\)"):
        as_tensor_2d([[0.0], [float("nan")]], width=1, name="x", dtype=torch.float32)
    with pytest.raises(ValueError, match="numeric"):
        as_tensor_2d([["a"]], width=1, name="x", dtype=torch.float32)
    for bad in (0, -3, np.int64(0)):
        with pytest.raises(ValueError, match="num_samples"):
            check_num_samples(bad)
    for bad in (1.0, True, "2"):
        with pytest.raises(TypeError, match="num_samples"):
            check_num_samples(bad)


def test_check_num_samples_accepts_numpy_integers():
    """Finding: ``check_num_samples(np.int64(2))`` was refused; any integer (not a bool) is
    accepted and returned as a Python int."""
    for value in (np.int64(2), np.int32(2), np.uint8(2)):
        assert check_num_samples(value) == 2 and type(check_num_samples(value)) is int


def test_as_tensor_2d_reports_float32_overflow_apart_from_nan_and_inf():
    """Finding: finite float64 values beyond float32's range became inf in the cast and were
    reported as "NaN or inf". Finiteness is checked on the values as given."""
    big = [[0.0, 0.0], [1e39, 1.0]]
    for values in (big, np.array(big), torch.tensor(big, dtype=torch.float64)):
        with pytest.raises(
            ValueError, match=r"x: values exceed the range of float32 .*first bad rows: \[1\]"
        ):
            as_tensor_2d(values, width=2, name="x", dtype=torch.float32)
        assert as_tensor_2d(values, width=2, name="x", dtype=torch.float64)[1, 0] == 1e39
    with pytest.raises(ValueError, match=r"x contain NaN or inf \(first bad rows: \[0\]\)"):
        as_tensor_2d(torch.tensor([[float("inf"), 0.0]]), width=2, name="x", dtype=torch.float32)
    largest = torch.finfo(torch.float32).max
    ok = as_tensor_2d(np.array([[largest, -largest]]), width=2, name="x", dtype=torch.float32)
    assert torch.isfinite(ok).all()


def test_as_tensor_2d_finite_values_whose_sum_overflows_pass_and_opposite_infs_fail():
    """The check sums first and looks elementwise only when the sum is not finite: finite values
    that overflow the sum are accepted, and +inf beside -inf (a NaN sum) is refused."""
    largest = torch.finfo(torch.float32).max
    ok = as_tensor_2d(torch.full((2, 3), largest), width=3, name="x", dtype=torch.float32)
    assert torch.isfinite(ok).all() and not torch.isfinite(ok.sum())
    with pytest.raises(ValueError, match=r"x contain NaN or inf \(first bad rows: \[1\]\)"):
        as_tensor_2d([[1.0, 2.0], [math.inf, -math.inf]], width=2, name="x", dtype=torch.float32)


@pytest.mark.parametrize(
    ("seed", "error", "message"),
    [
        (-1, ValueError, r"owner: seed must be an integer in \[0, 2\*\*63 - 1\], got -1"),
        (2**63, ValueError, "got 9223372036854775808"),
        (1.5, TypeError, r"owner: seed must be a non-negative integer, got 1.5 \(float\)"),
        (True, TypeError, r"got True \(bool\)"),
        (np.bool_(True), TypeError, "got np.True_"),
        ("0", TypeError, r"got '0' \(str\)"),
        (None, TypeError, r"got None \(NoneType\)"),
        (np.float64(2.0), TypeError, "float64"),
    ],
)
def test_check_seed_refuses_what_is_not_a_non_negative_integer(seed, error, message):
    with pytest.raises(error, match=message):
        check_seed(seed, "owner")


def test_check_seed_returns_python_ints_and_seeded_and_seed_everything_use_it():
    for value in (0, 7, np.int64(7), np.uint32(7), 2**63 - 1):
        assert check_seed(value, "owner") == int(value)
        assert type(check_seed(value, "owner")) is int
    with seeded(np.int64(3)):
        a = torch.rand(2)
    with seeded(3):
        b = torch.rand(2)
    assert torch.equal(a, b)
    with pytest.raises(TypeError, match=r"who: seed .*1.5"), seeded(1.5, "who"):
        pass
    with pytest.raises(ValueError, match=r"seeded: seed .*-1"), seeded(-1):
        pass
    with pytest.raises(TypeError, match=r"seed_everything: seed .*True"):
        seed_everything(True)
    with pytest.raises(ValueError, match=r"seed_everything: seed .*-2"):
        seed_everything(-2)


def test_preserved_modes_restores_flags_and_grad():
    net = nn.Sequential(nn.Linear(2, 2), nn.Dropout(0.5))
    net.train()
    net[1].eval()
    with preserved_modes(net):
        net.train()
        torch.set_grad_enabled(False)
    assert net.training and net[0].training and not net[1].training
    assert torch.is_grad_enabled()


def test_seeded_is_deterministic_and_restores_global_rng():
    torch.manual_seed(0)
    state = torch.random.get_rng_state()
    with seeded(3):
        a = torch.rand(3)
    assert torch.equal(torch.random.get_rng_state(), state)
    with seeded(3):
        b = torch.rand(3)
    assert torch.equal(a, b)


@register_policy_kind("test-linear")
class _LinearPolicy(nn.Module):
    def __init__(self, width: int) -> None:
        super().__init__()
        self.width = width
        self.linear = nn.Linear(width, 1)

    def config_dict(self):
        return {"width": self.width}

    @classmethod
    def from_config_dict(cls, config):
        return cls(**config)


def test_save_load_round_trip_and_atomic_replace(tmp_path):
    policy = _LinearPolicy(4)
    path = save_policy(policy, tmp_path / "p")
    path = save_policy(policy, tmp_path / "p")  # replacing an existing save works
    loaded = load_policy(path)
    assert isinstance(loaded, _LinearPolicy)
    for name, value in policy.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[name])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p"], "no temporary leftovers"
    meta = json.loads((path / "policy.json").read_text())
    assert meta["kind"] == "test-linear" and meta["config"] == {"width": 4}


def test_load_policy_errors(tmp_path):
    with pytest.raises(ValueError, match="is not a saved policy"):
        load_policy(tmp_path)
    path = save_policy(_LinearPolicy(2), tmp_path / "p")
    meta = json.loads((path / "policy.json").read_text())
    meta["kind"] = "nope"
    (path / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="unknown policy kind 'nope'"):
        load_policy(path)
    with pytest.raises(TypeError, match="not a registered policy kind"):
        save_policy(nn.Linear(2, 2), tmp_path / "q")


def _edit_meta(path, edit):
    meta = json.loads((path / "policy.json").read_text())
    (path / "policy.json").write_text(json.dumps(edit(meta)))


@pytest.mark.parametrize(
    ("damage", "file", "message"),
    [
        (
            lambda p: _edit_meta(p, lambda m: {k: v for k, v in m.items() if k != "config"}),
            "policy.json",
            "has no 'config' entry",
        ),
        (
            lambda p: _edit_meta(p, lambda m: [m]),
            "policy.json",
            "must hold a JSON object, got list",
        ),
        (lambda p: _edit_meta(p, lambda m: "policy"), "policy.json", "JSON object, got str"),
        (lambda p: (p / "policy.json").write_bytes(b"\xff\xfe{"), "policy.json", "not valid JSON"),
        (
            lambda p: _edit_meta(p, lambda m: {**m, "kind": ["test-linear"]}),
            "policy.json",
            r"unknown policy kind \['test-linear'\]",
        ),
        (
            lambda p: _edit_meta(p, lambda m: {**m, "config": [2]}),
            "policy.json",
            r"invalid 'test-linear' config .*TypeError",
        ),
        (
            lambda p: _edit_meta(p, lambda m: {**m, "config": {}}),
            "policy.json",
            r"invalid 'test-linear' config .*TypeError",
        ),
        (
            lambda p: _edit_meta(p, lambda m: {**m, "config": {"width": 3}}),
            "weights.safetensors",
            r"does not match the 'test-linear' policy .*size mismatch for linear.weight",
        ),
        (
            lambda p: (p / "weights.safetensors").write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{"),
            "weights.safetensors",
            "is not a readable safetensors file",
        ),
        (
            lambda p: (p / "weights.safetensors").write_bytes(b""),
            "weights.safetensors",
            "is not a readable safetensors file",
        ),
        (
            lambda p: save_file(
                {"linear.weight": torch.zeros(1, 2)}, str(p / "weights.safetensors")
            ),
            "weights.safetensors",
            r"does not match .*Missing key.*linear.bias",
        ),
        (
            lambda p: save_file(
                {
                    "linear.weight": torch.zeros(1, 2, dtype=torch.float64),
                    "linear.bias": torch.zeros(1),
                },
                str(p / "weights.safetensors"),
            ),
            "weights.safetensors",
            r"stores linear.weight as torch.float64, but .* torch.float32",
        ),
    ],
    ids=[
        "no-config",
        "list",
        "string",
        "not-utf8",
        "kind-not-a-string",
        "config-a-list",
        "config-empty",
        "shape-mismatch",
        "corrupt-header",
        "empty-weights",
        "missing-key",
        "dtype-mismatch",
    ],
)
def test_load_policy_turns_damaged_files_into_value_errors_naming_the_file(
    tmp_path, damage, file, message
):
    """Finding: a JSON without "config" (KeyError), one that is not an object
    (AttributeError), a weights shape mismatch (RuntimeError) or corrupt weight bytes
    (SafetensorError) escaped as raw errors; each is a ValueError naming the file and the fault."""
    path = save_policy(_LinearPolicy(2), tmp_path / "p")
    damage(path)
    with pytest.raises(ValueError, match=rf"load_policy: .*{re.escape(str(path / file))}") as info:
        load_policy(path)
    assert re.search(message, str(info.value), re.DOTALL), str(info.value)


def test_load_policy_reports_a_real_policy_config_without_a_field(tmp_path):
    policy = POLICY_FACTORIES["exact_gp"].fitted(
        input_dim=2, action_dim=1, dtype=torch.float64, seed=0
    )
    path = save_policy(policy, tmp_path / "gp")
    meta = json.loads((path / "policy.json").read_text())
    del meta["config"]["num_train_points"]
    (path / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"invalid 'exact_gp' config in .*policy.json .*KeyError"):
        load_policy(path)


@dataclass(frozen=True, kw_only=True)
class _ToyConfig:
    hidden_sizes: tuple[int, ...] = (4,)
    rate: float = 0.5


def test_config_and_dtype_json_helpers_round_trip_and_reject_bad_input():
    config = _ToyConfig(hidden_sizes=(7, 3), rate=0.25)
    values = config_to_dict(config)
    assert values == {"hidden_sizes": [7, 3], "rate": 0.25}
    assert config_from_dict(_ToyConfig, json.loads(json.dumps(values))) == config
    with pytest.raises(ValueError, match=r"_ToyConfig: unknown saved config fields \['width'\]"):
        config_from_dict(_ToyConfig, {"rate": 0.1, "width": 2})
    with pytest.raises(ValueError, match="expected a dict of fields, got list"):
        config_from_dict(_ToyConfig, [0.1])
    for dtype in (torch.float32, torch.float64):
        assert dtype_from_name(dtype_to_name(dtype)) is dtype
    with pytest.raises(ValueError, match="unknown dtype 'float16' in a saved config"):
        dtype_from_name("float16")


def test_fit_without_routine_and_loss_monitor():
    with pytest.raises(TypeError, match="no fitting routine"):
        fit(object(), torch.zeros(1, 1), torch.zeros(1, 1))
    monitor = LossMonitor(3, "t", progress=False)
    monitor.update(1.0)
    with pytest.raises(NonFiniteLossError, match="nan at step 1"):
        monitor.update(float("nan"))
    result = LossMonitor(1, "t", progress=False)
    result.update(2.0)
    out = result.result("m", solver="x")
    assert out.num_steps == 1 and out.final_loss == 2.0 and out.details == {"solver": "x"}
