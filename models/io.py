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
import math
import os
import shutil
import tempfile
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal, Protocol, TypeVar, Union, runtime_checkable

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import Tensor
from torch.overrides import TorchFunctionMode

__all__ = [
    "POLICY_KINDS",
    "PolicyLoadError",
    "SavablePolicy",
    "config_from_dict",
    "config_to_dict",
    "dtype_from_name",
    "dtype_to_name",
    "load_policy",
    "register_policy_kind",
    "save_policy",
]

# 2: every family saves one layout (models.policy.Policy.config_dict: the config under "model",
# the fit record, which is the fitted flag, and the sizes its tensors need). Format 1 kept the
# Pyro MLP policies' config under "config" and their fitted flag in the weights.
_FORMAT_VERSION = 2
_CONFIG_FILE = "policy.json"
_WEIGHTS_FILE = "weights.safetensors"
_DTYPES = {"float32": torch.float32, "float64": torch.float64}
_META_KEYS = {"format_version", "kind", "torch_version", "config"}
# A policy's JSON holds its structure and fit record, never its data (that is in the weights):
# a larger file is not one that save_policy wrote.
_MAX_CONFIG_BYTES = 16 * 2**20
# safetensors' own limit on the header of a file it reads.
_MAX_HEADER_BYTES = 100_000_000
# The safetensors dtype names of the torch dtypes and their item sizes.
_SAFETENSORS_DTYPES = {
    "F64": (torch.float64, 8),
    "F32": (torch.float32, 4),
    "F16": (torch.float16, 2),
    "BF16": (torch.bfloat16, 2),
    "I64": (torch.int64, 8),
    "I32": (torch.int32, 4),
    "I16": (torch.int16, 2),
    "I8": (torch.int8, 1),
    "U8": (torch.uint8, 1),
    "BOOL": (torch.bool, 1),
}


class PolicyLoadError(ValueError):
    """A saved policy that :func:`load_policy` cannot load: missing, damaged, or describing
    another policy than its weights hold.

    The message reads ``"load_policy: <what is wrong, naming the file>"``; it subclasses
    ``ValueError``, so code that catches ``ValueError`` keeps working.

    Attributes:
        path: the directory or file at fault.
    """

    def __init__(self, path: str | os.PathLike, message: str) -> None:
        self.path, self._message = Path(path), message
        super().__init__(f"load_policy: {message}")

    def __reduce__(self) -> tuple[type, tuple[Path, str]]:
        # Rebuilt from its parts when it crosses a process boundary (a worker's error).
        return type(self), (self.path, self._message)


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
    hints = typing.get_type_hints(cls)
    for name, value in values.items():
        if not _matches_json_type(value, hints[name]):
            raise TypeError(
                f"{cls.__name__}: saved config field {name!r} must be "
                f"{_type_text(hints[name])}, got {value!r} ({type(value).__name__})"
            )
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def _matches_json_type(value: Any, hint: Any) -> bool:
    """Whether a JSON value fits a config field's annotation (lists stand for tuples; an int
    is a float, a bool is neither). Annotations this does not know pass: the config's own
    validation judges those."""
    if hint is Any:
        return True
    if hint is None or hint is type(None):
        return value is None
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is Literal:
        return any(type(value) is type(a) and value == a for a in args)
    if origin is Union or origin is types.UnionType:
        return any(_matches_json_type(value, a) for a in args)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_matches_json_type(v, args[0]) for v in value)
        return len(args) == len(value) and all(map(_matches_json_type, value, args))
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    return True


