"""Task families with contexts, experts, temporal windows and rollouts."""

# Importing the domain modules registers their domains and Gymnasium ids: HalfCheetah and Swimmer
# (unsure/*-v5), Furuta (unsure/Furuta-v1) and SlidingBlock (unsure/SlidingBlock-v0).
import envs.furuta
import envs.mujoco_domains
import envs.sliding_block  # noqa: F401
from envs.contexts import Context, ContextFamily
from envs.demonstrations import (
    collect_demonstrations,
    export_minari_dataset,
    load_episodes_parquet,
    save_episodes_parquet,
)
from envs.episodes import Episode, load_episodes, save_episodes
from envs.rollouts import ExpertPolicy, RolloutResult, rollout
from envs.windows import (
    TemporalWindowWrapper,
    WindowBuffer,
    WindowConfig,
    WindowDataset,
    build_window_dataset,
    compute_window_dim,
)

__all__ = [
    "Context",
    "ContextFamily",
    "Episode",
    "ExpertPolicy",
    "RolloutResult",
    "TemporalWindowWrapper",
    "WindowBuffer",
    "WindowConfig",
    "WindowDataset",
    "build_window_dataset",
    "collect_demonstrations",
    "compute_window_dim",
    "export_minari_dataset",
    "load_episodes",
    "load_episodes_parquet",
    "rollout",
    "save_episodes",
    "save_episodes_parquet",
]
