"""Tensor input checks shared by every policy; the plain argument checks are in :mod:`checks`."""

from __future__ import annotations

import math
import typing
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from checks import check_int, check_seed

__all__ = [
    "as_tensor_2d",
    "check_layer_sizes",
    "check_policy_arguments",
    "check_training_data",
    "literal_values",
    "preserved_modes",
    "seeded",
]


def as_tensor_2d(
    values: Tensor | np.ndarray,
    *,
    width: int,
    name: str,
    dtype: torch.dtype,
    allow_empty: bool = False,
) -> Tensor:
    """Convert `N x width` array-like to a tensor of ``dtype``, checking shape and finiteness.

    A 1-D input of length ``width`` is read as one row. NaN or inf in the values as given is
    reported as such, and a finite value that overflows in the cast (a float64 beyond float32's
    range) as exceeding the range.

    Raises:
        ValueError: wrong number of dimensions or columns, no rows, NaN/inf entries, or values
            that do not fit in ``dtype``.
    """
    if isinstance(values, Tensor):
        # Skipping the no-op detach and cast saves two dispatches (this runs every control step).
        source = values.detach() if values.requires_grad else values
    else:
        try:
            source = torch.as_tensor(np.asarray(values, dtype=np.float64))
        except (TypeError, ValueError) as err:
            raise ValueError(f"{name} must be numeric, got {type(values).__name__}") from err
    if source.dim() == 1 and source.shape[0] == width:
        source = source.unsqueeze(0)
    if source.dim() != 2:
        raise ValueError(f"{name} must be N x {width}, got shape {tuple(source.shape)}")
    if source.shape[1] != width:
        raise ValueError(
            f"{name} must have {width} columns, got {source.shape[1]} (shape {tuple(source.shape)})"
        )
    if source.shape[0] == 0 and not allow_empty:
        raise ValueError(f"{name} is empty (0 rows)")
    # This runs on every control step, so the common case costs one sum: a finite sum means
    # every entry is finite (NaN or inf anywhere makes the sum NaN or inf). A non-finite sum
    # (which finite values can also give, by overflowing) falls back to the exact elementwise
    # check, and only when that fails are the given values inspected, to tell NaN/inf apart from
    # values that overflow in the cast (a finite float64 beyond float32's range). The sum is the
    # cheaper of the two at a control step's 1 x 43; compare ``x.sum().item()`` with
    # ``torch.isfinite(x).all()`` as STMT in
    # python -m timeit -s "import torch; torch.set_num_threads(1); x = torch.randn(1, 43)" "STMT"
    tensor = source if source.dtype == dtype else source.to(dtype)
    if not math.isfinite(tensor.sum().item()) and not torch.isfinite(tensor).all():
        if not torch.isfinite(source).all():
            raise ValueError(f"{name} contain NaN or inf (first bad rows: {_bad_rows(source)})")
        limit = torch.finfo(dtype).max
        raise ValueError(
            f"{name}: values exceed the range of {str(dtype).removeprefix('torch.')} "
            f"(|value| > {limit:.4g}; first bad rows: {_bad_rows(tensor)})"
        )
    return tensor


def _bad_rows(tensor: Tensor) -> list[int]:
    """The first five rows of an `N x W` tensor with a non-finite entry."""
    return (~torch.isfinite(tensor)).any(1).nonzero().flatten()[:5].tolist()


def check_training_data(
    inputs: Tensor | np.ndarray,
    targets: Tensor | np.ndarray,
    *,
    input_dim: int,
    action_dim: int,
    dtype: torch.dtype,
) -> tuple[Tensor, Tensor]:
    """Validate a training set: `N x input_dim` inputs and `N x action_dim` targets, N >= 1."""
    x = as_tensor_2d(inputs, width=input_dim, name="inputs", dtype=dtype)
    y = as_tensor_2d(targets, width=action_dim, name="targets", dtype=dtype)
    if x.shape[0] != y.shape[0]:
        raise ValueError(f"inputs have {x.shape[0]} rows but targets have {y.shape[0]}")
    return x, y


def check_policy_arguments(
    owner: str,
    *,
    config: Any,
    config_class: type,
    input_dim: int,
    action_dim: int,
    dtype: torch.dtype,
) -> Any:
    """Check a policy constructor's arguments; returns ``config`` (``config_class()`` for ``None``).

    Raises:
        TypeError: ``config`` is not a ``config_class``.
        TypeError: a dim is not an int.
        ValueError: a dim is < 1, or ``dtype`` is not float32 / float64.
    """
    config = config_class() if config is None else config
    if not isinstance(config, config_class):
        expected = config_class.__name__
        article = "an" if expected[0] in "AEIOU" else "a"
        raise TypeError(
            f"{owner}: config must be {article} {expected}, got {type(config).__name__}"
        )
    check_int(owner, "input_dim", input_dim, minimum=1)
    check_int(owner, "action_dim", action_dim, minimum=1)
    if dtype not in (torch.float32, torch.float64):
        raise ValueError(f"{owner}: dtype must be torch.float32 or torch.float64, got {dtype}")
    return config


@contextmanager
def preserved_modes(module: nn.Module) -> Iterator[None]:
    """Restore every submodule's train/eval flag and the grad mode on exit."""
    flags = [(m, m.training) for m in module.modules()]
    grad = torch.is_grad_enabled()
    try:
        yield
    finally:
        for m, flag in flags:
            m.training = flag
        torch.set_grad_enabled(grad)


@contextmanager
def seeded(seed: int | None, owner: str = "seeded") -> Iterator[None]:
    """Run the block with torch's CPU RNG seeded by ``seed``, restoring the global state after.

    With ``seed=None`` the block draws from (and advances) the global RNG as usual; any other
    seed is checked by :func:`check_seed` (``owner`` names the caller in its message).
    """
    if seed is None:
        yield
        return
    seed = check_seed(seed, owner)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def check_layer_sizes(owner: str, name: str, value: Any) -> tuple[int, ...]:
    """``value`` must be a tuple of integers >= 1 (hidden-layer widths; may be empty).

    Raises:
        TypeError: not a tuple (a list would make the frozen config unhashable), or an entry
            is not an integer.
        ValueError: an entry is < 1.
    """
    if not isinstance(value, tuple):
        raise TypeError(
            f"{owner}: {name} must be a tuple of integers >= 1, got {value!r} "
            f"({type(value).__name__})"
        )
    return tuple(check_int(owner, f"{name}[{i}]", v, minimum=1) for i, v in enumerate(value))


def literal_values(cls: type, field: str) -> tuple[Any, ...]:
    """The allowed values of a ``Literal``-annotated dataclass field (for validation messages)."""
    hints = typing.get_type_hints(cls)
    return typing.get_args(hints[field])
