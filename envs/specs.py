"""Env specs that rebuild their env: a context env records its context as JSON-able parameters.

``gymnasium.make(id, context=c)`` stores the keyword arguments it was given in the env's spec, so a
:class:`~envs.contexts.Context` object would land there; ``EnvSpec.to_json`` turns it into
``{"domain", "params", "label"}``, which ``context=`` does not accept, and Minari's
``recover_environment`` (which rebuilds from that JSON) fails. :class:`ContextSpecMixin` rewrites
the ``context`` entry of whatever spec is assigned to the env into the context's parameter mapping
(``Context.as_dict()``), one of the forms every env's ``context=`` accepts. So
``gym.make(EnvSpec.from_json(env.spec.to_json()))`` rebuilds the env of the same context, whatever
form it was made with.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from envs.contexts import Context

__all__ = ["ContextSpecMixin"]


class ContextSpecMixin:
    """For a ``gymnasium.Env`` subclass that sets ``self.context`` (a resolved :class:`Context`).

    ``gymnasium.make`` assigns ``env.unwrapped.spec`` after construction; the setter below stores
    a copy whose ``kwargs["context"]`` is ``self.context.as_dict()``.
    """

    context: Context
    _context_spec: Any = None

    @property
    def spec(self) -> Any:
        """The env's ``EnvSpec`` (``None`` when built without ``gymnasium.make``)."""
        return self._context_spec

    @spec.setter
    def spec(self, value: Any) -> None:
        if value is not None:
            kwargs = {**value.kwargs, "context": self.context.as_dict()}
            value = dataclasses.replace(value, kwargs=kwargs)
        self._context_spec = value