def _type_text(hint: Any) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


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

    Before any tensor is built the JSON is checked (size, keys, format version, kind) and the
    weights file's header is read and checked against the file's size. The policy is then
    built from its config under an allocation budget set by what that header holds, so a small
    JSON asking for a huge network is refused before the memory is taken. Its config must read
    back as the saved one (no unknown keys, no value converted on the way in), and its state
    dict's names, shapes and dtypes must be the header's before any weight is read.

    Raises:
        PolicyLoadError: ``directory`` is not a saved policy, or a file in it is damaged: the
            JSON is invalid, too large, not an object, of another format version, of an
            unknown kind, with unknown keys, or without a valid ``"config"`` (missing fields,
            wrong types or values, a policy larger than its weights); the weights are not a
            readable safetensors file, or their names, shapes or dtypes do not match the policy
            the config describes. The message names the file and what is wrong.
    """
    directory = Path(directory)
    config_path, weights_path = directory / _CONFIG_FILE, directory / _WEIGHTS_FILE
    if not config_path.is_file() or not weights_path.is_file():
        raise PolicyLoadError(
            directory,
            f"{directory} is not a saved policy (needs {_CONFIG_FILE} and {_WEIGHTS_FILE})",
        )
    meta = _read_policy_json(config_path)
    kind = meta["kind"]
    header = _read_safetensors_header(weights_path)
    # What building a policy allocates is its state (saved, so in the header) plus a few
    # temporaries of the same sizes; the floor leaves room for scalars and tiny policies. To
    # see a kind's ratio, count the tensor factory calls under a TorchFunctionMode while
    # from_config_dict runs.
    budget = _AllocationBudget(
        max_elements=4 * sum(math.prod(shape) for _, shape in header.values()) + 2**16,
        max_calls=8 * len(header) + 1024,
    )
    try:
        with budget:
            policy = POLICY_KINDS[kind].from_config_dict(meta["config"])
    except Exception as err:
        if budget.exceeded:  # whatever the constructor made of the refusal
            raise PolicyLoadError(
                config_path,
                f"{config_path} describes a {kind!r} policy larger than {weights_path} holds "
                f"({budget.exceeded})",
            ) from None
        if not isinstance(err, KeyError | TypeError | ValueError | AttributeError | IndexError):
            raise
        raise PolicyLoadError(
            config_path,
            f"invalid {kind!r} config in {config_path} ({type(err).__name__}: {err})",
        ) from err
    difference = _config_difference(meta["config"], _json_round_trip(policy.config_dict()))
    if difference:
        raise PolicyLoadError(
            config_path,
            f"invalid {kind!r} config in {config_path}: {difference}",
        )
    _check_header_matches(weights_path, kind, header, policy.state_dict())
    try:
        state = load_file(str(weights_path))
    except (SafetensorError, OSError) as err:
        raise PolicyLoadError(
            weights_path, f"{weights_path} is not a readable safetensors file ({err})"
        ) from err
    try:
        policy.load_state_dict(state, strict=True)
    except (RuntimeError, KeyError, ValueError) as err:
        raise PolicyLoadError(
            weights_path,
            f"{weights_path} does not match the {kind!r} policy its config describes ({err})",
        ) from err
    return policy


def _read_policy_json(config_path: Path) -> dict[str, Any]:
    """``policy.json``: a JSON object of bounded size with exactly the keys save_policy writes,
    of this format version and a registered kind."""
    size = config_path.stat().st_size
    if size > _MAX_CONFIG_BYTES:
        raise PolicyLoadError(
            config_path,
            f"{config_path} is {size} bytes, more than a policy config can be "
            f"({_MAX_CONFIG_BYTES})",
        )
    try:
        meta = json.loads(config_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as err:
        raise PolicyLoadError(config_path, f"{config_path} is not valid JSON ({err})") from err
    if not isinstance(meta, dict):
        raise PolicyLoadError(
            config_path, f"{config_path} must hold a JSON object, got {type(meta).__name__}"
        )
    if meta.get("format_version") != _FORMAT_VERSION or isinstance(
        meta.get("format_version"), bool
    ):
        raise PolicyLoadError(
            config_path,
            f"unsupported format version {meta.get('format_version')!r} in {config_path} "
            f"(this version reads format version {_FORMAT_VERSION}: fit the policy again and "
            "save it)",
        )
    kind = meta.get("kind")
    if not isinstance(kind, str) or kind not in POLICY_KINDS:
        known = ", ".join(sorted(POLICY_KINDS)) or "none registered"
        raise PolicyLoadError(
            config_path, f"unknown policy kind {kind!r} in {config_path} (known: {known})"
        )
    if "config" not in meta:
        raise PolicyLoadError(config_path, f"{config_path} has no 'config' entry")
    unknown = sorted(set(meta) - _META_KEYS)
    if unknown:
        raise PolicyLoadError(config_path, f"{config_path} has unknown keys {unknown}")
    return meta


def _read_safetensors_header(weights_path: Path) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Each tensor's safetensors dtype name and shape, from the header alone.

    The header must be what safetensors writes: a little-endian 8-byte length, a JSON object of
    tensors (``dtype``, ``shape``, ``data_offsets``) whose byte ranges tile the rest of the
    file exactly, so the shapes are bounded by the file's size.
    """

    def refuse(problem: str) -> PolicyLoadError:
        return PolicyLoadError(
            weights_path, f"{weights_path} is not a readable safetensors file ({problem})"
        )

    size = weights_path.stat().st_size
    with open(weights_path, "rb") as fh:
        prefix = fh.read(8)
        if len(prefix) < 8:
            raise refuse(f"{size} bytes, shorter than the 8-byte header length")
        length = int.from_bytes(prefix, "little")
        if length > min(size - 8, _MAX_HEADER_BYTES):
            raise refuse(f"a header of {length} bytes declared in a file of {size}")
        raw = fh.read(length)
    try:
        header = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise refuse(f"the header is not valid JSON: {err}") from err
    if not isinstance(header, dict):
        raise refuse("the header is not a JSON object")
    header.pop("__metadata__", None)
    tensors: dict[str, tuple[str, tuple[int, ...]]] = {}
    ranges = []
    for name, entry in header.items():
        if not isinstance(entry, dict) or set(entry) != {"dtype", "shape", "data_offsets"}:
            raise refuse(f"the header entry of {name!r} is not a tensor description")
        dtype, shape, offsets = entry["dtype"], entry["shape"], entry["data_offsets"]
        if dtype not in _SAFETENSORS_DTYPES:
            raise refuse(f"{name!r} has the unknown dtype {dtype!r}")
        if not (isinstance(shape, list) and all(_is_count(v) for v in shape)):
            raise refuse(f"{name!r} has the invalid shape {shape!r}")
        if not (isinstance(offsets, list) and len(offsets) == 2 and all(map(_is_count, offsets))):
            raise refuse(f"{name!r} has the invalid data offsets {offsets!r}")
        if offsets[1] - offsets[0] != math.prod(shape) * _SAFETENSORS_DTYPES[dtype][1]:
            raise refuse(f"{name!r} of shape {shape} and dtype {dtype} spans {offsets}")
        tensors[name] = (dtype, tuple(shape))
        ranges.append(offsets)
    position = 0
    for start, end in sorted(ranges):
        if start != position:
            raise refuse("the tensors' byte ranges overlap or leave gaps")
        position = end
    if position != size - 8 - length:
        raise refuse(
            f"the tensors hold {position} bytes, the file {size - 8 - length} after the header"
        )
    return tensors


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _check_header_matches(
    weights_path: Path,
    kind: str,
    header: Mapping[str, tuple[str, tuple[int, ...]]],
    expected: Mapping[str, Tensor],
) -> None:
    """The weights file holds exactly the policy's state: same names, shapes and dtypes."""
    missing, unexpected = sorted(set(expected) - set(header)), sorted(set(header) - set(expected))
    if missing or unexpected:
        raise PolicyLoadError(
            weights_path,
            f"{weights_path} does not match the {kind!r} policy its config describes (Missing "
            f"keys {missing}; unexpected keys {unexpected})",
        )
    for name, tensor in expected.items():
        dtype, shape = header[name]
        stored = _SAFETENSORS_DTYPES[dtype][0]
        if stored != tensor.dtype:
            raise PolicyLoadError(
                weights_path,
                f"{weights_path} stores {name} as {stored}, but the {kind!r} policy its config "
                f"describes holds {tensor.dtype}",
            )
        if shape != tuple(tensor.shape):
            raise PolicyLoadError(
                weights_path,
                f"{weights_path} does not match the {kind!r} policy its config describes (size "
                f"mismatch for {name}: the file holds {list(shape)}, the policy "
                f"{list(tensor.shape)})",
            )


