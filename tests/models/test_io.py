"""Saving and loading policies (``models.io``): the round trip, the registry, the JSON helpers.

``test_policy_loading.py`` holds the table of damaged files a load must refuse.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

import pytest
import torch
from safetensors.torch import save_file
from torch import nn

from models.io import (
    config_from_dict,
    config_to_dict,
    dtype_from_name,
    dtype_to_name,
    load_policy,
    register_policy_kind,
    save_policy,
)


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


def test_save_load_round_trips_and_replaces_a_save_atomically(tmp_path):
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


def test_load_policy_refuses_a_missing_save_an_unknown_kind_and_an_unregistered_policy(tmp_path):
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
    """A JSON without "config" or that is not an object, a weights shape mismatch, corrupt
    weight bytes: each is a ValueError naming the file and the fault, never a raw KeyError,
    AttributeError, RuntimeError or SafetensorError."""
    path = save_policy(_LinearPolicy(2), tmp_path / "p")
    damage(path)
    with pytest.raises(ValueError, match=rf"load_policy: .*{re.escape(str(path / file))}") as info:
        load_policy(path)
    assert re.search(message, str(info.value), re.DOTALL), str(info.value)


def test_load_policy_reports_a_real_policy_config_without_a_field(tmp_path, fitted_policy):
    path = save_policy(fitted_policy("exact_gp"), tmp_path / "gp")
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
