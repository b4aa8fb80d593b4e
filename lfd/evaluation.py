"""A policy acting in the envs, and evaluating it: the paper's r_d and sigma_d.

:func:`make_policy_fn` adapts a policy's controller to the plain callable the rollouts take;
:func:`evaluate_policy` runs seeded episodes of many contexts in one batch;
:func:`evaluate_random_actions` is the paper's "random" baseline (which never requests);
:func:`mean_reward_by_context` and :func:`summed_mean_reward` summarise an evaluation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from checks import check_choice, check_seed
from envs.contexts import Context
from envs.domains import Domain
from envs.rollouts import RolloutResult, rollout
from envs.windows import WindowConfig
from lfd.config import UncertaintyKind
from models.protocol import Controller

__all__ = [
    "evaluate_policy",
    "evaluate_random_actions",
    "make_policy_fn",
    "mean_reward_by_context",
    "summed_mean_reward",
]


def make_policy_fn(
    controller: Controller, uncertainty: UncertaintyKind = "total"
) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Adapt a policy's controller to the plain callable the env rollouts take.

    The callable maps `B x D` windows (NumPy) to actions (the predictive mean) and the per-dim
    std of the chosen kind, both `B x A` float64.
    """
    check_choice("make_policy_fn", "uncertainty", uncertainty, ("total", "epistemic"))

    def act(windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            pd = controller(torch.from_numpy(np.asarray(windows, dtype=np.float64)))
        std = pd.std if uncertainty == "total" else pd.epistemic_std
        if std is None:
            raise ValueError("the policy's controller reports no epistemic_std")
        return pd.mean.double().numpy(), std.double().numpy()

    return act


def evaluate_policy(
    domain: Domain,
    policy_fn: Callable[[np.ndarray], Any],
    contexts: Sequence[Context],
    *,
    num_episodes: int,
    seed: int,
    window: WindowConfig,
    horizon: int | None = None,
    env_options: dict[str, Any] | None = None,
) -> RolloutResult:
    """Run ``num_episodes`` seeded episodes per context, all in one batch.

    The result's ``total_rewards`` are the paper's r_d and ``uncertainty_sums`` its sigma_d;
    ``uncertainty`` holds the per-step traces for offline replay.
    """
    return rollout(
        domain,
        list(contexts),
        policy_fn,
        num_episodes=num_episodes,
        seed=seed,
        window=window,
        horizon=horizon,
        env_options=env_options,
    )


def evaluate_random_actions(
    domain: Domain,
    contexts: Sequence[Context],
    *,
    num_episodes: int,
    seed: int,
    window: WindowConfig,
    horizon: int | None = None,
    env_options: dict[str, Any] | None = None,
) -> RolloutResult:
    """The paper's "random" baseline: uniform random actions in the env's action space."""
    check_seed(seed, "evaluate_random_actions")
    env = domain.make_env(contexts[0], **(env_options or {}))
    low, high = env.action_space.low, env.action_space.high
    env.close()
    rng = np.random.default_rng(seed)

    def act(windows: np.ndarray) -> np.ndarray:
        return rng.uniform(low, high, size=(windows.shape[0], low.shape[0]))

    return evaluate_policy(
        domain,
        act,
        contexts,
        num_episodes=num_episodes,
        seed=seed,
        window=window,
        horizon=horizon,
        env_options=env_options,
    )


def mean_reward_by_context(result: RolloutResult) -> dict[str, float]:
    """Mean episodic reward per context of an evaluation, in the order the contexts were given."""
    rewards = result.total_rewards
    return {
        cid: float(rewards[result.context_ids == cid].mean())
        for cid in dict.fromkeys(result.context_ids.tolist())
    }


def summed_mean_reward(result: RolloutResult) -> float:
    """Sum over contexts of the mean episodic reward (the paper's cumulative reward, Fig. 4/5)."""
    return float(sum(mean_reward_by_context(result).values()))
