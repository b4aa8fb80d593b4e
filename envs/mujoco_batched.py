"""`B` HalfCheetah or Swimmer context envs stepped together (the domains' batched env)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded

from checks import check_int
from envs.batched import check_seeds
from envs.mujoco_envs import HORIZON, MujocoContextEnv

__all__ = ["MujocoBatchedEnv"]


class MujocoBatchedEnv:
    """`B` context envs stepped in a Python loop (one MuJoCo model/data pair per row).

    Why a loop: each step needs the expert's action for the new observation, so a C-level batched
    rollout (``mujoco.rollout``) would run one step per call; the loop costs little next to
    ``frame_skip`` physics steps per row (see ``benchmarks/bench_mujoco_steps.py``).

    Row ``i`` of ``reset(seeds)`` is ``envs[i].reset(seed=seeds[i])``, so it starts exactly where
    a single env reset with that seed starts. Every row is truncated when ``horizon`` steps have
    been taken; stepping after that, or before the first reset, raises
    :class:`gymnasium.error.ResetNeeded` (as Gymnasium's order enforcing does, and as the other
    domains' batched envs do). These envs never terminate early; if one did, its row would keep
    its last observation with zero reward until the next reset.

    Attributes:
        contexts: the `B` contexts.
        num_envs: `B`.
        horizon: steps after which every row is truncated.
        envs: the underlying (unwrapped) Gymnasium envs, one per row.
    """

    def __init__(
        self,
        env_class: type[MujocoContextEnv],
        contexts: Sequence[Any],
        *,
        horizon: int = HORIZON,
        **env_options: Any,
    ) -> None:
        if len(contexts) == 0:
            raise ValueError("MujocoBatchedEnv needs at least one context")
        check_int("MujocoBatchedEnv", "horizon", horizon, minimum=1)
        # Each env resolves its context (any form of envs.contexts.resolve_context).
        self.envs = [env_class(context=context, **env_options) for context in contexts]
        self.contexts = [env.context for env in self.envs]
        self.num_envs = len(self.envs)
        self.horizon = horizon
        self.observation_dim = self.envs[0].observation_space.shape[0]
        self.action_dim = self.envs[0].action_space.shape[0]
        self._num_steps = 0
        self._needs_reset = True
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._observations = np.zeros((self.num_envs, self.observation_dim))

    @property
    def num_steps(self) -> int:
        """Steps taken since the last reset."""
        return self._num_steps

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        """Reset every row with its own seed; returns observations `B x O`."""
        seeds = check_seeds(seeds, self.num_envs, "MujocoBatchedEnv.reset")
        for i, (env, seed) in enumerate(zip(self.envs, seeds, strict=True)):
            self._observations[i] = env.reset(seed=seed)[0]
        self._num_steps = 0
        self._needs_reset = False
        self._done[:] = False
        return self._observations.copy()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Apply actions `B x A`; returns ``(observations, rewards, terminated, truncated)``."""
        if self._needs_reset:
            raise ResetNeeded(
                "MujocoBatchedEnv: call reset() before step()"
                + (" (the episodes were truncated at the horizon)" if self._num_steps else "")
            )
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, self.action_dim):
            raise ValueError(
                f"actions must have shape {(self.num_envs, self.action_dim)}, got {actions.shape}"
            )
        if not np.isfinite(actions).all():
            raise ValueError("actions contain NaN or inf")
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        for i in np.flatnonzero(~self._done):
            obs, reward, term, _, _ = self.envs[i].step(actions[i])
            self._observations[i] = obs
            rewards[i] = reward
            terminated[i] = term
        self._done |= terminated
        self._num_steps += 1
        if self._num_steps >= self.horizon:
            truncated = ~self._done
            self._needs_reset = True
        else:
            truncated = np.zeros(self.num_envs, dtype=bool)
        if self._done.all():
            self._needs_reset = True
        return self._observations.copy(), rewards, terminated, truncated
