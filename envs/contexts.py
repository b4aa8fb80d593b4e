"""Task contexts: named, hashable sets of physical parameters with a stable id.

A :class:`Context` is pure data (domain name, parameter values, optional label). Each domain owns a
:class:`ContextFamily` that lists its contexts, builds held-out ones from parameters, validates
parameters, and measures how far a context is from a set of training contexts.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

__all__ = ["Context", "ContextFamily", "format_param", "param_value"]


def format_param(value: float) -> str:
    """Shortest round-trip text for a parameter value (``65.0 -> '65'``, ``0.1 -> '0.1'``)."""
    value = float(value)
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def param_value(owner: str, name: str, value: object) -> float:
    """A context parameter as a float; it must be a real number (``int``, ``float``, a NumPy
    scalar), not a bool or a string: ``float(True)`` would silently be 1.0, ``float("65")`` 65.

    Raises:
        ValueError: ``value`` is not a real number; the message names ``owner`` and ``name``.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(
            f"{owner}: {name} must be a number, got {value!r} ({type(value).__name__})"
        )
    try:
        return float(value)
    except OverflowError:
        raise ValueError(f"{owner}: {name} is too large for a float, got {value!r}") from None


@dataclass(frozen=True)
class Context:
    """A task context: the physical parameters that distinguish one task variant from another.

    Equality and hashing use ``domain`` and ``params`` only, so a context built from parameters
    equals the listed context with the same values, whatever its label.

    Attributes:
        domain: domain name, e.g. ``"SlidingBlock"``.
        params: sorted ``(name, value)`` pairs; only the parameters that differ from the domain's
            defaults need to be present, but a family always fills in its full set.
        label: optional human label (``"3"`` for the original code's context 3).
    """

    domain: str
    params: tuple[tuple[str, float], ...]
    label: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not self.domain:
            raise ValueError("Context: domain must be a non-empty string")
        names = [name for name, _ in self.params]
        if names != sorted(names) or len(set(names)) != len(names):
            raise ValueError(f"Context: params must be sorted unique (name, value) pairs: {names}")
        for name, value in self.params:
            if not isinstance(value, float) or not math.isfinite(value):
                raise ValueError(f"Context: parameter {name}={value!r} must be a finite float")

    @classmethod
    def from_mapping(
        cls, domain: str, params: Mapping[str, float], label: str | None = None
    ) -> Context:
        """Build a context from a ``{name: value}`` mapping of real numbers (converted to float;
        a bool or a string is a ``ValueError``, see :func:`param_value`)."""
        items = tuple(
            sorted(
                (str(k), param_value(f"Context {domain}", f"parameter {k}", v))
                for k, v in params.items()
            )
        )
        return cls(domain=domain, params=items, label=label)

    @property
    def id(self) -> str:
        """Stable identifier derived from the domain and the parameter values only.

        Example: ``"SlidingBlock[mass=65]"``. It does not depend on the label, on the order the
        parameters were given in, or on the process, so it is safe as a key in stored tables.
        """
        body = ",".join(f"{name}={format_param(value)}" for name, value in self.params)
        return f"{self.domain}[{body}]"

    def as_dict(self) -> dict[str, float]:
        """Parameters as a plain dict."""
        return dict(self.params)

    def __getitem__(self, name: str) -> float:
        for key, value in self.params:
            if key == name:
                return value
        raise KeyError(f"context {self.id} has no parameter {name!r}")

    def __str__(self) -> str:
        return self.id if self.label is None else f"{self.label}:{self.id}"


@runtime_checkable
class ContextFamily(Protocol):
    """A domain's set of contexts.

    Attributes:
        domain: the domain name every context of the family carries.
        parameter_names: the parameters a context of this domain may set.
    """

    domain: str
    parameter_names: tuple[str, ...]

    def contexts(self) -> Sequence[Context]:
        """The listed contexts, in their canonical order."""
        ...

    def make_context(self, label: str | None = None, **params: float) -> Context:
        """Build (and validate) any context from parameter values; unknown names raise."""
        ...

    def distance(self, context: Context, training: Iterable[Context]) -> float:
        """Distance of ``context`` from the nearest of ``training`` (0 if it is one of them).

        Each family documents its measure; it is what the studies record per context.
        """
        ...
