"""Config resolution: profile, TOML file and --set layers, validated strictly."""

from __future__ import annotations

import math

import pytest

from studies.config import (
    ConfigError,
    config_hash,
    config_to_dict,
    field_docs,
    load_toml,
    parse_set,
    resolve_config,
    study_config,
)


@study_config
class TrainConfig:
    """Nested config."""

    contexts: tuple[float, ...] = (65.0,)
    """Training contexts."""

    num_epochs: int = 10
    """Epochs."""


@study_config
class DemoConfig:
    """A config with every kind of field."""

    seed: int = 0
    """Run seed."""

    rate: float = 0.5
    """A rate in (0, 1]."""

    domain: str = "SlidingBlock"
    """A name."""

    flag: bool = False
    """A switch."""

    train: TrainConfig = TrainConfig()
    """The nested part."""

    def __post_init__(self) -> None:
        if not 0 < self.rate <= 1:
            raise ValueError(f"DemoConfig: rate must be in (0, 1], got {self.rate}")


def test_layers_apply_in_order_and_dotted_keys_reach_nested_fields():
    config = resolve_config(
        DemoConfig,
        profile={"rate": 0.2, "train": {"num_epochs": 3}},
        file_values={"rate": 0.3, "domain": "Furuta"},
        sets=[parse_set("train.contexts=[60, 5]"), parse_set("rate=0.4")],
    )
    assert config.rate == 0.4 and config.domain == "Furuta"
    assert config.train == TrainConfig(contexts=(60.0, 5.0), num_epochs=3)
    values = config_to_dict(config)
    assert values["train"]["contexts"] == [60.0, 5.0]
    assert resolve_config(DemoConfig, file_values=values) == config


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        ([("seed", True)], "field 'seed': Input should be a valid integer, got True"),
        ([("seed", "5")], "field 'seed'"),
        ([("seed", 1.5)], "field 'seed'"),
        ([("rate", math.nan)], "field 'rate': Input should be a finite number"),
        ([("rate", 2.0)], "rate must be in \\(0, 1\\]"),
        ([("flag", 1)], "field 'flag'"),
        ([("bogus", 1)], "unknown field 'bogus'; allowed fields here: seed, rate, domain, flag"),
        ([("train.bogus", 1)], "unknown field 'train.bogus'; allowed fields here: contexts"),
        ([("train.contexts", [65, "a"])], "field 'train.contexts.1'"),
    ],
)
def test_wrong_types_values_and_keys_are_one_line_config_errors(sets, message):
    with pytest.raises(ConfigError, match=message) as info:
        resolve_config(DemoConfig, sets=sets)
    assert "\n" not in str(info.value)


def test_set_values_are_toml_with_bare_words_as_strings():
    assert parse_set("train.contexts=[65]") == ("train.contexts", [65])
    assert parse_set("domain=SlidingBlock") == ("domain", "SlidingBlock")
    assert parse_set("domain='a b'") == ("domain", "a b")
    assert parse_set("flag=true") == ("flag", True)
    assert parse_set("rate=1e-3") == ("rate", 0.001)
    for bad in ("noequals", "=1", "a..b=1", "x=", "x=[1,"):
        with pytest.raises(ConfigError):
            parse_set(bad)


def test_toml_files_that_are_missing_or_malformed_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_toml(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("rate = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_toml(bad)
    with pytest.raises(ConfigError, match="is a directory"):
        load_toml(tmp_path)


def test_field_docs_read_the_docstring_under_each_field():
    docs = field_docs(DemoConfig)
    assert docs["rate"] == "A rate in (0, 1]." and docs["train"] == "The nested part."


def test_config_hash_is_stable_and_order_free():
    assert config_hash({"a": 1, "b": [1, 2]}) == config_hash({"b": [1, 2], "a": 1})
    assert config_hash({"a": 1}) != config_hash({"a": 2})
