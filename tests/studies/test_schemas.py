"""Tidy schemas: the checks a trial's tables go through, and reports/README.md kept in step."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

from studies.registry import get_study, list_studies
from studies.schemas import Column, SchemaError, TableSchema, schemas_markdown

ROOT = Path(__file__).resolve().parents[2]

SCHEMA = TableSchema(
    "demo",
    "rows",
    "One row per context and seed.",
    (
        Column("context", "str", "context id"),
        Column("seed", "int", "seed"),
        Column("reward", "float", "summed reward", "reward"),
        Column("note", "str", "optional note", nullable=True),
        Column("fit_time_s", "float", "fit time", "s", timing=True),
    ),
    keys=("context", "seed"),
)


def frame(**overrides):
    values = {
        "context": ["a", "b"],
        "seed": [0, 0],
        "reward": [1.0, 2.0],
        "note": [None, "x"],
        "fit_time_s": [0.1, 0.2],
    }
    values.update(overrides)
    return pd.DataFrame(values)


def test_a_matching_frame_passes_and_comes_back_in_schema_order():
    shuffled = frame()[["reward", "seed", "context", "fit_time_s", "note"]]
    assert list(SCHEMA.validate(shuffled).columns) == list(SCHEMA.column_names)
    assert SCHEMA.timing_columns == ("fit_time_s",)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (frame().drop(columns="reward"), "missing columns \\['reward'\\]"),
        (frame().assign(extra=1), "unexpected columns \\['extra'\\]"),
        (frame(seed=[0.5, 1.0]), "'seed' must be int"),
        (frame(reward=["1", "2"]), "'reward' must be float"),
        (frame(reward=[math.nan, 1.0]), "'reward' has missing values"),
        (frame(reward=[math.inf, 1.0]), "'reward' has inf values"),
        (frame(context=["a", "a"]), "key columns \\['context', 'seed'\\] repeat"),
        ([1, 2], "expected a pandas DataFrame"),
    ],
)
def test_schema_violations_raise_naming_the_table_and_column(bad, message):
    with pytest.raises(SchemaError, match=f"demo/rows: .*{message}"):
        SCHEMA.validate(bad)


def test_a_schema_refuses_keys_that_are_not_columns_and_duplicate_columns():
    with pytest.raises(ValueError, match="not columns"):
        TableSchema("demo", "t", "d", (Column("a", "int", "a"),), keys=("b",))
    with pytest.raises(ValueError, match="duplicate"):
        TableSchema("demo", "t", "d", (Column("a", "int", "a"), Column("a", "int", "a")))


def test_reports_readme_holds_every_studys_schemas():
    """reports/README.md's schema block is `python -m studies schemas`, so the two cannot drift."""
    text = (ROOT / "reports" / "README.md").read_text()
    block = text.split("<!-- schemas:begin -->\n", 1)[1].split("<!-- schemas:end -->", 1)[0]
    expected = schemas_markdown(s for name in list_studies() for s in get_study(name).schemas)
    assert block == expected, "regenerate the block with: python -m studies schemas"
