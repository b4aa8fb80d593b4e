"""Lock-step bookkeeping shared by the NumPy batched environments.

A domain implements its dynamics once, as vectorised functions over a batch of rows, inside a
subclass of :class:`LockstepBatchedEnv`; its single Gymnasium env is a thin wrapper around a
one-row instance (see :class:`SingleRowEnv`), so single and batched stepping run the same code on
the same numbers.

Seeding: row ``i`` of ``reset(seeds)`` draws its initial state from
``gymnasium.utils.seeding.np_random(seeds[i])``, the generator a Gymnasium env creates in
``reset(seed=seeds[i])``, so a batched row and a single env reset with the same seed start in the
same state.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding

from checks import check_seed
from envs.contexts import Context
from envs.rendering import RENDER_MODES, check_render_mode
from envs.specs import ContextSpecMixin

__all__ = ["LockstepBatchedEnv", "SingleRowEnv", "check_seeds"]


def check_seeds(seeds: Sequence[int], num_envs: int, owner: str = "reset") -> list[int]:
    """One seed per row, each checked by :func:`checks.check_seed` (a wrong type is a
    ``TypeError``, a negative or too large seed or a wrong count a ``ValueError``)."""
    try:
        seeds = list(seeds)
    except TypeError:
        raise TypeError(
            f"{owner}: seeds must be a sequence of ints, got {type(seeds).__name__}"
        ) from None
    if len(seeds) != num_envs:
        raise ValueError(f"{owner}: need one seed per row ({num_envs}), got {len(seeds)}")
    return [check_seed(seed, owner) for seed in seeds]


class LockstepBatchedEnv(abc.ABC):
    """`B` parallel episodes of one domain, stepped together (rows may have different contexts).

    Subclasses implement :meth:`_sample_initial_state`, :meth:`_check_initial_states`,
    :meth:`_advance` and :meth:`_observe`. Rows never terminate early in the domains here, but the
    bookkeeping supports it: a row whose ``_advance`` reports termination keeps its last state and
    earns zero reward until the next reset (``terminated`` is true on the step it happened). Every
    row is truncated when ``horizon`` steps have been taken; stepping after that, or before the
    first reset, raises :class:`gymnasium.error.ResetNeeded`, as Gymnasium's order enforcing does.

    Attributes:
        contexts: the `B` contexts, one per row.
        num_envs: `B`.
        horizon: episode length in steps.
        state_dim: `S`, the length of the internal state.
        action_dim: `A`.
    """

    state_dim: int
    action_dim: int

    def __init__(self, contexts: Sequence[Context], *, horizon: int) -> None:
        contexts = tuple(contexts)
        if not contexts:
            raise ValueError(f"{type(self).__name__}: need at least one context")
        if not all(isinstance(c, Context) for c in contexts):
            raise TypeError(f"{type(self).__name__}: contexts must be Context objects")
        self.contexts: tuple[Context, ...] = contexts
        self.num_envs: int = len(contexts)
        self.horizon: int = horizon
        self._states: np.ndarray | None = None
        self._num_steps = 0
        self._needs_reset = True
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._any_done = False

    # -- subclass hooks --------------------------------------------------------------------------
    @abc.abstractmethod
    def _sample_initial_state(self, row: int, rng: np.random.Generator) -> np.ndarray:
        """Initial state `S` of ``row`` drawn from ``rng``."""

    @abc.abstractmethod
    def _check_initial_states(self, states: np.ndarray) -> None:
        """Raise ``ValueError`` if explicit initial states `B x S` are not allowed."""

    @abc.abstractmethod
    def _advance(
        self, states: np.ndarray, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """One control step: ``(next_states B x S, rewards B, terminated B or None)``."""

    @abc.abstractmethod
    def _observe(self, states: np.ndarray) -> np.ndarray:
        """Observations `B x O` of ``states`` (a new array, never a view of the internal state)."""

    # -- public API ------------------------------------------------------------------------------
    @property
    def states(self) -> np.ndarray:
        """A copy of the internal states `B x S` (``ValueError`` before the first reset)."""
        if self._states is None:
            raise ValueError(f"{type(self).__name__}: no state before the first reset")
        return self._states.copy()

    @property
    def num_steps(self) -> int:
        """Steps taken since the last reset."""
        return self._num_steps

    def reset(
        self, seeds: Sequence[int], *, initial_states: np.ndarray | None = None
    ) -> np.ndarray:
        """Start new episodes in every row; returns observations `B x O`.

        Args:
            seeds: one non-negative int per row; row ``i`` draws its initial state from
                ``gymnasium.utils.seeding.np_random(seeds[i])``.
            initial_states: optional explicit `B x S` initial states; they replace the draws (the
                seeds are still validated and recorded).
        """
        seeds = check_seeds(seeds, self.num_envs)
        if initial_states is None:
            states = np.stack(
                [
                    self._sample_initial_state(i, seeding.np_random(seed)[0])
                    for i, seed in enumerate(seeds)
                ]
            )
            return self.reset_to(states)
        return self.reset_to(initial_states)

    def reset_to(self, initial_states: np.ndarray) -> np.ndarray:
        """Start new episodes from explicit initial states `B x S`; returns observations `B x O`."""
        states = np.array(initial_states, dtype=np.float64)  # a private copy
        if states.shape != (self.num_envs, self.state_dim):
            raise ValueError(
                f"{type(self).__name__}: initial states must be "
                f"{self.num_envs} x {self.state_dim}, got {states.shape}"
            )
        if not np.isfinite(states).all():
            raise ValueError(f"{type(self).__name__}: initial states contain NaN or inf")
        self._check_initial_states(states)
        self._states = states
        self._num_steps = 0
        self._needs_reset = False
        self._done[:] = False
        self._any_done = False
        return self._observe(states)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Apply actions `B x A`; returns ``(observations, rewards, terminated, truncated)``."""
        if self._needs_reset:
            raise ResetNeeded(
                f"{type(self).__name__}: call reset() before step() "
                + ("(the episodes were truncated at the horizon)" if self._num_steps else "")
            )
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, self.action_dim):
            raise ValueError(
                f"{type(self).__name__}: actions must be {self.num_envs} x {self.action_dim}, got "
                f"{actions.shape}"
            )
        # One reduction: a sum is finite iff every term is (short of overflow beyond 1e306).
        if not math.isfinite(np.add.reduce(actions, axis=None)):
            raise ValueError(f"{type(self).__name__}: actions contain NaN or inf")
        states, rewards, terminated = self._advance(self._states, actions)
        if terminated is None:  # the fast path: this step ended no row
            terminated = np.zeros(self.num_envs, dtype=bool)
        else:
            if self._any_done:
                terminated = terminated & ~self._done
            if terminated.any():
                self._done |= terminated
                self._any_done = True
        if self._any_done:
            # Finished rows stand still with zero reward (see the class docstring).
            done = self._done & ~terminated
            states[done] = self._states[done]
            rewards[done] = 0.0
        self._states = states
        self._num_steps += 1
        if self._num_steps >= self.horizon:
            truncated = ~self._done
            self._needs_reset = True
        else:
            truncated = np.zeros(self.num_envs, dtype=bool)
        if self._any_done and self._done.all():
            self._needs_reset = True
        return self._observe(states), rewards, terminated, truncated


