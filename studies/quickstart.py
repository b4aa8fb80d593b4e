"""The README's first command: fit every policy family on a small demonstration set and show
its predictive uncertainty in and out of the data.

Demonstrations: the original code's sliding-block training set (36 LQR episodes from the 6 x 6
start grid, 720 windows of size 2) at block mass 65. Every policy family is fitted on it with a
quick budget, then rolled out (its predictive mean acting, seeded episodes) at mass 65 (the
training context) and at masses the data never saw. For each policy and context it prints the mean
epistemic uncertainty sigma_t relative to the training context's, and the episode cost relative
to the optimal cost (the finite-horizon LQR of each mass, exactly optimal for the 20-step episode,
so every ratio is >= 1; the demonstrator is the original's infinite-horizon LQR); ``--out`` writes
the tidy table (absolute values, fit times) as CSV.

Run: ``python -m studies.quickstart [--seed N] [--num-episodes N] [--out results.csv]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import torch

import inference  # noqa: F401  (registers every fitting routine)
from envs.atomic import atomic_write
from envs.demonstrations import collect_demonstrations
from envs.domains import get_domain
from envs.rollouts import ExpertPolicy, rollout
from envs.windows import WindowConfig, build_window_dataset
from inference.ensemble import DeepEnsembleFitConfig
from inference.fit import fit
from inference.gp import ExactGPFitConfig, SparseGPFitConfig
from inference.svi import SVIConfig
from lfd.active import make_policy_fn, mean_reward_by_context
from models import (
    BBBConfig,
    BBBPolicy,
    DeepEnsembleConfig,
    DeepEnsemblePolicy,
    ExactGPPolicy,
    MCDropoutConfig,
    MCDropoutPolicy,
    SparseGPConfig,
    SparseGPPolicy,
    Thakur2019Config,
    Thakur2019Policy,
    seed_everything,
)

TRAIN_MASS = 65.0
EVAL_MASSES = (65.0, 60.0, 30.0, 10.0, 5.0, 100.0)
WINDOW = WindowConfig(size=2)


def quick_policies() -> dict[str, tuple[Callable[[int, int], Any], Any]]:
    """Each family with a fit budget of seconds (the studies use the full budgets)."""
    bnn = {"hidden_sizes": (50, 50)}
    svi = SVIConfig(num_epochs=300, batch_size=128)
    return {
        "BBB": (
            lambda d, a: BBBPolicy(
                input_dim=d,
                action_dim=a,
                config=BBBConfig(**bnn, init_scale=1e-3, noise_scale=0.01),
            ),
            svi,
        ),
        "MC-dropout": (
            lambda d, a: MCDropoutPolicy(
                input_dim=d, action_dim=a, config=MCDropoutConfig(**bnn, noise_scale=0.01)
            ),
            svi,
        ),
        "thakur2019 (25 members)": (
            lambda d, a: Thakur2019Policy(input_dim=d, action_dim=a, config=Thakur2019Config()),
            SVIConfig.thakur2019(num_epochs=150),
        ),
        "exact GP": (
            lambda d, a: ExactGPPolicy(input_dim=d, action_dim=a),
            ExactGPFitConfig(max_steps=50),
        ),
        "sparse GP": (
            lambda d, a: SparseGPPolicy(
                input_dim=d, action_dim=a, config=SparseGPConfig(num_inducing=64)
            ),
            SparseGPFitConfig(num_steps=400, batch_size=256),
        ),
        "deep ensemble": (
            lambda d, a: DeepEnsemblePolicy(
                input_dim=d, action_dim=a, config=DeepEnsembleConfig(num_members=5)
            ),
            DeepEnsembleFitConfig(num_steps=2000),
        ),
    }


def run_quickstart(
    *, seed: int = 0, num_episodes: int = 6, families: Sequence[str] | None = None
) -> pd.DataFrame:
    """Fit each family at mass 65 and evaluate its uncertainty and reward at every mass.

    Returns:
        One row per (policy, mass): mean sigma_t, its ratio to the training mass, mean reward,
        the optimal (finite-horizon LQR) mean reward, fit time.
    """
    seed_everything(seed)
    domain = get_domain("SlidingBlock")
    train = domain.family.make_context(mass=TRAIN_MASS)
    contexts = [domain.family.make_context(mass=m) for m in EVAL_MASSES]
    demos = collect_demonstrations(
        domain, train, None, None, seed, initial_states="thakur2019-grid"
    )
    data = build_window_dataset(demos, WINDOW)
    # The reference is the exact optimum of the 20-step episode (time-varying finite-horizon
    # gains): the infinite-horizon demonstrator is beaten by a learned policy at some masses.
    optimal = ExpertPolicy({c: domain.make_expert(c, gains="finite_horizon") for c in contexts})
    optimal_rewards = mean_reward_by_context(
        rollout(domain, contexts, optimal, num_episodes=num_episodes, seed=seed + 1, window=WINDOW)
    )
    policies = quick_policies()
    unknown = sorted(set(families or ()) - set(policies))
    if unknown:
        raise ValueError(f"unknown policy families {unknown}; choose from {sorted(policies)}")
    rows = []
    for name in families or policies:
        make, fit_config = policies[name]
        policy = make(data.inputs.shape[1], data.targets.shape[1])
        start = time.perf_counter()
        fit(policy, data.inputs, data.targets, config=fit_config, seed=seed, progress=False)
        fit_time = time.perf_counter() - start
        act = make_policy_fn(policy.controller(num_samples=50, seed=seed), "epistemic")
        result = rollout(
            domain, contexts, act, num_episodes=num_episodes, seed=seed + 1, window=WINDOW
        )
        rewards = mean_reward_by_context(result)
        sigma = result.uncertainty_means
        in_data = float(sigma[result.context_ids == train.id].mean())
        for context in contexts:
            mean_sigma = float(sigma[result.context_ids == context.id].mean())
            rows.append(
                {
                    "policy": name,
                    "mass": context["mass"],
                    "in_training_data": context == train,
                    "mean_sigma": mean_sigma,
                    "sigma_ratio_to_training": mean_sigma / in_data,
                    "mean_reward": rewards[context.id],
                    "optimal_mean_reward": optimal_rewards[context.id],
                    "fit_time_s": fit_time,
                }
            )
        print(f"  fitted {name} in {fit_time:.1f} s", file=sys.stderr, flush=True)
    return pd.DataFrame(rows)


def format_summary(table: pd.DataFrame) -> str:
    """Two policy x mass tables: sigma_t relative to the training mass, and cost relative to the
    optimal cost (the sliding block's rewards are negative costs, so 1.00 is optimal)."""
    table = table.assign(cost_ratio=table["mean_reward"] / table["optimal_mean_reward"])
    order = list(dict.fromkeys(table["policy"]))
    parts = []
    for column, title in (
        ("sigma_ratio_to_training", "mean sigma_t / mean sigma_t at the training mass"),
        ("cost_ratio", "episode cost / the optimal cost (finite-horizon LQR)"),
    ):
        pivot = table.pivot(index="policy", columns="mass", values=column).loc[order]
        pivot.columns = [f"m={m:g}" for m in pivot.columns]
        parts.append(f"{title}:\n{pivot.to_string(float_format=lambda v: f'{v:.2f}')}")
    return "\n\n".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-episodes", type=int, default=6)
    parser.add_argument("--families", nargs="*", default=None)
    parser.add_argument("--out", type=Path, default=None, help="also write the table as CSV")
    args = parser.parse_args(argv)
    if args.seed < 0 or args.num_episodes < 1:
        parser.error("--seed must be >= 0 and --num-episodes >= 1")
    torch.set_num_threads(1)
    print(
        f"Sliding block: fitting every policy on 720 LQR windows at mass {TRAIN_MASS:g}, then "
        f"acting at masses {', '.join(f'{m:g}' for m in EVAL_MASSES)}",
        file=sys.stderr,
    )
    try:
        table = run_quickstart(
            seed=args.seed, num_episodes=args.num_episodes, families=args.families
        )
    except ValueError as err:
        parser.error(str(err))
    print(format_summary(table))
    if args.out is not None:
        atomic_write(args.out, lambda tmp: table.to_csv(tmp, index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
