"""Expert demonstrations: collection, Parquet storage and export to Minari.

:func:`collect_demonstrations` rolls an expert out in one context with the batched env and returns
:class:`~envs.episodes.Episode` objects. They can be stored as ``.npz``
(:func:`envs.episodes.save_episodes`) or as Parquet (:func:`save_episodes_parquet`: one row per
observation, readable by any Arrow tool; written with pyarrow directly, since ``envs`` does not
import pandas) and exported as a Minari dataset (:func:`export_minari_dataset`). Nothing is pickled.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from checks import check_number
from envs.atomic import atomic_write
from envs.contexts import Context
from envs.domains import Domain, Expert
from envs.episodes import Episode
from envs.errors import LoadError
from envs.rollouts import ExpertPolicy, rollout

__all__ = [
    "collect_demonstrations",
    "export_minari_dataset",
    "load_episodes_parquet",
    "save_episodes_parquet",
]

_PARQUET_FORMAT = "unsure.episodes"
_PARQUET_VERSION = 2


def collect_demonstrations(
    domain: Domain,
    context: Context,
    expert: Expert | None = None,
    num_episodes: int | None = None,
    seed: int = 0,
    *,
    initial_states: np.ndarray | str | None = None,
    horizon: int | None = None,
    action_noise: float = 0.0,
    **env_options: Any,
) -> list[Episode]:
    """Episodes of ``expert`` (default: ``domain.make_expert(context)``) in ``context``.

    All episodes run together in one batched env (see :func:`envs.rollouts.rollout`, whose seeding
    they share).

    Args:
        domain: the domain.
        context: the context to demonstrate.
        expert: the demonstrator; built by the domain (with ``env_options``) if ``None``.
        num_episodes: how many episodes; defaults to the number of ``initial_states``.
        seed: derives the episodes' reset seeds.
        initial_states: explicit start states `N x S`, or the name of a set the domain provides
            (``"thakur2019-grid"``: the sliding block's 6 x 6 grid of ``x, v`` in
            ``linspace(-5, 5, 6)``; ``"thakur2019-validation"``: its 6 validation starts).
        horizon: episode length (default: the domain's).
        action_noise: standard deviation of Gaussian noise added to the expert's (normalised)
            actions before they are executed, clipped to the action space (DART, Laskey et al.
            2017: the demonstrations then visit the states a slightly wrong learner reaches, and
            each episode records the noise-free ``expert_actions`` as labels). 0: clean
            demonstrations, as in the paper. The noise is seeded by ``seed``.
        **env_options: options of the domain's envs (and of the default expert).

    Returns:
        ``num_episodes`` episodes with observations, actions, rewards, the context id and the seed.
    """
    if isinstance(initial_states, str):
        named = getattr(domain, "get_initial_states", None)
        if named is None:
            raise ValueError(f"collect_demonstrations: {domain.name} has no named initial states")
        initial_states = named(initial_states)
    if initial_states is not None:
        initial_states = np.asarray(initial_states, dtype=np.float64)
        if initial_states.ndim != 2:
            raise ValueError(
                f"collect_demonstrations: initial_states must be N x S, got {initial_states.shape}"
            )
        if num_episodes is None:
            num_episodes = initial_states.shape[0]
        elif num_episodes != initial_states.shape[0]:
            raise ValueError(
                f"collect_demonstrations: num_episodes={num_episodes} but "
                f"{initial_states.shape[0]} initial states"
            )
    if num_episodes is None:
        raise ValueError("collect_demonstrations: give num_episodes (or initial_states)")
    context = domain.family.resolve(context)
    if expert is None:
        options = dict(env_options)
        if horizon is not None:
            options["horizon"] = horizon
        expert = domain.make_expert(context, **options)
    check_number("collect_demonstrations", "action_noise", action_noise, minimum=0)
    acting: Expert = expert
    if action_noise > 0:
        env = domain.make_env(context, **env_options)
        low, high = env.action_space.low, env.action_space.high
        env.close()
        # Its own stream: spawn keys below 2**30 are the episodes' reset seeds.
        rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(1 << 30,)))
        acting = _NoiseInjectedExpert(expert, float(action_noise), low, high, rng)
    result = rollout(
        domain,
        [context],
        ExpertPolicy(acting),
        num_episodes=num_episodes,
        seed=seed,
        window=1,
        horizon=horizon,
        env_options=env_options,
        initial_states=initial_states,
    )
    episodes = result.episodes()
    if isinstance(acting, _NoiseInjectedExpert):
        labels = np.stack(acting.labels, axis=1)  # B x T x A
        episodes = [
            replace(ep, expert_actions=labels[b, : ep.num_steps]) for b, ep in enumerate(episodes)
        ]
    return episodes


class _NoiseInjectedExpert:
    """Executes ``clip(expert + noise)`` and remembers the noise-free actions (the labels)."""

    def __init__(
        self,
        expert: Expert,
        noise_std: float,
        low: np.ndarray,
        high: np.ndarray,
        rng: np.random.Generator,
    ) -> None:
        self.context = expert.context
        self._expert, self._noise_std = expert, noise_std
        self._low, self._high, self._rng = low, high, rng
        self.labels: list[np.ndarray] = []

    def __call__(self, observations: np.ndarray, *, step: int) -> np.ndarray:
        clean = np.asarray(self._expert(observations, step=step), dtype=np.float64)
        self.labels.append(clean)
        noise = self._noise_std * self._rng.standard_normal(clean.shape)
        return np.clip(clean + noise, self._low, self._high)


# -- Parquet ------------------------------------------------------------------------------------
def save_episodes_parquet(episodes: Sequence[Episode], path: str | os.PathLike) -> Path:
    """Write episodes to one Parquet file atomically.

    Layout: one row per observation (``T + 1`` per episode) with columns ``episode, step,
    context_id, seed, terminated, observation_<i>, action_<j>, expert_action_<j>, reward``; the
    actions and reward of an episode's final row are null, and ``expert_action_<j>`` equals
    ``action_<j>`` for episodes without separate expert labels. The schema metadata records the
    format, the dimensions and which episodes have expert labels.
    """
    path = Path(path)
    if path.suffix != ".parquet":
        raise ValueError(f"save_episodes_parquet: path must end in .parquet, got {path}")
    episodes = list(episodes)
    if not episodes:
        raise ValueError("save_episodes_parquet: no episodes to save")
    obs_dim, act_dim = episodes[0].observations.shape[1], episodes[0].actions.shape[1]
    for i, ep in enumerate(episodes):
        if ep.observations.shape[1] != obs_dim or ep.actions.shape[1] != act_dim:
            raise ValueError(f"save_episodes_parquet: episode {i} has different dimensions")
    lengths = np.array([ep.num_steps + 1 for ep in episodes])
    observations = np.concatenate([ep.observations for ep in episodes])
    # Actions and rewards padded with a NaN row per episode, stored as nulls.
    actions = np.concatenate(
        [np.vstack([ep.actions, np.full((1, act_dim), np.nan)]) for ep in episodes]
    )
    labels = np.concatenate(
        [np.vstack([ep.targets, np.full((1, act_dim), np.nan)]) for ep in episodes]
    )
    rewards = np.concatenate([np.append(ep.rewards, np.nan) for ep in episodes])
    final = np.concatenate([np.arange(n) == n - 1 for n in lengths])
    columns: dict[str, pa.Array] = {
        "episode": pa.array(np.repeat(np.arange(len(episodes)), lengths), type=pa.int64()),
        "step": pa.array(np.concatenate([np.arange(n) for n in lengths]), type=pa.int64()),
        "context_id": pa.array(
            np.repeat([ep.context_id for ep in episodes], lengths).tolist(), type=pa.string()
        ),
        "seed": pa.array(
            np.repeat([ep.seed for ep in episodes], lengths).tolist(), type=pa.int64()
        ),
        "terminated": pa.array(np.repeat([ep.terminated for ep in episodes], lengths)),
    }
    for i in range(obs_dim):
        columns[f"observation_{i}"] = pa.array(observations[:, i], type=pa.float64())
    for j in range(act_dim):
        columns[f"action_{j}"] = pa.array(actions[:, j], type=pa.float64(), mask=final)
    for j in range(act_dim):
        columns[f"expert_action_{j}"] = pa.array(labels[:, j], type=pa.float64(), mask=final)
    columns["reward"] = pa.array(rewards, type=pa.float64(), mask=final)
    metadata = {
        "format": _PARQUET_FORMAT,
        "format_version": _PARQUET_VERSION,
        "observation_dim": obs_dim,
        "action_dim": act_dim,
        "has_expert_actions": [ep.expert_actions is not None for ep in episodes],
    }
    table = pa.table(columns).replace_schema_metadata({"unsure": json.dumps(metadata)})
    return atomic_write(path, lambda tmp: pq.write_table(table, tmp))


def load_episodes_parquet(path: str | os.PathLike) -> list[Episode]:
    """Read episodes written by :func:`save_episodes_parquet`.

    The schema and its metadata are checked (from the file's footer) before any row is read.

    Raises:
        envs.errors.LoadError: ``path`` is missing, not Parquet, not an episode file of this
            format, or damaged (truncated pages, wrong or missing columns or column types,
            invalid metadata, episode or step numbers out of order, NaN or inf where values
            belong). The message names the file and what is wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise LoadError("load_episodes_parquet", path, "is missing (no such file)")
    try:
        parquet = pq.ParquetFile(path)
        schema = parquet.schema_arrow
    except (pa.ArrowException, OSError, ValueError) as err:
        raise LoadError(
            "load_episodes_parquet",
            path,
            f"is not a readable Parquet file ({type(err).__name__}: {err})",
        ) from err
    meta = _parquet_meta(path, schema)
    obs_dim, act_dim = meta["observation_dim"], meta["action_dim"]
    expected = _parquet_columns(obs_dim, act_dim)
    found = [(field.name, field.type) for field in schema]
    if found != expected:
        wrong = sorted({name for name, _ in found} ^ {name for name, _ in expected})
        wrong = wrong or [n for (n, t), (_, u) in zip(found, expected, strict=False) if t != u]
        raise LoadError(
            "load_episodes_parquet",
            path,
            f"does not have the columns of {obs_dim}-D observations and {act_dim}-D actions in "
            f"order with their types (differences at {wrong[:10]})",
        )
    try:
        table = parquet.read()
    except (pa.ArrowException, OSError, ValueError) as err:
        raise LoadError(
            "load_episodes_parquet",
            path,
            f"has unreadable rows ({type(err).__name__}: {err})",
        ) from err
    for name in ("episode", "step", "context_id", "terminated"):
        if table.column(name).null_count:
            raise LoadError("load_episodes_parquet", path, f"has nulls in column {name!r}")
    if table.num_rows == 0:
        raise LoadError("load_episodes_parquet", path, "has no rows")
    episode = table.column("episode").to_numpy()
    step = table.column("step").to_numpy()
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    ends = np.r_[starts[1:], len(episode)]
    num_episodes = len(meta["has_expert_actions"])
    if len(starts) != num_episodes or not np.array_equal(episode[starts], np.arange(len(starts))):
        raise LoadError(
            "load_episodes_parquet",
            path,
            f"does not hold episodes 0..{num_episodes - 1} in order, one block of rows each, as "
            "its metadata lists",
        )
    counts = np.concatenate([np.arange(e - s) for s, e in zip(starts, ends, strict=True)])
    if not np.array_equal(step, counts):
        raise LoadError(
            "load_episodes_parquet", path, "has steps that do not count 0, 1, ... in each episode"
        )

    def floats(name: str) -> np.ndarray:  # nulls (the final rows) become NaN
        return table.column(name).to_numpy(zero_copy_only=False).astype(np.float64)

    observations = np.stack([floats(f"observation_{i}") for i in range(obs_dim)], axis=1)
    actions = np.stack([floats(f"action_{j}") for j in range(act_dim)], axis=1)
    labels = np.stack([floats(f"expert_action_{j}") for j in range(act_dim)], axis=1)
    rewards = floats("reward")
    context_ids = table.column("context_id").to_pylist()
    seeds = table.column("seed").to_pylist()
    terminated = table.column("terminated").to_pylist()
    episodes = []
    for i, (s, e) in enumerate(zip(starts, ends, strict=True)):
        try:
            episodes.append(
                Episode(
                    observations=observations[s:e],
                    actions=actions[s : e - 1],
                    rewards=rewards[s : e - 1],
                    context_id=context_ids[s],
                    seed=seeds[s],
                    terminated=terminated[s],
                    expert_actions=labels[s : e - 1] if meta["has_expert_actions"][i] else None,
                )
            )
        except ValueError as err:
            raise LoadError(
                "load_episodes_parquet", path, f"has an invalid episode {i} ({err})"
            ) from err
    return episodes


_PARQUET_META_KEYS = {"format", "format_version", "observation_dim", "action_dim"}


def _parquet_meta(path: Path, schema: pa.Schema) -> dict[str, Any]:
    """The schema's ``unsure`` metadata, checked: format, version, dimensions, expert flags."""
    raw = (schema.metadata or {}).get(b"unsure")
    if raw is None:
        raise LoadError("load_episodes_parquet", path, "is not an unsure episode file")
    try:
        meta = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        problem = f"has invalid metadata JSON ({err})"
        raise LoadError("load_episodes_parquet", path, problem) from err
    keys = _PARQUET_META_KEYS | {"has_expert_actions"}
    if not isinstance(meta, dict) or set(meta) != keys:
        found = sorted(meta) if isinstance(meta, dict) else type(meta).__name__
        raise LoadError(
            "load_episodes_parquet", path, f"has metadata {found}, expected the keys {sorted(keys)}"
        )
    if meta["format"] != _PARQUET_FORMAT or meta["format_version"] != _PARQUET_VERSION:
        raise LoadError(
            "load_episodes_parquet",
            path,
            f"has unsupported format {meta['format']!r} version {meta['format_version']!r} "
            f"(expected {_PARQUET_FORMAT!r} version {_PARQUET_VERSION})",
        )
    # A dimension larger than the schema's column count cannot be right: refused before any
    # loop over the columns it names.
    for key in ("observation_dim", "action_dim"):
        value = meta[key]
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= len(schema):
            raise LoadError(
                "load_episodes_parquet",
                path,
                f"has metadata {key} {value!r}, not an integer in [1, {len(schema)}] (its number "
                "of columns)",
            )
    flags = meta["has_expert_actions"]
    if not isinstance(flags, list) or not all(isinstance(v, bool) for v in flags):
        raise LoadError(
            "load_episodes_parquet", path, "has metadata has_expert_actions that are not all bools"
        )
    return meta


def _parquet_columns(obs_dim: int, act_dim: int) -> list[tuple[str, pa.DataType]]:
    """The columns save_episodes_parquet writes, in order, with their Arrow types."""
    return [
        ("episode", pa.int64()),
        ("step", pa.int64()),
        ("context_id", pa.string()),
        ("seed", pa.int64()),
        ("terminated", pa.bool_()),
        *((f"observation_{i}", pa.float64()) for i in range(obs_dim)),
        *((f"action_{j}", pa.float64()) for j in range(act_dim)),
        *((f"expert_action_{j}", pa.float64()) for j in range(act_dim)),
        ("reward", pa.float64()),
    ]


# -- Minari -------------------------------------------------------------------------------------
def export_minari_dataset(
    episodes: Sequence[Episode],
    directory: str | os.PathLike,
    dataset_id: str,
    *,
    domain: Domain,
    context: Context,
    env_options: Mapping[str, Any] | None = None,
    author: str = "unsure",
    description: str | None = None,
    algorithm_name: str = "expert",
) -> Any:
    """Write episodes of one context as a Minari dataset under ``directory``.

    The dataset goes to ``directory / dataset_id / "data"``, Minari's own layout, so with
    ``MINARI_DATASETS_PATH=directory`` ``minari.load_dataset(dataset_id)`` finds it; nothing is
    written to the user's home directory. The env spec is that of ``domain.make_env(context,
    **env_options)``: it stores the context's parameters (:class:`envs.specs.ContextSpecMixin`)
    and the options, so ``dataset.recover_environment()`` rebuilds the env of that context.

    Args:
        episodes: episodes recorded in ``context`` (all of them).
        directory: root directory for datasets.
        dataset_id: Minari id, e.g. ``"unsure/sliding-block-mass65/expert-v0"``.
        domain: the domain the episodes come from.
        context: their context (any form of :func:`envs.contexts.resolve_context`).
        env_options: the env options they were recorded with (the domain's options).
        author: dataset author.
        description: free text (default: names the context).
        algorithm_name: how the episodes were produced.

    Returns:
        The ``minari.MinariDataset``.
    """
    import minari  # optional dependency ("datasets" extra): imported only here
    from minari.data_collector.episode_buffer import EpisodeBuffer
    from minari.dataset.minari_storage import MinariStorage

    episodes = list(episodes)
    if not episodes:
        raise ValueError("export_minari_dataset: no episodes to export")
    context = domain.family.resolve(context)
    others = sorted({ep.context_id for ep in episodes} - {context.id})
    if others:
        raise ValueError(
            f"export_minari_dataset: every episode must come from {context.id}; also got {others}"
        )
    env = domain.make_env(context, **dict(env_options or {}))
    try:
        env_spec = env.spec
        observation_space, action_space = env.observation_space, env.action_space
    finally:
        env.close()
    data_path = Path(directory) / dataset_id / "data"
    if data_path.exists():
        raise ValueError(f"export_minari_dataset: {data_path} already exists")
    data_path.mkdir(parents=True)
    storage = MinariStorage.new(
        data_path,
        observation_space=observation_space,
        action_space=action_space,
        env_spec=env_spec,
    )
    storage.update_metadata(
        {
            "dataset_id": dataset_id,
            "minari_version": minari.__version__,
            "author": {author},
            "algorithm_name": algorithm_name,
            "description": description or f"{domain.name} demonstrations in context {context.id}",
        }
    )
    buffers = []
    for ep in episodes:
        truncations = np.zeros(ep.num_steps, dtype=bool)
        terminations = np.zeros(ep.num_steps, dtype=bool)
        if ep.num_steps:
            terminations[-1] = ep.terminated
            truncations[-1] = not ep.terminated
        buffers.append(
            EpisodeBuffer(
                seed=ep.seed,
                observations=ep.observations,
                actions=ep.actions,
                rewards=ep.rewards,
                terminations=terminations,
                truncations=truncations,
                # Noise-injected demonstrations keep their labels next to the executed actions.
                infos={} if ep.expert_actions is None else {"expert_action": ep.expert_actions},
            )
        )
    storage.update_episodes(buffers)
    return minari.MinariDataset(data_path)