def _json_round_trip(value: Any) -> Any:
    return json.loads(json.dumps(value))


def _config_difference(saved: Any, rebuilt: Any, where: str = "config") -> str | None:
    """The first place where a saved config differs from the one its policy reports, or None.

    Keys the rebuilt config has and the saved one lacks are fields left at their defaults (a
    file written before the field existed); every other difference is refused, compared as
    JSON text so that ``1`` and ``true`` or ``6`` and ``6.0`` differ.
    """
    if isinstance(saved, dict) and isinstance(rebuilt, dict):
        unknown = sorted(set(saved) - set(rebuilt))
        if unknown:
            return f"unknown keys {unknown} in {where}"
        for key in saved:
            found = _config_difference(saved[key], rebuilt[key], f"{where}[{key!r}]")
            if found:
                return found
        return None
    if isinstance(saved, list) and isinstance(rebuilt, list) and len(saved) == len(rebuilt):
        for i, (a, b) in enumerate(zip(saved, rebuilt, strict=True)):
            found = _config_difference(a, b, f"{where}[{i}]")
            if found:
                return found
        return None
    if json.dumps(saved) != json.dumps(rebuilt):
        return (
            f"{where} is {saved!r} ({type(saved).__name__}), the policy built from it has "
            f"{rebuilt!r}"
        )
    return None


