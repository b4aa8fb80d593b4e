"""A policy's episode as a filmstrip: a few ``rgb_array`` frames beside its sigma_t at every step.

A reader who wants to see *what* a policy does where its uncertainty rises would rather look at
frames than read a table. :func:`record_filmstrip` plays one seeded episode of a window policy in
the domain's Gymnasium env (``render_mode="rgb_array"``, wrapped in
:class:`~envs.windows.TemporalWindowWrapper`, so the policy sees exactly the windows it was trained
on) and keeps the frames before a handful of evenly spaced steps, the final frame, and the
policy's ``sigma_t`` and reward at every step. Only the kept frames are rendered, so a 1000-step
MuJoCo episode costs a few renders, not a thousand.

The episode's reset seed is :func:`envs.rollouts.derive_episode_seeds` ``(seed, 1)[0]``, the seed
:func:`envs.rollouts.rollout` gives episode 0, so the filmstrip starts where the batched
evaluation's first episode of the context starts.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from checks import check_int, check_seed
from envs.domains import Domain
from envs.windows import TemporalWindowWrapper, WindowConfig

__all__ = ["FilmstripResult", "record_filmstrip"]


@dataclass(frozen=True, eq=False)
class FilmstripResult:
    """One episode: the kept frames and the per-step record.

    Attributes:
        frames: `F x H x W x 3` uint8, ``frames[i]`` the frame before step ``frame_steps[i]``
            (the last one after the final step).
        frame_steps: `F` the steps the frames show, increasing.
        uncertainty: `T` sigma_t, the mean over action dimensions of the policy's std, at every
            executed step.
        rewards: `T` the reward of every executed step.
        context_id: the context's id.
        context_label: its label (``"3"``), or the id where it has none.
        episode_seed: the reset seed.
        terminated: whether the env ended the episode before its horizon.
    """

    frames: np.ndarray
    frame_steps: np.ndarray
    uncertainty: np.ndarray
    rewards: np.ndarray
    context_id: str
    context_label: str
    episode_seed: int
    terminated: bool

    @property
    def num_steps(self) -> int:
        """Executed steps."""
        return int(self.rewards.shape[0])


def _frame_plan(horizon: int, num_frames: int) -> np.ndarray:
    """`num_frames` distinct steps from 0 to the horizon inclusive, evenly spaced."""
    return np.unique(np.linspace(0, horizon, num_frames).round().astype(np.int64))


def record_filmstrip(
    domain: Domain,
    context: Any,
    policy: Any,
    *,
    window: WindowConfig | int,
    seed: int,
    num_frames: int = 6,
    env_options: Mapping[str, Any] | None = None,
) -> FilmstripResult:
    """Play one seeded episode of ``policy`` in ``context`` and keep ``num_frames`` frames.

    Args:
        domain: the :class:`~envs.domains.Domain`.
        context: the context, in any form of :func:`envs.contexts.resolve_context`.
        policy: a window policy returning ``(actions 1 x A, std 1 x A)``, as
            :func:`envs.rollouts.rollout` takes it (the std is required: the filmstrip shows it).
        window: the window the policy was trained on.
        seed: derives the reset seed (as :func:`envs.rollouts.rollout` does for episode 0).
        num_frames: frames kept, evenly spaced over the horizon (at least 2: the start and the
            end); an episode that ends early also keeps its final frame.
        env_options: options for ``domain.make_env`` (a MuJoCo frame's ``width`` and ``height``).

    Returns:
        A :class:`FilmstripResult`.

    Raises:
        ValueError: a bad count or seed, or a policy that returns no std or a malformed one.
    """
    from envs.rollouts import _split_policy_output, derive_episode_seeds

    check_int("record_filmstrip", "num_frames", num_frames, minimum=2)
    check_seed(seed, "record_filmstrip")
    resolved = domain.family.resolve(context)
    episode_seed = int(derive_episode_seeds(seed, 1)[0])
    env = TemporalWindowWrapper(
        domain.make_env(resolved, render_mode="rgb_array", **dict(env_options or {})), window
    )
    try:
        # The domain's horizon, as the batched rollout uses it (a config may shorten the env's).
        horizon = domain.horizon
        plan = set(_frame_plan(horizon, num_frames).tolist())
        windows, _ = env.reset(seed=episode_seed)
        frames: list[np.ndarray] = []
        frame_steps: list[int] = []
        sigmas: list[float] = []
        rewards: list[float] = []
        terminated = False
        for t in range(horizon):
            if t in plan:
                frames.append(np.asarray(env.render(), dtype=np.uint8))
                frame_steps.append(t)
            actions, std = _split_policy_output(
                policy(np.asarray(windows, dtype=np.float64)[None]), 1, domain.action_dim
            )
            if std is None:
                raise ValueError("record_filmstrip: the policy must return (actions, std)")
            sigmas.append(float(std[0].mean()))
            windows, reward, terminated, truncated, _ = env.step(actions[0])
            rewards.append(float(reward))
            if terminated or truncated:
                break
        # The frame after the last step: where the episode ended up.
        frames.append(np.asarray(env.render(), dtype=np.uint8))
        frame_steps.append(len(rewards))
    finally:
        env.close()
    return FilmstripResult(
        frames=np.stack(frames),
        frame_steps=np.asarray(frame_steps, dtype=np.int64),
        uncertainty=np.asarray(sigmas, dtype=np.float64),
        rewards=np.asarray(rewards, dtype=np.float64),
        context_id=resolved.id,
        context_label=resolved.label if resolved.label is not None else resolved.id,
        episode_seed=episode_seed,
        terminated=bool(terminated),
    )