class SingleRowEnv(ContextSpecMixin, gym.Env):
    """A Gymnasium env that is a thin wrapper around a one-row :class:`LockstepBatchedEnv`.

    Subclasses set ``self.context`` and build ``self._batch`` and the spaces in ``__init__``; the
    env's spec records the context's parameters (:class:`~envs.specs.ContextSpecMixin`).
    ``reset(seed=...)`` seeds ``self.np_random`` as every Gymnasium env does and draws the initial
    state from it with the batched env's own sampler; ``options={"initial_state": s}`` starts from
    an explicit state.

    Rendering: ``render_mode="rgb_array"`` (the only mode, checked by :meth:`_set_render_mode`)
    makes ``render()`` return an ``H x W x 3`` uint8 picture of the current state, drawn by the
    subclass's :meth:`_render_frame`. Nothing is drawn or kept per step, so stepping costs the same
    with or without a render mode.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": 1}
    _batch: LockstepBatchedEnv

    def _set_render_mode(self, render_mode: str | None, render_fps: float) -> None:
        """Validate and record ``render_mode``; ``render_fps`` is the playback rate of a frame
        per step (kept on the instance, since it may follow the env's options)."""
        self.render_mode = check_render_mode(type(self).__name__, render_mode)
        self.metadata = {**type(self).metadata, "render_fps": render_fps}

    def _render_frame(self, state: np.ndarray) -> np.ndarray:
        """The ``H x W x 3`` uint8 picture of the full state `S` (subclasses draw)."""
        raise NotImplementedError(f"{type(self).__name__} does not draw frames")

    def render(self) -> np.ndarray | None:
        """The current state as an ``H x W x 3`` uint8 frame, or ``None`` without a render mode
        (as Gymnasium's envs); ``ResetNeeded`` before the first reset."""
        if self.render_mode is None:
            return None
        if self._batch._states is None:
            raise ResetNeeded(f"{type(self).__name__}: call reset() before render()")
        return self._render_frame(self._batch._states[0])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        initial_state = options.pop("initial_state", None)
        if options:
            raise ValueError(
                f"{type(self).__name__}.reset: unknown options {sorted(options)}; the only option "
                "is 'initial_state'"
            )
        if initial_state is None:
            state = self._batch._sample_initial_state(0, self.np_random)
        else:
            state = np.asarray(initial_state, dtype=np.float64)
            if state.shape != (self._batch.state_dim,):
                raise ValueError(
                    f"{type(self).__name__}.reset: initial_state must have shape "
                    f"({self._batch.state_dim},), got {state.shape}"
                )
        obs = self._batch.reset_to(state[None])
        return obs[0], {"context_id": self._batch.contexts[0].id}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self._batch.action_dim,):
            raise ValueError(
                f"{type(self).__name__}.step: action must have shape ({self._batch.action_dim},), "
                f"got {action.shape}"
            )
        obs, reward, terminated, truncated = self._batch.step(action[None])
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), {}

    @property
    def state(self) -> np.ndarray:
        """A copy of the internal (full) state `S`."""
        return self._batch.states[0]
