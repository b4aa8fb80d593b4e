"""Input checks shared by every policy: clear ``ValueError`` messages for user mistakes."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

__all__ = [
    "as_tensor_2d",
    "check_num_samples",
    "check_policy_arguments",
    "check_training_data",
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

    A 1-D input of length ``width`` is read as one row.

    Raises:
        ValueError: wrong number of dimensions or columns, no rows, or NaN/inf entries.
    """
    if isinstance(values, Tensor):
        tensor = values.detach().to(dtype)
    else:
        try:
            tensor = torch.as_tensor(np.asarray(values, dtype=np.float64), dtype=dtype)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{name} must be numeric, got {type(values).__name__}") from err
    if tensor.dim() == 1 and tensor.shape[0] == width:
        tensor = tensor.unsqueeze(0)
    if tensor.dim() != 2:
        raise ValueError(f"{name} must be N x {width}, got shape {tuple(tensor.shape)}")
    if tensor.shape[1] != width:
        raise ValueError(
            f"{name} must have {width} columns, got {tensor.shape[1]} (shape {tuple(tensor.shape)})"
        )
    if tensor.shape[0] == 0 and not allow_empty:
        raise ValueError(f"{name} is empty (0 rows)")
    if not torch.isfinite(tensor).all():
        bad = (~torch.isfinite(tensor)).any(1).nonzero().flatten()[:5].tolist()
        raise ValueError(f"{name} contain NaN or inf (first bad rows: {bad})")
    return tensor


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
        ValueError: a dim is not an int >= 1, or ``dtype`` is not float32 / float64.
    """
    config = config_class() if config is None else config
    if not isinstance(config, config_class):
        expected = config_class.__name__
        article = "an" if expected[0] in "AEIOU" else "a"
        raise TypeError(
            f"{owner}: config must be {article} {expected}, got {type(config).__name__}"
        )
    for name, value in (("input_dim", input_dim), ("action_dim", action_dim)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{owner}: {name} must be an integer >= 1, got {value!r}")
    if dtype not in (torch.float32, torch.float64):
        raise ValueError(f"{owner}: dtype must be torch.float32 or torch.float64, got {dtype}")
    return config


def check_num_samples(num_samples: int) -> int:
    """``num_samples`` must be an int >= 1."""
    if isinstance(num_samples, bool) or not isinstance(num_samples, int) or num_samples < 1:
        raise ValueError(f"num_samples must be an integer >= 1, got {num_samples!r}")
    return num_samples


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
def seeded(seed: int | None) -> Iterator[None]:
    """Run the block with torch's CPU RNG seeded by ``seed``, restoring the global state after.

    With ``seed=None`` the block draws from (and advances) the global RNG as usual.
    """
    if seed is None:
        yield
        return
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield
