"""A content-keyed cache for expensive intermediate results (demonstrations, fits, evaluations).

An entry is a directory named by the SHA-256 of everything the result depends on: a ``kind``
(``"demonstrations"``, ``"fit"``), the caller's key parts (configs, contexts, seeds, the
fingerprint of the data) and the fingerprint of the library's own source code (``checks``,
``models``, ``inference``, ``envs``, ``lfd``), so a change to the fitting code never serves a
stale fit. It is shared by trials, studies and runs, and safe under concurrent workers: a file
lock per key makes a second worker wait for the first one's result instead of computing it again,
and an entry appears by one atomic rename of a complete directory, so a killed worker leaves no
entry that a reader could take for a result.

The cache lives on the local disk (``--cache-dir``, by default ``$UNSURE_CACHE_DIR`` or
``reports/cache``); on a Dask cluster of several machines each machine keeps its own unless the
directory is on a shared file system. Delete the directory to clear it.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import io
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Mapping
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from filelock import FileLock

__all__ = ["ContentCache", "default_cache_dir", "fingerprint", "library_fingerprint"]

LIBRARY_PACKAGES = ("checks", "models", "inference", "envs", "lfd")
"""The packages whose source code is part of every cache key."""


def default_cache_dir() -> Path:
    """``$UNSURE_CACHE_DIR`` if set, else ``reports/cache`` under the working directory."""
    return Path(os.environ.get("UNSURE_CACHE_DIR") or Path("reports") / "cache")


@cache
def library_fingerprint() -> str:
    """SHA-256 over the source of the library packages (file names and contents, sorted)."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for package in LIBRARY_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _encode(value: Any) -> Any:
    """A JSON-able, canonical form of ``value`` (arrays and frames by the hash of their bytes)."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, enum.Enum):
        return {"__enum__": f"{type(value).__qualname__}.{value.name}"}
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        value = float(value)
        return value if math.isfinite(value) else {"__float__": repr(value)}
    if isinstance(value, np.ndarray):
        array = np.ascontiguousarray(value)
        return {
            "__array__": str(array.dtype),
            "shape": list(array.shape),
            "sha256": hashlib.sha256(array.tobytes()).hexdigest(),
        }
    if isinstance(value, pd.DataFrame):
        hashed = pd.util.hash_pandas_object(value, index=True).to_numpy()
        return {"__frame__": list(map(str, value.columns)), "sha256": _encode(hashed)["sha256"]}
    if hasattr(value, "detach") and hasattr(value, "numpy"):  # a torch tensor, without torch
        return {"__tensor__": _encode(value.detach().cpu().numpy())}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = {
            f.name: _encode(getattr(value, f.name)) for f in dataclasses.fields(value) if f.compare
        }
        return {"__dataclass__": type(value).__qualname__, **fields}
    if isinstance(value, Mapping):
        return {str(k): _encode(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, list | tuple):
        return [_encode(v) for v in value]
    if isinstance(value, Path):
        return {"__path__": str(value)}
    raise TypeError(f"cannot fingerprint a {type(value).__name__}; pass its defining values")


def fingerprint(*parts: Any) -> str:
    """SHA-256 of the canonical JSON of ``parts`` (see :func:`_encode` for what is accepted)."""
    text = json.dumps(_encode(list(parts)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


class ContentCache:
    """Directories of results keyed by content (see the module docstring).

    Attributes:
        root: the cache directory.
        hits: entries this object served from disk.
        misses: entries it computed.
    """

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)
        self.hits = 0
        self.misses = 0

    def key(self, kind: str, *parts: Any) -> str:
        """The entry key of ``kind`` and ``parts`` (the library's code fingerprint included)."""
        return fingerprint(kind, library_fingerprint(), *parts)

    def _entry(self, kind: str, key: str) -> Path:
        return self.root / kind / key[:2] / key

    def directory(self, kind: str, parts: Any, build: Callable[[Path], None]) -> Path:
        """The entry directory of ``kind``/``parts``, built by ``build(tmp_dir)`` if absent.

        ``build`` writes the result's files into the empty directory it is given; on success the
        directory is renamed into place. If ``build`` raises, nothing is stored.
        """
        if not isinstance(kind, str) or not kind.isidentifier():
            raise ValueError(f"cache kind must be an identifier, got {kind!r}")
        key = self.key(kind, parts)
        entry = self._entry(kind, key)
        if entry.is_dir():
            self.hits += 1
            return entry
        entry.parent.mkdir(parents=True, exist_ok=True)
        with FileLock(str(entry.parent / f".{key}.lock")):
            if entry.is_dir():  # another worker built it while this one waited
                self.hits += 1
                return entry
            tmp = Path(tempfile.mkdtemp(dir=entry.parent, prefix=f".{key}.", suffix=".tmp"))
            try:
                build(tmp)
                (tmp / "key.json").write_text(
                    json.dumps({"kind": kind, "parts": _encode(parts)}, sort_keys=True, indent=1)
                )
                os.rename(tmp, entry)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        self.misses += 1
        return entry

    def arrays(
        self, kind: str, parts: Any, compute: Callable[[], Mapping[str, np.ndarray]]
    ) -> dict[str, np.ndarray]:
        """NumPy arrays by name, computed once per key (stored as ``.npz`` without pickle)."""

        def build(tmp: Path) -> None:
            arrays = {name: np.asarray(a) for name, a in compute().items()}
            np.savez(tmp / "arrays.npz", **arrays)

        entry = self.directory(kind, parts, build)
        with np.load(entry / "arrays.npz", allow_pickle=False) as data:
            return {name: data[name] for name in data.files}

    def frames(
        self, kind: str, parts: Any, compute: Callable[[], Mapping[str, pd.DataFrame]]
    ) -> dict[str, pd.DataFrame]:
        """DataFrames by name, computed once per key (stored as Parquet)."""

        def build(tmp: Path) -> None:
            frames = dict(compute())
            for name, frame in frames.items():
                frame.to_parquet(tmp / f"{name}.parquet", index=False)
            (tmp / "frames.json").write_text(json.dumps(list(frames)))

        entry = self.directory(kind, parts, build)
        names = json.loads((entry / "frames.json").read_text())
        return {name: pd.read_parquet(entry / f"{name}.parquet") for name in names}

    def json(self, kind: str, parts: Any, compute: Callable[[], Any]) -> Any:
        """A JSON value, computed once per key."""

        def build(tmp: Path) -> None:
            (tmp / "value.json").write_text(json.dumps(compute(), allow_nan=False))

        entry = self.directory(kind, parts, build)
        return json.loads((entry / "value.json").read_text())


def frame_bytes(frame: pd.DataFrame) -> bytes:
    """A DataFrame as Parquet bytes (for trial artifacts)."""
    buffer = io.BytesIO()
    frame.to_parquet(buffer, index=False)
    return buffer.getvalue()
