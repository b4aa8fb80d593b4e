"""Study configs: frozen dataclasses, resolved from a profile, a TOML file and ``--set`` overrides.

Layering (later wins): the config class's defaults, the named profile, the TOML file
(``--config FILE.toml``), then every ``--set key=value`` (dotted keys into nested configs, values
in TOML syntax: ``--set train.contexts=[65]``, ``--set name=SlidingBlock``). The merged mapping is
validated by pydantic in strict JSON mode, so that a bool is not an int, a string is not a number,
NaN and inf are not numbers, and an unknown key is an error; value rules (a count >= 1, a seed in
range) live in each config's ``__post_init__`` with the shared :mod:`checks`. Every failure is a
:class:`ConfigError` whose message is one line naming the field and what is allowed.

Each field carries a docstring (the string literal under it, CleanRL style); :func:`field_docs`
reads them for ``python -m studies describe`` and a test requires one on every field.
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import inspect
import json
import re
import textwrap
import tomllib
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from pydantic import ConfigDict, TypeAdapter, ValidationError

__all__ = [
    "ConfigError",
    "config_hash",
    "config_to_dict",
    "field_docs",
    "get_dotted",
    "load_toml",
    "parse_set",
    "resolve_config",
    "study_config",
]

T = TypeVar("T")

_STRICT = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)
_BARE_STRING = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-:/+]*$")
_DOTTED_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


class ConfigError(ValueError):
    """A config could not be resolved; the message is one line naming the field."""


def study_config(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen, keyword-only dataclass validated strictly (see the module doc).

    Apply it to a study's config class and to every nested config class.
    """
    cls.__pydantic_config__ = _STRICT  # type: ignore[attr-defined]
    return dataclasses.dataclass(frozen=True, kw_only=True)(cls)


def load_toml(path: Path | str) -> dict[str, Any]:
    """A TOML file as a dict (``ConfigError`` if it is missing or malformed)."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path} is a directory") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"config file {path} cannot be read: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config file {path} is not valid TOML: {err}") from None


def parse_set(text: str) -> tuple[str, Any]:
    """``"a.b=VALUE"`` as ``("a.b", value)``, the value read as TOML.

    A value that is not TOML but looks like a bare word (``SlidingBlock``, ``exact-gp``) is taken
    as a string; anything else that does not parse (``[1,``) is an error.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not _DOTTED_KEY.match(key):
        raise ConfigError(
            f"--set {text!r}: expected KEY=VALUE with a dotted KEY (train.contexts=[65])"
        )
    raw = raw.strip()
    if not raw:
        raise ConfigError(f"--set {text!r}: the value is empty")
    try:
        return key, tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError:
        if _BARE_STRING.match(raw):
            return key, raw
        raise ConfigError(f"--set {text!r}: {raw!r} is not a TOML value") from None


def _set_dotted(target: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node = target
    for part in parts[:-1]:
        child = node.get(part)
        if not isinstance(child, dict):
            child = {}
            node[part] = child
        node = child
    node[parts[-1]] = value


def _merge(base: dict[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = dict(value) if isinstance(value, Mapping) else value
    return merged


def _field_names(cls: type, path: Sequence[str | int]) -> list[str] | None:
    """The field names of the (nested) config class at ``path``, if it is one."""
    for part in path:
        if not dataclasses.is_dataclass(cls) or not isinstance(part, str):
            return None
        hints = typing.get_type_hints(cls)
        if part not in hints:
            return None
        cls = hints[part]
    if not dataclasses.is_dataclass(cls):
        return None
    return [f.name for f in dataclasses.fields(cls)]


def _describe_error(cls: type, error: ValidationError) -> str:
    first = error.errors()[0]
    loc = [p for p in first["loc"] if p != "__root__"]
    where = ".".join(str(p) for p in loc) or "config"
    if first["type"] in ("unexpected_keyword_argument", "extra_forbidden"):
        allowed = _field_names(cls, loc[:-1]) or []
        return f"unknown field {where!r}; allowed fields here: {', '.join(allowed)}"
    message = first["msg"].removeprefix("Value error, ")
    if "input" in first and first["type"] != "value_error":
        return f"field {where!r}: {message}, got {first['input']!r}"
    return f"field {where!r}: {message}" if loc else message


def resolve_config(
    cls: type[T],
    *,
    profile: Mapping[str, Any] | None = None,
    file_values: Mapping[str, Any] | None = None,
    sets: Sequence[tuple[str, Any]] = (),
) -> T:
    """Layer ``profile``, ``file_values`` and ``sets`` over ``cls``'s defaults and validate.

    Raises:
        ConfigError: an unknown key, a wrong type or an impossible value (one line).
    """
    merged: dict[str, Any] = {}
    for layer in (profile or {}, file_values or {}):
        merged = _merge(merged, layer)
    for key, value in sets:
        _set_dotted(merged, key, value)
    try:
        payload = json.dumps(merged, allow_nan=True)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"config values must be TOML/JSON values: {err}") from None
    try:
        return TypeAdapter(cls).validate_json(payload, strict=True)
    except ValidationError as err:
        raise ConfigError(_describe_error(cls, err)) from None
    except (TypeError, ValueError) as err:
        raise ConfigError(str(err).splitlines()[0]) from None


def config_to_dict(config: Any) -> dict[str, Any]:
    """A resolved config as a JSON-able dict (tuples as lists); validates back to ``config``."""
    return TypeAdapter(type(config)).dump_python(config, mode="json")


def config_hash(values: Mapping[str, Any], *, length: int = 10) -> str:
    """A short, stable hash of a JSON-able mapping (sorted keys)."""
    text = json.dumps(values, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:length]


def get_dotted(values: Mapping[str, Any], key: str) -> Any:
    """``values["a"]["b"]`` for ``key="a.b"`` (``KeyError`` if absent)."""
    node: Any = values
    for part in key.split("."):
        node = node[part]
    return node


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of a dataclass, ``{name: text}`` (``""`` if none)."""
    names = [f.name for f in dataclasses.fields(cls)]
    docs = dict.fromkeys(names, "")
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return docs
    body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
    for node, after in zip(body, [*body[1:], None], strict=True):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = inspect.cleandoc(after.value.value)
    return docs
