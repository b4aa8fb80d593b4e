"""Domains: a context family, its environments, its experts, and batched stepping.

A :class:`Domain` is the one object the rest of the framework needs to know about a task family:
``lfd`` and ``studies`` never touch a concrete env class. Domains register themselves by name in
:data:`DOMAINS` (see :func:`register_domain`, :func:`get_domain`).

Conventions shared by every domain:

* Observations and actions are ``float64`` NumPy arrays. A batch is `B x O` / `B x A`.
* An :class:`Expert` maps a batch of observations and the step index to actions (the step index
  lets finite-horizon experts use time-varying gains).
* A :class:`BatchedEnv` steps `B` parallel episodes, possibly of different contexts, in lock step.
  Episodes that ended keep returning their last observation with zero reward until the next reset.
* Every ``context`` argument takes the forms of :func:`envs.contexts.resolve_context`.

:class:`DomainBase` is what the four domains share: options held in a frozen config dataclass,
per-call overrides, and resolving contexts before an env, a batched env or an expert is built.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields, replace
from typing import Any, ClassVar, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from envs.contexts import Context, ContextFamily, ListedContextFamily, resolve_contexts

__all__ = [
    "DOMAINS",
    "BatchedEnv",
    "Domain",
    "DomainBase",
    "Expert",
    "find_unlisted_labels",
    "get_domain",
    "register_domain",
    "replace_config",
]


@runtime_checkable
class Expert(Protocol):
    """A demonstrator for one context.

    Attributes:
        context: the context it was built (or trained) for.
    """

    context: Context

    def __call__(self, observations: np.ndarray, *, step: int) -> np.ndarray:
        """Actions `B x A` for observations `B x O` at episode step ``step`` (0-based)."""
        ...


@runtime_checkable
class BatchedEnv(Protocol):
    """`B` parallel episodes stepped together (contexts may differ between rows).

    Attributes:
        contexts: the `B` contexts, one per row.
        num_envs: `B`.
        horizon: the episode length after which every row is truncated.
    """

    contexts: Sequence[Context]
    num_envs: int
    horizon: int

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        """Reset every row with its own seed; returns observations `B x O`."""
        ...

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Apply actions `B x A`; returns ``(observations, rewards, terminated, truncated)``."""
        ...


@runtime_checkable
class Domain(Protocol):
    """A task family: contexts, how to build their envs and experts, and batched stepping.

    Attributes:
        name: registry name, e.g. ``"SlidingBlock"``.
        env_id: the registered Gymnasium id, e.g. ``"unsure/SlidingBlock-v0"``.
        family: the domain's :class:`~envs.contexts.ContextFamily`.
        observation_dim: `O` with the domain's default options.
        action_dim: `A`.
        horizon: default episode length in steps.
    """

    name: str
    env_id: str
    family: ContextFamily
    observation_dim: int
    action_dim: int
    horizon: int

    def make_env(self, context: Any, **options: Any) -> gym.Env:
        """A Gymnasium env of ``context`` (options are the env's keyword arguments)."""
        ...

    def make_expert(self, context: Any, **options: Any) -> Expert:
        """The expert (demonstrator) of ``context``."""
        ...

    def make_batched_env(self, contexts: Sequence[Any], **options: Any) -> BatchedEnv:
        """`len(contexts)` parallel episodes, one per given context, stepped together."""
        ...


def replace_config(config: Any, options: Mapping[str, Any], owner: str = "options") -> Any:
    """``dataclasses.replace(config, **options)``; a name that is not a field is a ``TypeError``
    naming the known ones (as an unknown keyword argument is)."""
    known = {f.name for f in fields(config)}
    unknown = sorted(set(options) - known)
    if unknown:
        raise TypeError(f"{owner}: unknown options {unknown}; known: {sorted(known)}")
    return replace(config, **options) if options else config


