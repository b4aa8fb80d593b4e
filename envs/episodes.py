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
import math
import os
import zipfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from envs.atomic import atomic_write
from envs.errors import LoadError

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
    """Read episodes written by :func:`save_episodes` (nothing is unpickled).

    Every array's header is checked against the size the file holds for it before the array is
    read, so a damaged header cannot make the loader allocate more than the file's own size.

    Raises:
        envs.errors.LoadError: ``path`` is missing or not an episode file of this version, or it
            is damaged (truncated, not a zip, missing or extra arrays, wrong dtypes or shapes,
            lengths that do not add up, invalid metadata, NaN or inf). The message names the
            file and what is wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise LoadError("load_episodes", path, "is missing (no such file)")
    try:
        arrays = _read_npz_arrays(path)
    except LoadError:
        raise
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error, ValueError, KeyError) as err:
        raise LoadError(
            "load_episodes", path, f"is not a readable .npz file ({type(err).__name__}: {err})"
        ) from err
    meta = _parse_meta(path, arrays["meta_json"])
    obs, act, rew, labels = (
        arrays[name] for name in ("observations", "actions", "rewards", "expert_actions")
    )
    lengths = arrays["num_steps"]
    num_episodes = len(lengths)
    if obs.ndim != 2 or act.ndim != 2 or rew.ndim != 1 or lengths.ndim != 1:
        raise LoadError(
            "load_episodes",
            path,
            "has arrays of the wrong rank: observations, actions, rewards and num_steps must be "
            f"2-, 2-, 1- and 1-D, got shapes {obs.shape}, {act.shape}, {rew.shape}, "
            f"{lengths.shape}",
        )
    if labels.shape != act.shape:
        raise LoadError(
            "load_episodes",
            path,
            f"has expert_actions of shape {labels.shape}, the actions' is {act.shape}",
        )
    if num_episodes == 0 or (lengths < 0).any():
        raise LoadError(
            "load_episodes", path, f"has invalid episode lengths {lengths.tolist()[:10]}"
        )
    total = sum(lengths.tolist())  # Python ints: a damaged length cannot overflow the sum
    if act.shape[0] != total or rew.shape[0] != total or obs.shape[0] != total + num_episodes:
        raise LoadError(
            "load_episodes",
            path,
            f"has {num_episodes} episodes of {total} steps in all, which need {total} actions "
            f"and rewards and {total + num_episodes} observations; got {act.shape[0]}, "
            f"{rew.shape[0]} and {obs.shape[0]}",
        )
    for key in _META_KEYS[1:]:
        if len(meta[key]) != num_episodes:
            raise LoadError(
                "load_episodes",
                path,
                f"lists {len(meta[key])} {key} for {num_episodes} episodes",
            )
    episodes = []
    o = a = 0
    for i, num_steps in enumerate(lengths.tolist()):
        try:
            episode = Episode(
                observations=obs[o : o + num_steps + 1],
                actions=act[a : a + num_steps],
                rewards=rew[a : a + num_steps],
                context_id=meta["context_ids"][i],
                seed=meta["seeds"][i],
                terminated=meta["terminated"][i],
                expert_actions=labels[a : a + num_steps] if meta["has_expert_actions"][i] else None,
            )
        except ValueError as err:
            raise LoadError("load_episodes", path, f"has an invalid episode {i} ({err})") from err
        episodes.append(episode)
        o += num_steps + 1
        a += num_steps
    return episodes


# What save_episodes writes: each array's name and dtype (nothing else is accepted).
_ARRAYS = {
    "observations": np.dtype(np.float64),
    "actions": np.dtype(np.float64),
    "rewards": np.dtype(np.float64),
    "expert_actions": np.dtype(np.float64),
    "num_steps": np.dtype(np.int64),
    "meta_json": np.dtype(np.uint8),
}
_META_KEYS = ("format_version", "context_ids", "seeds", "terminated", "has_expert_actions")


def _read_npz_arrays(path: Path) -> dict[str, np.ndarray]:
    """The arrays of an episode ``.npz``, each header checked before its data is read."""
    with zipfile.ZipFile(path) as archive:
        members = {info.filename: info for info in archive.infolist()}
        expected = {f"{name}.npy" for name in _ARRAYS}
        if set(members) != expected:
            missing = sorted(expected - set(members))
            extra = sorted(set(members) - expected)
            raise LoadError(
                "load_episodes",
                path,
                f"is not an episode file (missing arrays {missing}, unexpected {extra})",
            )
        arrays = {}
        for name, dtype in _ARRAYS.items():
            info = members[f"{name}.npy"]
            with archive.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, _, stored = np.lib.format.read_array_header_1_0(fh)
                elif version == (2, 0):
                    shape, _, stored = np.lib.format.read_array_header_2_0(fh)
                else:  # save_episodes writes 1.0 (2.0 only for headers over 64 KiB)
                    raise LoadError("load_episodes", path, f"has {name} in .npy version {version}")
            if stored != dtype:
                raise LoadError(
                    "load_episodes", path, f"stores {name} as {stored}, expected {dtype}"
                )
            if math.prod(shape) * dtype.itemsize > info.file_size:
                raise LoadError(
                    "load_episodes",
                    path,
                    f"declares {name} of shape {shape}, more than its {info.file_size} bytes hold",
                )
            with archive.open(info) as fh:
                arrays[name] = np.lib.format.read_array(fh, allow_pickle=False)
    return arrays


def _parse_meta(path: Path, raw: np.ndarray) -> dict[str, Any]:
    """The metadata JSON: an object with exactly the keys save_episodes writes, of their types."""
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise LoadError("load_episodes", path, f"has invalid metadata JSON ({err})") from err
    if not isinstance(meta, dict) or set(meta) != set(_META_KEYS):
        keys = sorted(meta) if isinstance(meta, dict) else type(meta).__name__
        raise LoadError(
            "load_episodes", path, f"has metadata {keys}, expected the keys {list(_META_KEYS)}"
        )
    if meta["format_version"] != _FORMAT_VERSION or isinstance(meta["format_version"], bool):
        raise LoadError(
            "load_episodes",
            path,
            f"has unsupported format version {meta['format_version']!r} (expected "
            f"{_FORMAT_VERSION})",
        )
    kinds = {
        "context_ids": (lambda v: isinstance(v, str), "strings"),
        "seeds": (lambda v: v is None or (isinstance(v, int) and not isinstance(v, bool)), "ints"),
        "terminated": (lambda v: isinstance(v, bool), "bools"),
        "has_expert_actions": (lambda v: isinstance(v, bool), "bools"),
    }
    for key, (valid, what) in kinds.items():
        values = meta[key]
        if not isinstance(values, list) or not all(valid(v) for v in values):
            raise LoadError("load_episodes", path, f"has metadata {key} that are not all {what}")
    return meta
