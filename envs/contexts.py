"""Task contexts: named, hashable sets of physical parameters with a stable id, and how to name one.

A :class:`Context` is pure data (domain name, parameter values, optional label). Each domain owns a
context family (a subclass of :class:`ListedContextFamily`) that lists its contexts, builds
held-out ones from parameters inside documented physical bounds, and measures how far a context is
from a set of training contexts.

One way to name a context, everywhere (:func:`resolve_context`; every family, env, domain, batched
env and expert factory takes its ``context`` argument through it):

* a :class:`Context` of the family's domain with the family's full parameter set;
* an ``int`` (Python or NumPy, not a bool): an index into ``family.contexts()``;
* a ``str``: a listed context's label, as :meth:`ListedContextFamily.label_of` writes it;
* a mapping ``{name: value}`` of parameters (the family's defaults fill in the rest);
* ``None``: the family's default context.

Anything else is a ``TypeError``; an unknown label, an index out of range, an unknown parameter, a
value outside the bounds or a context of another domain is a ``ValueError`` naming what is allowed.
Note that an int is never a parameter value: for the sliding block ``context=65`` is the listed
context at index 65 (mass 66), ``context="65"`` the one labelled "65" (mass 65).
"""

from __future__ import annotations

import abc
import math
import numbers
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

from checks import check_int, check_number

__all__ = [
    "CONTEXT_FORMS",
    "Context",
    "ContextFamily",
    "ListedContextFamily",
    "format_param",
    "param_value",
    "resolve_context",
    "resolve_contexts",
]

CONTEXT_FORMS = (
    "a Context, an int (an index into contexts()), a str (a listed label), a mapping of "
    "parameters, or None (the default context)"
)
"""The forms :func:`resolve_context` accepts, as its error messages name them."""


def format_param(value: float) -> str:
    """Shortest round-trip text for a parameter value (``65.0 -> '65'``, ``0.1 -> '0.1'``)."""
    value = float(value)
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def param_value(owner: str, name: str, value: object) -> float:
    """A context parameter as a finite float: a real number (``int``, ``float``, a NumPy scalar),
    not a bool or a string (``float(True)`` would silently be 1.0, ``float("65")`` 65).

    Raises:
        TypeError: ``value`` is not a real number; the message names ``owner`` and ``name``.
        ValueError: ``value`` is NaN, infinite or too large for a float.
    """
    return check_number(owner, name, value)


@dataclass(frozen=True)
class Context:
    """A task context: the physical parameters that distinguish one task variant from another.

    Equality and hashing use ``domain`` and ``params`` only, so a context built from parameters
    equals the listed context with the same values, whatever its label.

    Attributes:
        domain: domain name, e.g. ``"SlidingBlock"``.
        params: sorted ``(name, value)`` pairs; a family always fills in its full set.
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
        see :func:`param_value` for what is refused). No bounds are checked: build contexts of a
        domain with its family's ``make_context``."""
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
        """Parameters as a plain dict (JSON friendly; ``context=`` accepts it back)."""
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

    def resolve(self, context: Any) -> Context:
        """The context named by any accepted form (:func:`resolve_context`)."""
        ...

    def label_of(self, context: Context) -> str | None:
        """The label of the listed context equal to ``context``, if any."""
        ...

    def distance(self, context: Context, training: Iterable[Context]) -> float:
        """Distance of ``context`` from the nearest of ``training`` (0 if it is one of them).

        Each family documents its measure; it is what the studies record per context.
        """
        ...


def resolve_context(family: ListedContextFamily, context: Any) -> Context:
    """The context of ``family`` named by ``context`` (see the module docstring for the forms).

    The result is validated (bounds included) and carries a label: the given context's own, or
    else the listed label of an equal listed context (``None`` if it is not listed).

    Raises:
        TypeError: ``context`` is none of the accepted forms (a float, a bool, a list, ...), or a
            mapping's key is not a string, or a parameter value is not a number.
        ValueError: an unknown label, an index out of range, an unknown parameter, a value outside
            the family's bounds, a context of another domain, or a hand-built context without the
            family's full parameter set.
    """
    domain = family.domain
    if context is None:
        return family.default_context()
    if isinstance(context, Context):
        if context.domain != domain:
            raise ValueError(f"{domain}: context {context.id} belongs to another domain")
        rebuilt = family.make_context(label=context.label, **context.as_dict())
        if rebuilt.params != context.params:
            raise ValueError(
                f"{domain}: context {context.id} lacks parameters; build it with make_context() "
                f"or pass the parameters as a mapping (it would be {rebuilt.id})"
            )
        return rebuilt if rebuilt.label is not None else family.labelled(rebuilt)
    if isinstance(context, str):
        return family.get_context(context)
    if isinstance(context, numbers.Integral) and not isinstance(context, bool):
        listed = family.contexts()
        index = check_int(domain, "context index", context, minimum=0, maximum=len(listed) - 1)
        return listed[index]
    if isinstance(context, Mapping):
        keys = [key for key in context if not isinstance(key, str)]
        if keys:
            raise TypeError(f"{domain}: context parameter names must be strings, got {keys[0]!r}")
        return family.labelled(family.make_context(**context))
    raise TypeError(
        f"{domain}: context must be {CONTEXT_FORMS}; got {context!r} ({type(context).__name__})"
    )


