"""Argument checks shared by every layer (the one module every package may import).

One rule everywhere: a wrong **type** is a ``TypeError``, a wrong **value** a ``ValueError``; both
name the owner and the field. Nothing is converted silently: a bool is not an int (``True`` would
run as 1), a string is not a number (``"5"``), a float is not an int (``1.5`` would truncate), and
NaN or inf is not a finite number.

This module depends on the standard library only, so that ``envs`` and ``models`` (which never
import each other) can both use it. NumPy integers and floats are accepted where a Python int or
float is (they register with :mod:`numbers`); NumPy bools are refused like Python bools (they do
not register as numbers).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from typing import Any

__all__ = [
    "MAX_SEED",
    "check_bool",
    "check_choice",
    "check_int",
    "check_num_samples",
    "check_number",
    "check_positive",
    "check_seed",
]

MAX_SEED = 2**63 - 1
"""The largest seed accepted: torch seeds are 64-bit, and a fit derives ``seed + 1`` from one."""


def _type_name(value: Any) -> str:
    return type(value).__name__


def _is_bool(value: Any) -> bool:
    # NumPy bools do not register with ``numbers``, but a ``bool_`` is still a bool to a user.
    kind = type(value)
    return isinstance(value, bool) or (
        kind.__module__ == "numpy" and kind.__name__ in ("bool", "bool_")
    )


def check_bool(owner: str, name: str, value: Any) -> bool:
    """``value`` must be a bool (``0``/``1`` and strings are refused).

    Raises:
        TypeError: ``value`` is not a bool.
    """
    if not _is_bool(value):
        raise TypeError(
            f"{owner}: {name} must be True or False, got {value!r} ({_type_name(value)})"
        )
    return bool(value)


def check_int(
    owner: str,
    name: str,
    value: Any,
    *,
    minimum: int | None = None,
    maximum: int | None = None,
) -> int:
    """``value`` must be an integer (Python or NumPy, not a bool) in ``[minimum, maximum]``.

    Returns:
        ``value`` as a Python ``int``.

    Raises:
        TypeError: not an integer (a float, a bool, a string, ``None``, ...).
        ValueError: outside the bounds.
    """
    bounds = _bounds_text(minimum, maximum)
    if _is_bool(value) or not isinstance(value, numbers.Integral):
        raise TypeError(
            f"{owner}: {name} must be an integer{bounds}, got {value!r} ({_type_name(value)})"
        )
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        raise ValueError(f"{owner}: {name} must be an integer{bounds}, got {value!r}")
    return int(value)


def check_number(
    owner: str,
    name: str,
    value: Any,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    positive: bool = False,
    finite: bool = True,
) -> float:
    """``value`` must be a real number (Python or NumPy, not a bool or a string).

    Args:
        owner: who takes the value, named in the message.
        name: the field, named in the message.
        value: the value to check.
        minimum: smallest allowed value (inclusive), if any.
        maximum: largest allowed value (inclusive), if any.
        positive: refuse zero and negative values.
        finite: refuse NaN and +-inf (the default; NaN would pass every comparison unnoticed).

    Returns:
        ``value`` as a Python ``float``.

    Raises:
        TypeError: not a real number.
        ValueError: NaN or inf (with ``finite``), not positive (with ``positive``), out of bounds.
    """
    if _is_bool(value) or not isinstance(value, numbers.Real):
        raise TypeError(f"{owner}: {name} must be a number, got {value!r} ({_type_name(value)})")
    try:
        number = float(value)
    except OverflowError:
        raise ValueError(f"{owner}: {name} is too large for a float, got {value!r}") from None
    if math.isnan(number) or (finite and math.isinf(number)):
        raise ValueError(f"{owner}: {name} must be a finite number, got {value!r}")
    if positive and not number > 0:
        raise ValueError(f"{owner}: {name} must be a positive number, got {value!r}")
    if (minimum is not None and number < minimum) or (maximum is not None and number > maximum):
        raise ValueError(
            f"{owner}: {name} must be a number{_bounds_text(minimum, maximum)}, got {value!r}"
        )
    return number


def check_positive(owner: str, name: str, value: Any) -> float:
    """``value`` must be a finite real number > 0 (see :func:`check_number`)."""
    return check_number(owner, name, value, positive=True)


def check_choice(owner: str, name: str, value: Any, choices: Iterable[Any]) -> Any:
    """``value`` must be one of ``choices`` (a ``ValueError`` lists them).

    Raises:
        TypeError: ``value`` is not of the choices' type (a number where names are expected).
        ValueError: ``value`` is not one of them.
    """
    choices = tuple(choices)
    types = {type(c) for c in choices}
    if choices and not isinstance(value, tuple(types)):
        raise TypeError(
            f"{owner}: {name} must be one of {_choices_text(choices)}, got {value!r} "
            f"({_type_name(value)})"
        )
    if value not in choices:
        raise ValueError(f"{owner}: {name} must be one of {_choices_text(choices)}, got {value!r}")
    return value


def check_seed(seed: Any, owner: str) -> int:
    """``seed`` must be an integer in ``[0, MAX_SEED]`` (a Python or NumPy integer, not a bool).

    Nothing is converted silently: ``int(1.5)`` or ``int(True)`` would run seed 1, and a negative
    seed would only fail later, inside NumPy or torch.

    Returns:
        ``seed`` as a Python ``int``.

    Raises:
        TypeError: ``seed`` is not an integer (a float, a bool, a string, ``None``, ...).
        ValueError: ``seed`` is negative or above ``MAX_SEED``.
    """
    if _is_bool(seed) or not isinstance(seed, numbers.Integral):
        raise TypeError(
            f"{owner}: seed must be a non-negative integer, got {seed!r} ({_type_name(seed)})"
        )
    if seed < 0 or seed > MAX_SEED:
        raise ValueError(f"{owner}: seed must be an integer in [0, 2**63 - 1], got {seed!r}")
    return int(seed)


def check_num_samples(num_samples: Any, owner: str = "predict") -> int:
    """``num_samples`` must be an integer >= 1 (see :func:`check_int`)."""
    return check_int(owner, "num_samples", num_samples, minimum=1)


def _bounds_text(minimum: float | None, maximum: float | None) -> str:
    if minimum is not None and maximum is not None:
        return f" in [{minimum}, {maximum}]"
    if minimum is not None:
        return f" >= {minimum}"
    if maximum is not None:
        return f" <= {maximum}"
    return ""


def _choices_text(choices: tuple[Any, ...]) -> str:
    return ", ".join(repr(c) for c in choices)