class DomainBase(abc.ABC):
    """The shared part of every domain: options, overrides, context resolution.

    A subclass names ``name``, ``env_id``, ``action_dim``, its ``family_class`` and its
    ``config_class`` (a frozen dataclass with ``horizon`` and ``observation_dim``), and builds its
    objects in :meth:`_env_kwargs`, :meth:`_make_batched_env` and :meth:`_make_expert`, which get
    resolved contexts and the merged config.

    Args:
        **options: default ``config_class`` fields for every env, batched env and expert this
            domain makes; the ``make_*`` methods accept the same fields as overrides. Unknown
            options are a ``TypeError`` (unless the subclass passes extra env keyword arguments
            through, ``passes_env_kwargs``).
    """

    name: ClassVar[str]
    env_id: ClassVar[str]
    action_dim: ClassVar[int]
    family_class: ClassVar[type[ListedContextFamily]]
    config_class: ClassVar[type]
    passes_env_kwargs: ClassVar[bool] = False
    """Whether options that are not config fields go on to the env (MuJoCo's stock arguments)."""

    def __init__(self, **options: Any) -> None:
        self.config = replace_config(self.config_class(), options, self.name)
        self.family = self.family_class()

    @property
    def observation_dim(self) -> int:
        """`O` with this domain's options."""
        return self.config.observation_dim

    @property
    def horizon(self) -> int:
        """Episode length in steps."""
        return self.config.horizon

    def _split_options(self, config: Any, options: Mapping[str, Any]) -> tuple[Any, dict]:
        """``(config with the known fields replaced, the other options)``."""
        known = {f.name for f in fields(self.config_class)}
        extra = {k: v for k, v in options.items() if k not in known}
        if not self.passes_env_kwargs:
            return replace_config(config, options, self.name), {}
        return replace_config(config, {k: options[k] for k in options if k in known}), extra

    def make_env(self, context: Any, *, render_mode: str | None = None, **options: Any) -> gym.Env:
        """``gymnasium.make(env_id, context=..., render_mode=..., **options)`` (with Gymnasium's
        checkers); every domain's env renders ``render_mode="rgb_array"``."""
        config, extra = self._split_options(self.config, options)
        context = self.family.resolve(context)
        if render_mode is not None:
            extra["render_mode"] = render_mode
        return gym.make(self.env_id, context=context, **self._env_kwargs(config), **extra)

    def make_batched_env(self, contexts: Sequence[Any], **options: Any) -> BatchedEnv:
        """`len(contexts)` episodes stepped together, one per given context (any accepted form)."""
        config, extra = self._split_options(self.config, options)
        return self._make_batched_env(resolve_contexts(self.family, contexts), config, **extra)

    def make_expert(self, context: Any, **options: Any) -> Expert:
        """The expert of ``context``; config fields among ``options`` override the domain's, the
        rest are the expert's own keyword arguments (see the subclass)."""
        known = {f.name for f in fields(self.config_class)}
        config = replace_config(self.config, {k: v for k, v in options.items() if k in known})
        own = {k: v for k, v in options.items() if k not in known}
        return self._make_expert(self.family.resolve(context), config, **own)

    @abc.abstractmethod
    def _env_kwargs(self, config: Any) -> dict[str, Any]:
        """The registered env's keyword arguments for ``config`` (JSON-able: they go in specs)."""

    @abc.abstractmethod
    def _make_batched_env(self, contexts: list[Context], config: Any, **extra: Any) -> BatchedEnv:
        """The batched env of resolved ``contexts``."""

    @abc.abstractmethod
    def _make_expert(self, context: Context, config: Any, **kwargs: Any) -> Expert:
        """The expert of the resolved ``context``."""


DOMAINS: dict[str, Callable[..., Domain]] = {}


def register_domain(name: str, factory: Callable[..., Domain]) -> None:
    """Register a domain factory under ``name`` (idempotent for the same factory)."""
    existing = DOMAINS.get(name)
    if existing is not None and existing is not factory:
        raise ValueError(f"domain {name!r} is already registered")
    DOMAINS[name] = factory


def get_domain(name: str, **options: Any) -> Domain:
    """Build the registered domain ``name`` with ``options``; unknown names raise ``ValueError``."""
    try:
        factory = DOMAINS[name]
    except KeyError:
        known = ", ".join(sorted(DOMAINS)) or "none"
        raise ValueError(f"unknown domain {name!r}; registered domains: {known}") from None
    return factory(**options)


def find_unlisted_labels(
    domain_names: Sequence[str], labels: Sequence[str]
) -> list[tuple[str, str]]:
    """The ``(domain, label)`` pairs among ``domain_names`` x ``labels`` whose domain lists no
    context of that label (for command lines that take context labels, checked before any work)."""
    missing = []
    for name in domain_names:
        family = get_domain(name).family
        for label in labels:
            try:
                family.get_context(label)
            except (KeyError, ValueError, TypeError, IndexError):
                missing.append((name, label))
    return missing
