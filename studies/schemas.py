"""Tidy table schemas: every table's columns, dtypes, units and key columns, written once.

A study declares one :class:`TableSchema` per table it writes. The runner checks every trial's
tables against them before storing anything, :func:`studies.store.load_run` checks them again on
reading, and ``python -m studies schemas`` prints them as the Markdown that
``reports/README.md`` holds (a test keeps the two equal). Tables are named within their study:
``uncertainty_reward/detection`` and ``query_efficiency/detection`` are different tables.

The checks are written here rather than with pandera: they are the few rules the runner needs
(columns present and in order, a dtype kind per column, no NaN where a column forbids it, keys
unique), and pandera would add a dependency tree for them.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pandas as pd

__all__ = ["LATE_IMPROVEMENT", "Column", "SchemaError", "TableSchema", "schemas_markdown"]

Kind = Literal["int", "float", "bool", "str"]

_KIND_CHECKS = {
    "int": pd.api.types.is_integer_dtype,
    "float": pd.api.types.is_float_dtype,
    "bool": pd.api.types.is_bool_dtype,
    "str": lambda dtype: pd.api.types.is_string_dtype(dtype) or pd.api.types.is_object_dtype(dtype),
}


class SchemaError(ValueError):
    """A table does not match its schema; the message names the table and the column."""


@dataclass(frozen=True)
class Column:
    """One column of a tidy table.

    Attributes:
        name: column name.
        kind: ``"int"``, ``"float"``, ``"bool"`` or ``"str"``.
        description: what one value means (one line).
        unit: physical or other unit (``"s"``, ``"kg"``, ``"reward"``), ``""`` if none.
        nullable: whether missing values (NaN, None) are allowed; a float column that is not
            nullable must also be finite.
        timing: a wall-clock measurement, which differs between otherwise identical runs (tests
            that compare runs skip these columns).
    """

    name: str
    kind: Kind
    description: str
    unit: str = ""
    nullable: bool = False
    timing: bool = False


@dataclass(frozen=True)
class TableSchema:
    """A tidy table: one row per ``keys`` combination.

    Attributes:
        study: the study that writes it.
        name: the table's name within the study.
        description: what one row is.
        columns: every column, in order.
        keys: the columns that identify a row (unique together).
    """

    study: str
    name: str
    description: str
    columns: tuple[Column, ...]
    keys: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        names = [c.name for c in self.columns]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.qualified_name}: duplicate column names in {names}")
        missing = [k for k in self.keys if k not in names]
        if missing:
            raise ValueError(f"{self.qualified_name}: key columns {missing} are not columns")

    @property
    def qualified_name(self) -> str:
        """``study/name``."""
        return f"{self.study}/{self.name}"

    @property
    def column_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)

    @property
    def timing_columns(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns if c.timing)

    def validate(self, frame: pd.DataFrame, *, check_keys: bool = True) -> pd.DataFrame:
        """Check ``frame`` against the schema; returns it with the columns in schema order.

        Raises:
            SchemaError: a column is missing or extra, has the wrong dtype kind, holds NaN/inf
                where that is not allowed, or the key columns repeat.
        """
        if not isinstance(frame, pd.DataFrame):
            raise SchemaError(
                f"{self.qualified_name}: expected a pandas DataFrame, got {type(frame).__name__}"
            )
        missing = [c for c in self.column_names if c not in frame.columns]
        extra = [c for c in frame.columns if c not in self.column_names]
        if missing or extra:
            raise SchemaError(
                f"{self.qualified_name}: missing columns {missing}, unexpected columns {extra}"
            )
        frame = frame.loc[:, list(self.column_names)]
        for column in self.columns:
            values = frame[column.name]
            if len(values) and not _KIND_CHECKS[column.kind](values.dtype):
                raise SchemaError(
                    f"{self.qualified_name}: column {column.name!r} must be {column.kind}, "
                    f"got dtype {values.dtype}"
                )
            if column.nullable:
                continue
            if values.isna().any():
                raise SchemaError(
                    f"{self.qualified_name}: column {column.name!r} has missing values"
                )
            if column.kind == "float" and not np.isfinite(values.to_numpy(dtype=float)).all():
                raise SchemaError(f"{self.qualified_name}: column {column.name!r} has inf values")
        if check_keys and self.keys and frame.duplicated(list(self.keys)).any():
            dup = frame[frame.duplicated(list(self.keys), keep=False)].head(3)
            raise SchemaError(
                f"{self.qualified_name}: key columns {list(self.keys)} repeat, e.g. "
                f"{dup[list(self.keys)].to_dict('records')}"
            )
        return frame

    def markdown(self) -> str:
        """The schema as a Markdown section (heading, description, column table)."""
        lines = [
            f"### `{self.qualified_name}`",
            "",
            self.description,
            "",
            f"Keys: {', '.join(f'`{k}`' for k in self.keys) or 'none'}.",
            "",
            "| column | type | unit | description |",
            "|---|---|---|---|",
        ]
        for c in self.columns:
            notes = []
            if c.nullable:
                notes.append("may be missing")
            if c.timing:
                notes.append("timing")
            suffix = f" ({', '.join(notes)})" if notes else ""
            lines.append(f"| `{c.name}` | {c.kind} | {c.unit} | {c.description}{suffix} |")
        return "\n".join(lines)


def schemas_markdown(schemas: Iterable[TableSchema]) -> str:
    """Every schema as Markdown, in the given order."""
    return "\n\n".join(s.markdown() for s in schemas) + "\n"


def key_columns(schemas: Sequence[TableSchema]) -> dict[str, tuple[str, ...]]:
    """``{table name: key columns}`` for a study's schemas."""
    return {s.name: s.keys for s in schemas}


LATE_IMPROVEMENT = Column(
    "late_improvement",
    "float",
    "the loss's fall over the fit's last fifth of steps, as a share of its fall from the "
    "first fifth to the last (near 0: converged; missing: the loss did not fall or "
    "fewer than 5 steps)",
    nullable=True,
)
"""A fit's late improvement (:func:`inference.fit.late_improvement`), the column every study
that records its fits' convergence shares."""