def resolve_contexts(family: ListedContextFamily, contexts: Iterable[Any]) -> list[Context]:
    """:func:`resolve_context` of each row's context, resolving each distinct context once.

    Rollouts repeat a few contexts over many rows; resolving every row would cost more than the
    episode's dynamics.
    """
    by_identity: dict[int, Context] = {}  # rows usually repeat the very same objects
    by_value: dict[Context, Context] = {}
    out = []
    for context in contexts:
        resolved = by_identity.get(id(context))
        if resolved is None:
            if isinstance(context, Context):
                resolved = by_value.get(context)
                if resolved is None:
                    resolved = by_value[context] = resolve_context(family, context)
                by_identity[id(context)] = resolved
            else:
                resolved = resolve_context(family, context)
        out.append(resolved)
    return out


class ListedContextFamily(abc.ABC):
    """What every domain's context family shares: listed contexts, labels, bounds, the resolver.

    A subclass names its ``domain`` and ``parameter_names``, lists its contexts
    (:meth:`_listed_params`), fills in defaults (:meth:`default_params`), states its physical
    bounds (``parameter_bounds``, or :meth:`bounds` where they depend on other parameters) and
    defines :meth:`distance`. Families are stateless, so the listed contexts are built once per
    class.

    Attributes:
        domain: the domain name every context of the family carries.
        parameter_names: the parameters a context may set (sorted).
        parameter_bounds: ``name -> (low, high)``, inclusive, in the parameter's SI unit (fixed
            bounds; they are checked before defaults are filled in).
        default_label: the label of the default context (``context=None``).
    """

    domain: ClassVar[str]
    parameter_names: ClassVar[tuple[str, ...]]
    parameter_bounds: ClassVar[Mapping[str, tuple[float, float]]]
    default_label: ClassVar[str]
    _listed_cache: ClassVar[dict[type, tuple[tuple[Context, ...], dict[Context, str]]]] = {}

    @abc.abstractmethod
    def _listed_params(self) -> Iterable[tuple[str, Mapping[str, float]]]:
        """``(label, parameters)`` of the listed contexts in order (defaults fill the rest)."""

    @abc.abstractmethod
    def default_params(self, params: Mapping[str, float]) -> dict[str, float]:
        """The full parameter set: ``params`` (checked numbers) with defaults filled in.

        Raises:
            ValueError: a parameter without a default is missing.
        """

    @abc.abstractmethod
    def distance(self, context: Context, training: Iterable[Context]) -> float:
        """Distance of ``context`` from the nearest of ``training`` (each family documents it)."""

    def bounds(self, params: Mapping[str, float]) -> Mapping[str, tuple[float, float]]:
        """The bounds that apply to the full parameter set ``params``: ``parameter_bounds`` plus
        any that depend on other parameters (a subclass adds those)."""
        return self.parameter_bounds

    # -- listing and lookup ------------------------------------------------------------------

    def _listing(self) -> tuple[tuple[Context, ...], dict[Context, str]]:
        cached = ListedContextFamily._listed_cache.get(type(self))
        if cached is None:
            listed = tuple(
                self.make_context(label=label, **params) for label, params in self._listed_params()
            )
            cached = (listed, {c: c.label for c in reversed(listed)})
            ListedContextFamily._listed_cache[type(self)] = cached
        return cached

    def contexts(self) -> tuple[Context, ...]:
        """The listed contexts, in their canonical order."""
        return self._listing()[0]

    def get_context(self, label: str) -> Context:
        """The listed context labelled ``label`` (``ValueError`` naming the labels if none)."""
        for context in self.contexts():
            if context.label == label:
                return context
        labels = [c.label for c in self.contexts()]
        shown = ", ".join(repr(x) for x in labels)
        if len(labels) > 12:
            shown = ", ".join(repr(x) for x in labels[:3]) + ", ..., " + repr(labels[-1])
        raise ValueError(f"{self.domain}: no listed context labelled {label!r}; labels: {shown}")

    def label_of(self, context: Context) -> str | None:
        """The label of the listed context equal to ``context``, if any."""
        return self._listing()[1].get(context)

    def labelled(self, context: Context) -> Context:
        """``context`` with the label of the equal listed context (unchanged if not listed)."""
        label = self.label_of(context)
        if label is None or label == context.label:
            return context
        return Context(domain=context.domain, params=context.params, label=label)

    def default_context(self) -> Context:
        """The context of ``context=None``."""
        return self.get_context(self.default_label)

    def resolve(self, context: Any) -> Context:
        """The context named by any accepted form (:func:`resolve_context`)."""
        return resolve_context(self, context)

    # -- building ----------------------------------------------------------------------------

    def make_context(self, label: str | None = None, **params: float) -> Context:
        """Build and validate any context from parameter values (defaults fill the rest).

        Raises:
            TypeError: a value is not a real number (a bool, a string, ``None``, ...).
            ValueError: an unknown parameter name, a missing parameter without a default, NaN or
                inf, or a value outside the bounds.
        """
        unknown = sorted(set(params) - set(self.parameter_names))
        if unknown:
            raise ValueError(
                f"{self.domain}: unknown context parameters {unknown}; known: "
                f"{list(self.parameter_names)}"
            )
        values = {name: check_number(self.domain, name, v) for name, v in params.items()}
        self._check_bounds(values, self.parameter_bounds)  # before defaults are derived from them
        full = self.default_params(values)
        self._check_bounds(full, self.bounds(full))
        return Context.from_mapping(self.domain, full, label=label)

    def _check_bounds(
        self, params: Mapping[str, float], bounds: Mapping[str, tuple[float, float]]
    ) -> None:
        for name, value in params.items():
            low, high = bounds.get(name, (-math.inf, math.inf))
            if not low <= value <= high:
                raise ValueError(
                    f"{self.domain}: {name} must be in [{low:.6g}, {high:.6g}], got {value!r} "
                    f"(the bounds are in {type(self).__name__}'s docstring)"
                )

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
