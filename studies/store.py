"""A run directory: finished trials stored atomically, assembled tables, the manifest.

Layout (``RUN_FORMAT_VERSION`` 1)::

    RUN/
      run.json                      the run's identity: study, profile, resolved config, axes
      manifest.json                 provenance and counts (rewritten at the end of each sitting)
      trials/STAGE/TRIAL/           one finished trial: trial.json, tables/*.parquet, artifacts/
      failures/STAGE/TRIAL.json     the last error of a failed trial (removed once it succeeds)
      logs/STAGE/TRIAL.log          its traceback
      tables/NAME.parquet, .csv     every table, assembled from the trials (and aggregates)

A trial directory appears by one rename of a complete directory from ``trials/.staging/`` (which
a new sitting empties), and every other file by an atomic replace, so a SIGKILL at any moment
leaves nothing a reader could take for a result. ``run.lock`` keeps two sittings from writing one
directory at the same time.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from envs.atomic import atomic_write, atomic_write_text
from studies.schemas import SchemaError

__all__ = ["RUN_FORMAT_VERSION", "RunError", "RunResult", "RunStore", "load_run", "sittings_wall_s"]

RUN_FORMAT_VERSION = 1


class RunError(ValueError):
    """A run directory is missing, damaged, of another format, or not a run directory."""


def _write_json(path: Path, value: Any) -> None:
    atomic_write_text(path, json.dumps(value, indent=1, sort_keys=False, allow_nan=False) + "\n")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RunError(f"{path} is missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise RunError(f"{path} cannot be read: {err}") from None


class RunStore:
    """Reads and writes one run directory (see the module docstring)."""

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)

    # -- identity and manifest -------------------------------------------------------------------

    @property
    def identity_path(self) -> Path:
        return self.root / "run.json"

    @property
    def manifest_path(self) -> Path:
        return self.root / "manifest.json"

    def is_run(self) -> bool:
        return self.identity_path.is_file()

    def read_identity(self) -> dict[str, Any]:
        identity = _read_json(self.identity_path)
        version = identity.get("format_version") if isinstance(identity, dict) else None
        if version != RUN_FORMAT_VERSION:
            raise RunError(
                f"{self.root} holds run format {version!r}; this version reads format "
                f"{RUN_FORMAT_VERSION}"
            )
        return identity

    def write_identity(self, identity: Mapping[str, Any]) -> None:
        _write_json(self.identity_path, {"format_version": RUN_FORMAT_VERSION, **identity})

    def read_manifest(self) -> dict[str, Any]:
        return _read_json(self.manifest_path)

    def write_manifest(self, manifest: Mapping[str, Any]) -> None:
        _write_json(self.manifest_path, {"format_version": RUN_FORMAT_VERSION, **manifest})

    # -- trials ----------------------------------------------------------------------------------

    def prepare(self) -> None:
        """Create the directory and drop the staging area a killed sitting may have left."""
        (self.root / "trials").mkdir(parents=True, exist_ok=True)
        shutil.rmtree(self.root / "trials" / ".staging", ignore_errors=True)

    def trial_dir(self, tid: str) -> Path:
        return self.root / "trials" / tid

    def is_done(self, tid: str) -> bool:
        return (self.trial_dir(tid) / "trial.json").is_file()

    def read_trial(self, tid: str) -> dict[str, Any]:
        return _read_json(self.trial_dir(tid) / "trial.json")

    def read_trial_tables(self, tid: str) -> dict[str, pd.DataFrame]:
        record = self.read_trial(tid)
        tables = {}
        for name in record["tables"]:
            path = self.trial_dir(tid) / "tables" / f"{name}.parquet"
            try:
                tables[name] = pd.read_parquet(path)
            except Exception as err:  # pyarrow raises several types for a damaged file
                raise RunError(f"{path} cannot be read: {err}") from None
        return tables

    def write_trial(
        self,
        tid: str,
        record: Mapping[str, Any],
        tables: Mapping[str, pd.DataFrame],
        artifacts: Mapping[str, bytes],
    ) -> None:
        """Store a finished trial in one rename; clears an earlier failure of it."""
        final = self.trial_dir(tid)
        staging = self.root / "trials" / ".staging"
        staging.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=staging, prefix="trial-"))
        try:
            (tmp / "tables").mkdir()
            for name, frame in tables.items():
                frame.to_parquet(tmp / "tables" / f"{name}.parquet", index=False)
            for rel, data in artifacts.items():
                target = (tmp / "artifacts" / rel).resolve()
                if not target.is_relative_to((tmp / "artifacts").resolve()):
                    raise ValueError(f"artifact path {rel!r} leaves the trial directory")
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(data)
            record = {**record, "tables": sorted(tables), "artifacts": sorted(artifacts)}
            (tmp / "trial.json").write_text(json.dumps(record, indent=1, allow_nan=False))
            final.parent.mkdir(parents=True, exist_ok=True)
            if final.exists():  # an unfinished leftover cannot exist (one rename), but be safe
                shutil.rmtree(final)
            os.rename(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        self.failure_path(tid).unlink(missing_ok=True)

    def failure_path(self, tid: str) -> Path:
        return self.root / "failures" / f"{tid}.json"

    def log_path(self, tid: str) -> Path:
        return self.root / "logs" / f"{tid}.log"

    def write_failure(self, tid: str, record: Mapping[str, Any], traceback_text: str) -> None:
        atomic_write_text(self.log_path(tid), traceback_text)
        _write_json(self.failure_path(tid), {**record, "log": str(self.log_path(tid))})

    def read_failures(self) -> dict[str, dict[str, Any]]:
        root = self.root / "failures"
        failures = {}
        for path in sorted(root.rglob("*.json")) if root.is_dir() else []:
            tid = str(path.relative_to(root).with_suffix(""))
            failures[tid] = _read_json(path)
        return failures

    # -- assembled tables ------------------------------------------------------------------------

    def write_tables(self, tables: Mapping[str, pd.DataFrame]) -> None:
        """Write every table as Parquet and CSV; drop table files of names no longer written."""
        directory = self.root / "tables"
        directory.mkdir(parents=True, exist_ok=True)
        for name, frame in tables.items():
            atomic_write(
                directory / f"{name}.parquet", lambda p, f=frame: f.to_parquet(p, index=False)
            )
            atomic_write(directory / f"{name}.csv", lambda p, f=frame: f.to_csv(p, index=False))
        for path in directory.glob("*"):
            if path.suffix in (".parquet", ".csv") and path.stem not in tables:
                path.unlink()


def sittings_wall_s(manifest: Mapping[str, Any]) -> float:
    """The wall seconds of a run's sittings, summed from its manifest (sittings without both
    times are left out)."""
    from datetime import datetime

    total = 0.0
    for sitting in manifest.get("sittings", []):
        try:
            start = datetime.fromisoformat(sitting["started"])
            end = datetime.fromisoformat(sitting["finished"])
        except (KeyError, TypeError, ValueError):
            continue
        total += (end - start).total_seconds()
    return total


@dataclass(frozen=True)
class RunResult:
    """A run read back: its manifest, identity and tables.

    Attributes:
        path: the run directory.
        manifest: ``manifest.json``.
        identity: ``run.json`` (study, profile, resolved config, axes).
        tables: every assembled table by name, checked against the study's schemas.
    """

    path: Path
    manifest: dict[str, Any]
    identity: dict[str, Any]
    tables: dict[str, pd.DataFrame]

    @property
    def complete(self) -> bool:
        """Whether every trial of the run's config has finished."""
        return bool(self.manifest.get("complete"))


def load_run(path: Path | str) -> RunResult:
    """Read a run directory's tables as schema-checked DataFrames.

    Raises:
        RunError: not a run directory, another format version, a damaged file, or a table that
            does not match its schema.
    """
    from studies.registry import get_study

    store = RunStore(path)
    if not store.root.is_dir():
        raise RunError(f"{store.root} is not a directory")
    if not store.is_run():
        raise RunError(f"{store.root} is not a run directory (no run.json)")
    identity = store.read_identity()
    manifest = store.read_manifest()
    try:
        study = get_study(identity["study"])
    except KeyError as err:
        raise RunError(f"{store.root}: {err.args[0]}") from None
    tables = {}
    for name in manifest.get("tables", []):
        file = store.root / "tables" / f"{name}.parquet"
        try:
            frame = pd.read_parquet(file)
        except Exception as err:  # pyarrow raises several types for a damaged file
            raise RunError(f"{file} cannot be read: {err}") from None
        try:
            tables[name] = study.schema(name).validate(frame)
        except (KeyError, SchemaError) as err:
            raise RunError(f"{file}: {err.args[0]}") from None
    return RunResult(path=store.root, manifest=manifest, identity=identity, tables=tables)
