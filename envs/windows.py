"""Temporal windows: the paper's policy inputs, built offline from episodes and online while acting.

The window for predicting ``a_t`` holds the last ``k`` states, ``k - 1`` actions and ``k - 1``
rewards, oldest first (``MuJoCo/Dataset.py`` and ``sliding_block/Dataset.py`` of the original code,
github.com/sanjaythakur/Uncertainty-aware-Imitation-Learning-on-Multiple-Tasks-using-Bayesian-Neural-Networks):

    x_t = [s_{t-k+1}, a_{t-k+1}, r_{t-k+1}, ..., s_{t-1}, a_{t-1}, r_{t-1}, s_t]

where ``r_j`` is the reward received after ``a_j``. Stride 1 (one window per step); history before
the episode start is zeros (states, actions and rewards alike), in training and online. The input
dimension is ``(k - 1) (O' + A + 1) + O'`` with ``O' = O`` or ``O + 1`` with the time feature.

Time feature (``time_feature=True``): the original MuJoCo code appended ``t * 1e-3`` to every
observation, ``t`` the step index of that observation (0 at reset). Here it is appended to every
*state slot* of the window, as the slot's own step index times ``time_scale``; zero-padded slots
stay all zeros (the original's padding did not carry a time either). Use it only for envs whose
observations do not already include time.

Three builders share this definition and give identical numbers for the same history (tested):
:func:`build_window_dataset` (recorded episodes -> training rows), :class:`TemporalWindowWrapper`
(a Gymnasium wrapper, in the manner of ``gymnasium.wrappers.FrameStackObservation``, whose
observation is the window) and :class:`WindowBuffer` (`B` parallel episodes, used by
:func:`envs.rollouts.rollout`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from checks import check_bool, check_int, check_number
from envs.episodes import Episode

__all__ = [
    "TemporalWindowWrapper",
    "WindowBuffer",
    "WindowConfig",
    "WindowDataset",
    "build_window_dataset",
    "compute_window_dim",
]


@dataclass(frozen=True, kw_only=True)
class WindowConfig:
    """How windows are built."""

    size: int = 2
    """``k``: states per window (``k - 1`` past actions and rewards); ``k >= 1``."""
    time_feature: bool = False
    """Append ``step * time_scale`` to every state slot (the original MuJoCo inputs)."""
    time_scale: float = 1e-3
    """Time feature per step (the original's 1e-3)."""

    def __post_init__(self) -> None:
        check_int("WindowConfig", "window size", self.size, minimum=1)
        check_bool("WindowConfig", "time_feature", self.time_feature)
        check_number("WindowConfig", "time_scale", self.time_scale)

    @classmethod
    def coerce(cls, window: WindowConfig | int) -> WindowConfig:
        """Accept a config or a bare window size."""
        if isinstance(window, WindowConfig):
            return window
        return cls(size=check_int("WindowConfig", "window", window, minimum=1))


def compute_window_dim(observation_dim: int, action_dim: int, window: WindowConfig | int) -> int:
    """`D = (k - 1) (O' + A + 1) + O'`, ``O' = O (+ 1 with the time feature)``."""
    config = WindowConfig.coerce(window)
    slot = observation_dim + int(config.time_feature)
    return (config.size - 1) * (slot + action_dim + 1) + slot


def _state_slots(observations: np.ndarray, first_step: int, config: WindowConfig) -> np.ndarray:
    """State slots `N x O'` of consecutive observations starting at step ``first_step``."""
    if not config.time_feature:
        return observations
    steps = np.arange(first_step, first_step + observations.shape[0], dtype=np.float64)
    return np.concatenate([observations, (steps * config.time_scale)[:, None]], axis=1)


@dataclass(frozen=True, eq=False)
class WindowDataset:
    """Training rows: one window per recorded step.

    Attributes:
        inputs: `N x D` windows.
        targets: `N x A` the expert's action at each window's last state (the executed action,
            or the recorded expert label of a noise-injected demonstration).
        context_ids: `N` context id per row (a NumPy string array).
        episode_indices: `N` index of the row's episode in the list given to the builder.
        steps: `N` step index ``t`` within the episode.
    """

    inputs: np.ndarray
    targets: np.ndarray
    context_ids: np.ndarray
    episode_indices: np.ndarray
    steps: np.ndarray

    def __len__(self) -> int:
        return self.inputs.shape[0]


def build_window_dataset(episodes: Sequence[Episode], window: WindowConfig | int) -> WindowDataset:
    """Windows of every step of every episode (the paper's training set ``D``).

    Args:
        episodes: recorded episodes (all with the same observation and action dimensions).
        window: a :class:`WindowConfig` or the window size ``k``.

    Returns:
        A :class:`WindowDataset` with ``N = sum of episode lengths`` rows, episode by episode.
    """
    config = WindowConfig.coerce(window)
    episodes = list(episodes)
    if not episodes:
        raise ValueError("build_window_dataset: no episodes given")
    obs_dim, act_dim = episodes[0].observations.shape[1], episodes[0].actions.shape[1]
    k = config.size
    inputs, targets, ids, episode_indices, steps = [], [], [], [], []
    for index, ep in enumerate(episodes):
        if ep.observations.shape[1] != obs_dim or ep.actions.shape[1] != act_dim:
            raise ValueError(
                f"build_window_dataset: episode {index} has observation/action dims "
                f"{ep.observations.shape[1]}/{ep.actions.shape[1]}, expected {obs_dim}/{act_dim}"
            )
        num_steps = ep.num_steps
        if num_steps == 0:
            continue
        slots = _state_slots(ep.observations[:num_steps], 0, config)
        if k > 1:
            blocks = np.concatenate([slots, ep.actions, ep.rewards[:, None]], axis=1)
            padded = np.concatenate([np.zeros((k - 1, blocks.shape[1])), blocks])
            history = sliding_window_view(padded, (k - 1, blocks.shape[1]))[:num_steps, 0]
            rows = np.concatenate([history.reshape(num_steps, -1), slots], axis=1)
        else:
            rows = np.array(slots, dtype=np.float64)
        inputs.append(rows)
        targets.append(ep.targets)
        ids.append(np.full(num_steps, ep.context_id))
        episode_indices.append(np.full(num_steps, index, dtype=np.int64))
        steps.append(np.arange(num_steps, dtype=np.int64))
    if not inputs:
        raise ValueError("build_window_dataset: every episode is empty")
    return WindowDataset(
        inputs=np.concatenate(inputs),
        targets=np.concatenate(targets),
        context_ids=np.concatenate(ids),
        episode_indices=np.concatenate(episode_indices),
        steps=np.concatenate(steps),
    )


class WindowBuffer:
    """Windows of `B` parallel episodes, updated online (the batched form of the wrapper).

    Call :meth:`reset` with the first observations, then :meth:`push` after every step with the
    actions taken, the rewards received and the new observations; :attr:`windows` is the policy's
    input for the next action.

    Args:
        num_envs: `B`.
        observation_dim: `O`.
        action_dim: `A`.
        window: a :class:`WindowConfig` or the window size ``k``.
    """

    def __init__(
        self, num_envs: int, observation_dim: int, action_dim: int, window: WindowConfig | int
    ) -> None:
        self.config = WindowConfig.coerce(window)
        self.num_envs, self.observation_dim, self.action_dim = num_envs, observation_dim, action_dim
        self.window_dim = compute_window_dim(observation_dim, action_dim, self.config)
        self._slot = observation_dim + int(self.config.time_feature)
        self._block = self._slot + action_dim + 1
        self._buffer = np.zeros((num_envs, self.window_dim))
        self._step = -1

    @property
    def step(self) -> int:
        """Step index of the newest state slot (``-1`` before the first reset)."""
        return self._step

    @property
    def windows(self) -> np.ndarray:
        """The current windows `B x D` (a copy)."""
        if self._step < 0:
            raise ValueError("WindowBuffer: call reset() first")
        return self._buffer.copy()

    def _check(self, name: str, array: np.ndarray, width: int | None) -> np.ndarray:
        array = np.asarray(array, dtype=np.float64)
        shape = (self.num_envs,) if width is None else (self.num_envs, width)
        if array.shape != shape:
            raise ValueError(f"WindowBuffer: {name} must have shape {shape}, got {array.shape}")
        return array

    def _write_state(self, observations: np.ndarray) -> None:
        slot = self._buffer[:, self.window_dim - self._slot :]
        slot[:, : self.observation_dim] = observations
        if self.config.time_feature:
            slot[:, self.observation_dim] = self._step * self.config.time_scale

    def reset(self, observations: np.ndarray) -> np.ndarray:
        """Start every row's window at step 0 from observations `B x O`; returns the windows."""
        observations = self._check("observations", observations, self.observation_dim)
        self._buffer[:] = 0.0
        self._step = 0
        self._write_state(observations)
        return self.windows

    def push(
        self, actions: np.ndarray, rewards: np.ndarray, observations: np.ndarray
    ) -> np.ndarray:
        """Shift in ``(a_t, r_t)`` and the new state ``s_{t+1}``; returns the new windows."""
        if self._step < 0:
            raise ValueError("WindowBuffer: call reset() first")
        actions = self._check("actions", actions, self.action_dim)
        rewards = self._check("rewards", rewards, None)
        observations = self._check("observations", observations, self.observation_dim)
        self._step += 1
        if self.config.size > 1:
            end = self.window_dim - self._block  # where the newest (a, r, s) block starts
            buffer = self._buffer
            buffer[:, :end] = buffer[:, self._block :]  # NumPy copies overlapping slices safely
            buffer[:, end : end + self.action_dim] = actions
            buffer[:, end + self.action_dim] = rewards
        self._write_state(observations)
        return self.windows


class TemporalWindowWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Observation wrapper whose observation is the temporal window (see the module docstring).

    Written like ``gymnasium.wrappers.FrameStackObservation`` (a rolling history reset with
    zeros), but the history interleaves states, actions and rewards. The wrapped env must have
    1-D Box observation and action spaces. The action stored in the window is the action passed to
    :meth:`step` (before any clipping by the env).

    Args:
        env: the env to wrap.
        window: a :class:`WindowConfig` or the window size ``k``.
    """

    def __init__(self, env: gym.Env, window: WindowConfig | int) -> None:
        config = WindowConfig.coerce(window)
        gym.utils.RecordConstructorArgs.__init__(self, window=config)
        gym.Wrapper.__init__(self, env)
        obs_space, act_space = env.observation_space, env.action_space
        for name, space in (("observation", obs_space), ("action", act_space)):
            if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
                raise ValueError(f"TemporalWindowWrapper: the env's {name} space must be a 1-D Box")
        obs_dim, act_dim = obs_space.shape[0], act_space.shape[0]
        self.window_config = config
        self._buffer = WindowBuffer(1, obs_dim, act_dim, config)
        # Bounds: padded slots are zero, so every slot's range includes 0.
        slot_low, slot_high = np.minimum(obs_space.low, 0.0), np.maximum(obs_space.high, 0.0)
        if config.time_feature:
            slot_low, slot_high = np.append(slot_low, -np.inf), np.append(slot_high, np.inf)
        act_low, act_high = np.minimum(act_space.low, 0.0), np.maximum(act_space.high, 0.0)
        block_low = np.concatenate([slot_low, act_low, [-np.inf]])
        block_high = np.concatenate([slot_high, act_high, [np.inf]])
        k = config.size
        low = np.concatenate([np.tile(block_low, k - 1), slot_low])
        high = np.concatenate([np.tile(block_high, k - 1), slot_high])
        self.observation_space = gym.spaces.Box(low=low, high=high, dtype=np.float64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        return self._buffer.reset(np.asarray(obs, dtype=np.float64)[None])[0], info

    def step(self, action: Any) -> tuple[np.ndarray, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        windows = self._buffer.push(
            np.asarray(action, dtype=np.float64).reshape(1, -1),
            np.array([reward], dtype=np.float64),
            np.asarray(obs, dtype=np.float64)[None],
        )
        return windows[0], reward, terminated, truncated, info
