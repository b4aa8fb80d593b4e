"""Saving and loading fitted policies without pickle.

A saved policy is a directory with ``policy.json`` (kind, format version, the policy's JSON config)
and ``weights.safetensors`` (its state dict: parameters, buffers, normalisers, and whatever data a
non-parametric policy needs, such as a GP's training set). Each policy class registers itself under
a ``kind`` with :func:`register_policy_kind` and implements :class:`SavablePolicy`. The JSON
helpers :func:`config_to_dict` / :func:`config_from_dict` (a frozen config dataclass) and
:func:`dtype_to_name` / :func:`dtype_from_name` (a policy's floating-point dtype) are what every
policy's ``config_dict`` / ``from_config_dict`` use.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, Protocol, TypeVar, runtime_checkable

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import Tensor

__all__ = [
    "POLICY_KINDS",
    "SavablePolicy",
    "config_from_dict",
    "config_to_dict",
    "dtype_from_name",
    "dtype_to_name",
    "load_policy",
    "register_policy_kind",
    "save_policy",
]

_FORMAT_VERSION = 1
_CONFIG_FILE = "policy.json"
_WEIGHTS_FILE = "weights.safetensors"
_DTYPES = {"float32": torch.float32, "float64": torch.float64}


def config_to_dict(config: Any) -> dict[str, Any]:
    """The JSON form of a frozen config dataclass: its fields, tuples as lists."""
    out = dataclasses.asdict(config)
    for key, value in out.items():
        if isinstance(value, tuple):
            out[key] = list(value)
    return out


def config_from_dict(cls: type, values: dict[str, Any]) -> Any:
    """Rebuild a frozen config dataclass from its JSON form (lists back to tuples).

    Raises:
        ValueError: ``values`` is not a dict, or names a field ``cls`` does not have (the
            dataclass's own validation reports bad values).
    """
    if not isinstance(values, dict):
        raise ValueError(f"{cls.__name__}: expected a dict of fields, got {type(values).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown saved config fields {unknown}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def dtype_to_name(dtype: torch.dtype) -> str:
    """``"float32"`` or ``"float64"``: how a saved config records a policy's dtype."""
    return "float64" if dtype == torch.float64 else "float32"


def dtype_from_name(name: str) -> torch.dtype:
    """The dtype a saved config names (``ValueError`` for anything but float32 / float64)."""
    if not isinstance(name, str) or name not in _DTYPES:
        raise ValueError(
            f"unknown dtype {name!r} in a saved config (expected 'float32' or 'float64')"
        )
    return _DTYPES[name]


@runtime_checkable
class SavablePolicy(Protocol):
    """What a policy implements to be saved and loaded."""

    kind: ClassVar[str]

    def config_dict(self) -> dict[str, Any]:
        """JSON-serialisable config from which :meth:`from_config_dict` rebuilds the structure."""
        ...

    @classmethod
    def from_config_dict(cls, config: dict[str, Any]) -> SavablePolicy:
        """An unfitted policy with the structure (and tensor shapes) described by ``config``."""
        ...

    def state_dict(self) -> dict[str, Tensor]: ...

    def load_state_dict(self, state_dict: dict[str, Tensor], strict: bool = True) -> Any: ...


POLICY_KINDS: dict[str, type] = {}

T = TypeVar("T", bound=type)


def register_policy_kind(kind: str) -> Callable[[T], T]:
    """Class decorator registering a :class:`SavablePolicy` under ``kind``."""

    def decorate(cls: T) -> T:
        existing = POLICY_KINDS.get(kind)
        if existing is not None and existing.__qualname__ != cls.__qualname__:
            raise ValueError(f"policy kind {kind!r} is already registered to {existing}")
        cls.kind = kind
        POLICY_KINDS[kind] = cls
        return cls

    return decorate


def save_policy(policy: SavablePolicy, directory: str | os.PathLike) -> Path:
    """Save ``policy`` into ``directory`` (created or replaced atomically).

    The files are written into a temporary sibling directory that is renamed into place, so a
    crash never leaves a half-written policy behind.
    """
    if not isinstance(policy, SavablePolicy) or getattr(policy, "kind", None) not in POLICY_KINDS:
        raise TypeError(f"save_policy: {type(policy).__name__} is not a registered policy kind")
    directory = Path(directory)
    directory.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "format_version": _FORMAT_VERSION,
        "kind": policy.kind,
        "torch_version": torch.__version__,
        "config": policy.config_dict(),
    }
    # safetensors needs contiguous tensors that share no storage.
    state = {k: v.detach().contiguous().clone() for k, v in policy.state_dict().items()}
    tmp = Path(tempfile.mkdtemp(dir=directory.parent, prefix=f".{directory.name}."))
    try:
        (tmp / _CONFIG_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True))
        save_file(state, str(tmp / _WEIGHTS_FILE))
        if directory.exists():
            old = directory.with_name(f".{directory.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(directory, old)
            os.replace(tmp, directory)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, directory)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return directory


def load_policy(directory: str | os.PathLike) -> SavablePolicy:
    """Load a policy saved by :func:`save_policy`; nothing is unpickled.

    Raises:
        ValueError: ``directory`` is not a saved policy, or a file in it is damaged: the JSON is
            invalid, not an object, of another format version, of an unknown kind or without a
            valid ``"config"``; the weights are not a readable safetensors file, or their names,
            shapes or dtypes do not match the policy the config describes. The message names
            the file and what is wrong.
    """
    directory = Path(directory)
    config_path, weights_path = directory / _CONFIG_FILE, directory / _WEIGHTS_FILE
    if not config_path.is_file() or not weights_path.is_file():
        raise ValueError(
            f"load_policy: {directory} is not a saved policy (needs {_CONFIG_FILE} and "
            f"{_WEIGHTS_FILE})"
        )
    try:
        meta = json.loads(config_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"load_policy: {config_path} is not valid JSON ({err})") from err
    if not isinstance(meta, dict):
        raise ValueError(
            f"load_policy: {config_path} must hold a JSON object, got {type(meta).__name__}"
        )
    if meta.get("format_version") != _FORMAT_VERSION:
        raise ValueError(
            f"load_policy: unsupported format version {meta.get('format_version')!r} in "
            f"{config_path}"
        )
    kind = meta.get("kind")
    if not isinstance(kind, str) or kind not in POLICY_KINDS:
        known = ", ".join(sorted(POLICY_KINDS)) or "none registered"
        raise ValueError(
            f"load_policy: unknown policy kind {kind!r} in {config_path} (known: {known})"
        )
    if "config" not in meta:
        raise ValueError(f"load_policy: {config_path} has no 'config' entry")
    try:
        policy = POLICY_KINDS[kind].from_config_dict(meta["config"])
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as err:
        raise ValueError(
            f"load_policy: invalid {kind!r} config in {config_path} ({type(err).__name__}: {err})"
        ) from err
    try:
        state = load_file(str(weights_path))
    except (SafetensorError, OSError) as err:
        raise ValueError(
            f"load_policy: {weights_path} is not a readable safetensors file ({err})"
        ) from err
    expected = policy.state_dict()
    for name, tensor in state.items():
        if name in expected and tensor.dtype != expected[name].dtype:
            raise ValueError(
                f"load_policy: {weights_path} stores {name} as {tensor.dtype}, but the "
                f"{kind!r} policy its config describes holds {expected[name].dtype}"
            )
    try:
        policy.load_state_dict(state, strict=True)
    except (RuntimeError, KeyError, ValueError) as err:
        raise ValueError(
            f"load_policy: {weights_path} does not match the {kind!r} policy its config "
            f"describes ({err})"
        ) from err
    return policy