class _BudgetExceededError(Exception):
    """Raised inside a policy's constructor when :class:`_AllocationBudget` runs out (not a
    ValueError, so that no constructor's own ``except ValueError`` can take it for a bad
    value)."""


class _AllocationBudget(TorchFunctionMode):
    """Refuses tensor factory calls (``torch.empty``, ``zeros``, ``Tensor.new_full``, ...)
    once they would create more than ``max_elements`` elements or ``max_calls`` tensors in
    all; the size is read from the arguments, so the refused tensor is never allocated."""

    def __init__(self, *, max_elements: int, max_calls: int) -> None:
        super().__init__()
        self.max_elements, self.max_calls = max_elements, max_calls
        self.elements = self.calls = 0
        self.exceeded: str | None = None

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        numel = _requested_numel(func, args, kwargs)
        if numel is not None:
            self.elements += numel
            self.calls += 1
            if self.elements > self.max_elements or self.calls > self.max_calls:
                self.exceeded = (
                    f"building it asks for {self.elements:,} elements in {self.calls:,} tensors "
                    f"so far; the budget is {self.max_elements:,} in {self.max_calls:,}"
                )
                raise _BudgetExceededError(self.exceeded)
        result = func(*args, **kwargs)
        if func in _DATA_FACTORIES and isinstance(result, Tensor):
            # Their size is their data's, already in memory; counted so that a loop of them
            # still runs out of budget.
            self.elements += result.numel()
            self.calls += 1
        return result


_SIZE_FACTORIES = {
    torch.empty: 0,
    torch.zeros: 0,
    torch.ones: 0,
    torch.rand: 0,
    torch.randn: 0,
    torch.full: None,
    torch.empty_strided: None,
    Tensor.new_empty: 1,
    Tensor.new_zeros: 1,
    Tensor.new_ones: 1,
    Tensor.new_full: None,
}
_DATA_FACTORIES = {torch.tensor, torch.as_tensor, Tensor.new_tensor}


def _requested_numel(func: Any, args: tuple, kwargs: dict[str, Any]) -> int | None:
    """How many elements a factory call asks for, from its arguments (None: not a factory)."""
    if func is torch.eye:
        n = args[0] if args else kwargs.get("n", 0)
        m = args[1] if len(args) > 1 and isinstance(args[1], int) else kwargs.get("m", n)
        return int(n) * int(m)
    if func not in _SIZE_FACTORIES:
        return None
    if "size" in kwargs:
        size = kwargs["size"]
    elif func in (torch.full, torch.empty_strided):
        size = args[0]
    elif func is Tensor.new_full:
        size = args[1]
    else:  # a size tuple, or the sizes as separate ints, after ``self`` for Tensor methods
        rest = args[_SIZE_FACTORIES[func] :]
        size = rest[0] if len(rest) == 1 and not isinstance(rest[0], int) else rest
    return math.prod(max(int(v), 0) for v in size)
