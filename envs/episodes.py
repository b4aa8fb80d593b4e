"""Recorded episodes: what demonstrations and rollouts produce.

An :class:`Episode` holds one trajectory of one context. Observations include the final one, so an
episode of ``T`` steps has ``T + 1`` observations, ``T`` actions and ``T`` rewards; the action
``actions[t]`` was taken in ``observations[t]`` and earned ``rewards[t]``.

Demonstrations recorded with injected action noise (DART, Laskey et al. 2017) also carry
``expert_actions``: what the expert wanted at each visited state, the label a learner imitates,
while ``actions`` stays what was executed (and what the temporal windows' history contains).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.atomic import atomic_write

__all__ = ["Episode", "load_episodes", "save_episodes"]

_FORMAT_VERSION = 2


@dataclass(frozen=True, eq=False)
class Episode:
    """One recorded trajectory.

    Attributes:
        observations: `(T + 1) x O` observations, the last one after the final step.
        actions: `T x A` actions applied.
        rewards: `T` rewards, ``rewards[t]`` received after ``actions[t]``.
        context_id: :attr:`envs.contexts.Context.id` of the context it was recorded in.
        seed: the reset seed of the episode, if it was seeded.
        terminated: whether the episode ended in a terminal state (not just truncated).
        expert_actions: optional `T x A` noise-free expert actions at the visited states, when they
            differ from the executed ``actions`` (noise-injected demonstrations).
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    context_id: str
    seed: int | None = None
    terminated: bool = False
    expert_actions: np.ndarray | None = None

    def __post_init__(self) -> None:
        obs = np.asarray(self.observations, dtype=np.float64)
        act = np.asarray(self.actions, dtype=np.float64)
        rew = np.asarray(self.rewards, dtype=np.float64)
        if obs.ndim != 2 or act.ndim != 2 or rew.ndim != 1:
            raise ValueError(
                "Episode: observations must be (T+1) x O, actions T x A, rewards T; got shapes "
                f"{obs.shape}, {act.shape}, {rew.shape}"
            )
        num_steps = act.shape[0]
        if obs.shape[0] != num_steps + 1 or rew.shape[0] != num_steps:
            raise ValueError(
                f"Episode: {num_steps} actions need {num_steps + 1} observations and {num_steps} "
                f"rewards, got {obs.shape[0]} and {rew.shape[0]}"
            )
        arrays = [("observations", obs), ("actions", act), ("rewards", rew)]
        if self.expert_actions is not None:
            labels = np.asarray(self.expert_actions, dtype=np.float64)
            if labels.shape != act.shape:
                raise ValueError(
                    f"Episode: expert_actions must have the actions' shape {act.shape}, got "
                    f"{labels.shape}"
                )
            arrays.append(("expert_actions", labels))
            object.__setattr__(self, "expert_actions", labels)
        for name, arr in arrays:
            if not np.isfinite(arr).all():
                raise ValueError(f"Episode: {name} contain NaN or inf")
        object.__setattr__(self, "observations", obs)
        object.__setattr__(self, "actions", act)
        object.__setattr__(self, "rewards", rew)

    @property
    def num_steps(self) -> int:
        """`T`, the number of actions taken."""
        return self.actions.shape[0]

    @property
    def targets(self) -> np.ndarray:
        """`T x A` what a learner imitates: ``expert_actions`` if recorded, else ``actions``."""
        return self.actions if self.expert_actions is None else self.expert_actions

    @property
    def total_reward(self) -> float:
        """The paper's episodic reward r_d: the sum of the rewards."""
        return float(self.rewards.sum())


def save_episodes(episodes: Sequence[Episode], path: str | os.PathLike) -> Path:
    """Write episodes to one ``.npz`` file atomically (no pickled objects inside).

    The arrays are concatenated along time with per-episode lengths; metadata is JSON.
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"save_episodes: path must end in .npz, got {path}")
    if not episodes:
        raise ValueError("save_episodes: no episodes to save")
    meta = {
        "format_version": _FORMAT_VERSION,
        "context_ids": [ep.context_id for ep in episodes],
        "seeds": [ep.seed for ep in episodes],
        "terminated": [bool(ep.terminated) for ep in episodes],
        "has_expert_actions": [ep.expert_actions is not None for ep in episodes],
    }
    arrays = {
        "observations": np.concatenate([ep.observations for ep in episodes]),
        "actions": np.concatenate([ep.actions for ep in episodes]),
        "rewards": np.concatenate([ep.rewards for ep in episodes]),
        # Episodes without separate labels store their actions here (flagged in the metadata).
        "expert_actions": np.concatenate([ep.targets for ep in episodes]),
        "num_steps": np.array([ep.num_steps for ep in episodes], dtype=np.int64),
        "meta_json": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
    }

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:  # a file object: savez would append ".npz" to a name
            np.savez_compressed(fh, **arrays)

    return atomic_write(path, write)


def load_episodes(path: str | os.PathLike) -> list[Episode]:
    """Read episodes written by :func:`save_episodes` (``allow_pickle=False``)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"load_episodes: no such file {path}")
    with np.load(path, allow_pickle=False) as data:
        try:
            meta = json.loads(data["meta_json"].tobytes().decode())
            obs, act, rew = data["observations"], data["actions"], data["rewards"]
            labels = data["expert_actions"]
            lengths = data["num_steps"]
        except KeyError as err:
            raise ValueError(f"load_episodes: {path} is not an episode file ({err})") from err
    if meta.get("format_version") != _FORMAT_VERSION:
        raise ValueError(f"load_episodes: unsupported format version {meta.get('format_version')}")
    episodes = []
    o = a = 0
    for i, num_steps in enumerate(lengths.tolist()):
        episodes.append(
            Episode(
                observations=obs[o : o + num_steps + 1],
                actions=act[a : a + num_steps],
                rewards=rew[a : a + num_steps],
                context_id=meta["context_ids"][i],
                seed=meta["seeds"][i],
                terminated=meta["terminated"][i],
                expert_actions=(
                    labels[a : a + num_steps] if meta["has_expert_actions"][i] else None
                ),
            )
        )
        o += num_steps + 1
        a += num_steps
    return episodes
