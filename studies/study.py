"""What a study is: a config, named profiles, stages of seeded trials, and tidy tables.

A study module declares

* a config class (:func:`studies.config.study_config`, a docstring under every field, with an
  integer ``seed`` field: the run seed),
* ``profiles``: ``smoke`` (the tests, under 30 s on 2 cores), ``default`` (a few minutes) and
  ``paper`` (the reproduction), each a mapping of overrides,
* ``axes``: the dotted config fields that only choose *which* trials exist (a list of seeds, grid
  values, a count of seeds). Changing an axis by adding values extends a run; changing anything
  else would alter existing trials and is refused. A trial may read only its own key's value of
  an axis,
* one or more :class:`Stage` s: each expands the config (and, for later stages, the tables of the
  stages it ``reads``) into trial keys, and runs one trial per key,
* an ``aggregate`` function recomputed from the stored trial tables at the end of every run,
* the :class:`~studies.schemas.TableSchema` of every table it writes.

A trial is a pure function ``(config, key, context) -> TrialOutput``; its seed derives from the
run seed and its stage and key alone (:func:`derive_trial_seed`), so it gives the same rows
whatever the worker count, order or engine.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from studies.schemas import TableSchema

__all__ = [
    "Stage",
    "Study",
    "TrialContext",
    "TrialOutput",
    "derive_trial_seed",
    "trial_id",
]

TrialKey = dict[str, Any]
"""A trial's key: JSON scalars (str, int, float, bool) by name, e.g. ``{"mass": 65, "seed": 0}``."""


@dataclass(frozen=True)
class TrialOutput:
    """What a trial returns.

    Attributes:
        tables: tidy tables by name (each must match the study's schema of that name, the key
            columns included; the runner adds missing key columns from the trial key).
        artifacts: files to keep beside the trial, by relative path (bytes: JSON, ``.npz``,
            safetensors; nothing that needs unpickling).
    """

    tables: Mapping[str, pd.DataFrame]
    artifacts: Mapping[str, bytes] = field(default_factory=dict)


@dataclass
class TrialContext:
    """What the runner gives a trial besides its config and key.

    Attributes:
        seed: the trial's seed (:func:`derive_trial_seed`).
        upstream: the tables of the stages this trial's stage reads, concatenated over their
            finished trials (empty for the first stage).
        cache: the content-keyed cache shared by trials, studies and runs
            (:class:`studies.cache.ContentCache`), or ``None`` when the run has none.
    """

    seed: int
    upstream: Mapping[str, pd.DataFrame]
    cache: Any = None


@dataclass(frozen=True)
class Stage:
    """A set of trials that runs after the stages it reads.

    Attributes:
        name: stage name (a directory name under ``trials/``).
        keys: ``(config, upstream tables) -> trial keys``.
        run: the trial function ``(config, key, context) -> TrialOutput``.
        reads: names of earlier stages whose tables ``keys`` and ``run`` receive.
    """

    name: str
    keys: Callable[[Any, Mapping[str, pd.DataFrame]], Sequence[TrialKey]]
    run: Callable[[Any, TrialKey, TrialContext], TrialOutput]
    reads: tuple[str, ...] = ()


@dataclass(frozen=True)
class Study:
    """A study: see the module docstring.

    Attributes:
        name: registry name (``python -m studies run NAME``; see :mod:`studies.registry`).
        config_class: the frozen config dataclass.
        profiles: ``{profile name: overrides}``; must hold ``smoke``, ``default`` and ``paper``.
        stages: the stages, in an order where every stage comes after those it reads.
        schemas: the schema of every table, trial tables and aggregates alike.
        axes: dotted config fields that only choose which trials exist.
        aggregate: ``(config, trial tables) -> aggregate tables``, recomputed on every run.
    """

    name: str
    config_class: type
    profiles: Mapping[str, Mapping[str, Any]]
    stages: tuple[Stage, ...]
    schemas: tuple[TableSchema, ...]
    axes: tuple[str, ...] = ()
    aggregate: Callable[[Any, Mapping[str, pd.DataFrame]], Mapping[str, pd.DataFrame]] | None = None

    def __post_init__(self) -> None:
        missing = {"smoke", "default", "paper"} - set(self.profiles)
        if missing:
            raise ValueError(f"study {self.name}: profiles {sorted(missing)} are missing")
        seen: set[str] = set()
        for stage in self.stages:
            unknown = [r for r in stage.reads if r not in seen]
            if unknown:
                raise ValueError(
                    f"study {self.name}: stage {stage.name!r} reads {unknown}, which do not come "
                    "before it"
                )
            seen.add(stage.name)
        for schema in self.schemas:
            if schema.study != self.name:
                raise ValueError(f"study {self.name}: schema {schema.qualified_name} is another's")

    def schema(self, table: str) -> TableSchema:
        """The schema of ``table`` (``KeyError`` naming the known tables if absent)."""
        for schema in self.schemas:
            if schema.name == table:
                return schema
        known = ", ".join(s.name for s in self.schemas)
        raise KeyError(f"study {self.name} has no table {table!r}; its tables: {known}")

    def stage(self, name: str) -> Stage:
        for stage in self.stages:
            if stage.name == name:
                return stage
        raise KeyError(f"study {self.name} has no stage {name!r}")


def _canonical(stage: str, key: Mapping[str, Any]) -> str:
    for name, value in key.items():
        if not isinstance(value, str | int | float | bool) or isinstance(value, np.generic):
            raise TypeError(
                f"trial key {name}={value!r}: values must be str, int, float or bool "
                f"(got {type(value).__name__})"
            )
    return json.dumps({"stage": stage, "key": dict(key)}, sort_keys=True, separators=(",", ":"))


def derive_trial_seed(run_seed: int, stage: str, key: Mapping[str, Any]) -> int:
    """A trial's seed from the run seed, its stage and its key alone (a 63-bit integer).

    The key's canonical JSON is hashed (SHA-256) into the ``spawn_key`` of a NumPy
    ``SeedSequence`` under the run seed, so neighbouring keys get independent streams.
    """
    digest = hashlib.sha256(_canonical(stage, key).encode()).digest()
    words = tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))
    state = np.random.SeedSequence(run_seed, spawn_key=words).generate_state(2, dtype=np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1])) & (2**63 - 1)


_UNSAFE = re.compile(r"[^A-Za-z0-9_.=+,-]+")


def trial_id(stage: str, key: Mapping[str, Any]) -> str:
    """A file-system-safe, stable id: ``stage/name=value,...-<hash>`` (the hash keeps it unique)."""
    digest = hashlib.sha256(_canonical(stage, key).encode()).hexdigest()[:10]
    body = ",".join(f"{k}={v}" for k, v in sorted(key.items()))
    slug = _UNSAFE.sub("_", body)[:80] or "trial"
    return f"{stage}/{slug}-{digest}"
