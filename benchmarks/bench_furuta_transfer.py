"""Context structure of the Furuta family: how a policy for one tip weight does on the others.

Two measurements over the listed contexts of ``unsure/Furuta-v1`` (not a timed test):

1. Expert transfer: the expert *built for* context ``i`` (its LQR gains and computed-torque model)
   run on context ``j``; success rate (``|alpha| < 0.2 rad`` over the last 2 s) and mean reward.
   The diagonal is each context's own expert.
2. BBB transfer: a BBB policy imitating the expert of one training context from DART
   demonstrations (noise-injected execution, clean expert labels; window 2, tip mass hidden) is
   evaluated with its predictive mean on every listed context: success rate, mean episode reward
   and mean ``sigma_t`` (epistemic std, the quantity the detector of ``lfd`` watches).

Run (the defaults are what ``benchmarks/results/furuta_transfer.json`` holds, with the run's wall
time):

    nice -n 5 .venv/bin/python -m benchmarks.bench_furuta_transfer
    nice -n 5 .venv/bin/python -m benchmarks.bench_furuta_transfer --train 0 6 --action-noise 0.5

It prints the tables and writes JSON (``benchmarks/results/furuta_transfer.json`` by default).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from checks.cli import (
    CommandParser,
    exit_quietly_on_interrupt,
    integer,
    number,
    output_file,
    refuse_repeats,
    run_command,
    seed,
)

PROG = "python -m benchmarks.bench_furuta_transfer"
# Upper bounds refuse typos that would run for days or exhaust memory (a 10^9-episode run);
# they are far above any setting the benchmarks use.


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: nothing heavy is imported to build or parse it)."""
    parser = CommandParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument(
        "--train", nargs="+", default=["0", "2", "3", "5", "6"], help="context labels, each once"
    )
    parser.add_argument("--num-demos", type=integer(minimum=1, maximum=100_000), default=40)
    # 0.2 of the +-48 V range is about 10 V of noise: enough for the demonstrations to visit the
    # states a slightly wrong learner reaches. Much more noise can leave the heavy-tip policies
    # unable to swing up even on their own context (``--action-noise 0.5`` measures it).
    parser.add_argument(
        "--action-noise",
        type=number(minimum=0.0, maximum=100.0),
        default=0.2,
        help="DART noise std",
    )
    parser.add_argument("--window", type=integer(minimum=1, maximum=100), default=2)
    parser.add_argument(
        "--hidden", type=integer(minimum=1, maximum=4096), nargs="+", default=[128, 128]
    )
    parser.add_argument("--noise-scale", type=number(positive=True), default=0.01)
    parser.add_argument("--epochs", type=integer(minimum=1, maximum=100_000), default=100)
    parser.add_argument("--batch-size", type=integer(minimum=1, maximum=1_000_000), default=256)
    parser.add_argument(
        "--num-samples",
        type=integer(minimum=1, maximum=10_000),
        default=25,
        help="posterior draws",
    )
    parser.add_argument("--num-eval-episodes", type=integer(minimum=1, maximum=100_000), default=8)
    parser.add_argument("--expert-episodes", type=integer(minimum=1, maximum=100_000), default=50)
    parser.add_argument("--seed", type=seed, default=0)
    parser.add_argument(
        "--output",
        type=output_file(".json"),
        default=Path("benchmarks/results/furuta_transfer.json"),
    )
    return parser


def parse_arguments(argv: list[str] | None = None) -> argparse.Namespace:
    """The checked arguments; a malformed invocation exits with status 2 and one line.

    The labels' check imports the Furuta domain (no torch), after parsing.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    refuse_repeats(parser, "--train", args.train)
    from envs.furuta import FurutaDomain

    family = FurutaDomain().family
    for label in args.train:
        try:
            family.get_context(label)
        except (KeyError, ValueError, TypeError, IndexError):
            parser.error(f"argument --train: the Furuta pendulum has no context {label!r}")
    return args


if __name__ == "__main__":
    # --help and malformed arguments are answered before the imports below (torch alone takes
    # seconds): `python -X importtime -m benchmarks.bench_furuta_transfer --help`.
    exit_quietly_on_interrupt(PROG)
    parse_arguments()

# ruff: noqa: E402  (the imports below come after the early parse above, on purpose)
import torch

import envs  # noqa: F401  (registers the domains)
from benchmarks.machine import describe_machine, finish_machine
from benchmarks.timing import write_json
from envs.demonstrations import collect_demonstrations
from envs.furuta import FurutaDomain, compute_swing_up_success
from envs.rollouts import ExpertPolicy, rollout
from envs.windows import WindowConfig, build_window_dataset
from inference.fit import fit
from inference.svi import SVIConfig
from lfd.active import derive_seed, evaluate_policy, make_policy_fn
from models import BBBConfig, BBBPolicy


def measure_expert_transfer(domain: FurutaDomain, num_episodes: int, seed: int) -> dict:
    """Success and mean reward of every context's expert on every listed context."""
    contexts = domain.family.contexts()
    success, reward = [], []
    for context in contexts:
        result = rollout(
            domain,
            contexts,
            ExpertPolicy(domain.make_expert(context)),
            num_episodes=num_episodes,
            seed=seed,
            window=1,
        )
        ok = compute_swing_up_success(result.observations, domain.config)
        success.append(ok.reshape(len(contexts), -1).mean(axis=1).tolist())
        reward.append(result.total_rewards.reshape(len(contexts), -1).mean(axis=1).tolist())
    return {
        "episodes_per_cell": num_episodes,
        "seed": seed,
        "rows_expert_of": [c.label for c in contexts],
        "columns_run_on": [c.label for c in contexts],
        "success_rate": success,
        "mean_reward": reward,
    }


def measure_bbb_transfer(domain: FurutaDomain, train_label: str, args: argparse.Namespace) -> dict:
    """Fit a BBB policy on DART demonstrations of one context; evaluate it on all contexts."""
    contexts = domain.family.contexts()
    by_label = {c.label: c for c in contexts}
    train = by_label[train_label]
    window = WindowConfig(size=args.window)
    start = time.perf_counter()
    episodes = collect_demonstrations(
        domain,
        train,
        None,
        args.num_demos,
        derive_seed(args.seed, "demos", train.id),
        action_noise=args.action_noise,
    )
    dataset = build_window_dataset(episodes, window)
    policy = BBBPolicy(
        input_dim=dataset.inputs.shape[1],
        action_dim=dataset.targets.shape[1],
        config=BBBConfig(
            hidden_sizes=tuple(args.hidden), init_scale=1e-3, noise_scale=args.noise_scale
        ),
    )
    fit_config = SVIConfig(
        num_epochs=args.epochs,
        batch_size=args.batch_size,
        learning_rate=1e-2,
        final_learning_rate=1e-3,
    )
    fit(
        policy,
        dataset.inputs,
        dataset.targets,
        config=fit_config,
        seed=derive_seed(args.seed, "fit", train.id),
        progress=False,
    )
    fit_s = time.perf_counter() - start
    controller = policy.controller(
        num_samples=args.num_samples, seed=derive_seed(args.seed, "controller")
    )
    result = evaluate_policy(
        domain,
        make_policy_fn(controller, "epistemic"),
        contexts,
        num_episodes=args.num_eval_episodes,
        seed=derive_seed(args.seed, "evaluation"),
        window=window,
    )
    ok = compute_swing_up_success(result.observations, domain.config).reshape(len(contexts), -1)
    rewards = result.total_rewards.reshape(len(contexts), -1)
    sigmas = result.uncertainty_means.reshape(len(contexts), -1)
    return {
        "train_context": train_label,
        "train_tip_mass_g": 1000 * train["tip_mass"],
        "num_windows": int(dataset.inputs.shape[0]),
        "fit_and_demos_s": fit_s,
        "contexts": [
            {
                "context": c.label,
                "tip_mass_g": 1000 * c["tip_mass"],
                "success_rate": float(ok[i].mean()),
                "mean_reward": float(rewards[i].mean()),
                "mean_sigma": float(sigmas[i].mean()),
            }
            for i, c in enumerate(contexts)
        ],
    }


def main(argv: list[str] | None = None) -> dict:
    args = parse_arguments(argv)
    torch.set_num_threads(1)
    domain = FurutaDomain()
    report = {
        "command": "python -m benchmarks.bench_furuta_transfer " + " ".join(argv or sys.argv[1:]),
        "machine": describe_machine(),
        "env_id": domain.env_id,
        "settings": {k: v for k, v in vars(args).items() if k != "output"},
        "tip_masses_g": [1000 * c["tip_mass"] for c in domain.family.contexts()],
        "expert_transfer": measure_expert_transfer(domain, args.expert_episodes, args.seed),
        "bbb_transfer": [],
    }
    et = report["expert_transfer"]
    print(f"Expert transfer ({et['episodes_per_cell']} episodes per cell): success rate")
    print("expert of \\ run on " + " ".join(f"{c:>6}" for c in et["columns_run_on"]))
    for label, row in zip(et["rows_expert_of"], et["success_rate"], strict=True):
        print(f"{label:>18} " + " ".join(f"{v:6.2f}" for v in row))
    for label in args.train:
        entry = measure_bbb_transfer(domain, label, args)
        report["bbb_transfer"].append(entry)
        print(
            f"\nBBB trained on context {label} ({entry['train_tip_mass_g']:.0f} g, "
            f"{entry['num_windows']} windows, {entry['fit_and_demos_s']:.0f} s)"
        )
        print(f"{'context':>8} {'tip (g)':>8} {'success':>8} {'reward':>9} {'sigma':>8}")
        for row in entry["contexts"]:
            print(
                f"{row['context']:>8} {row['tip_mass_g']:>8.0f} {row['success_rate']:>8.2f} "
                f"{row['mean_reward']:>9.1f} {row['mean_sigma']:>8.4f}"
            )
    finish_machine(report["machine"])
    write_json(args.output, report, allow_nan=True)
    print(f"\nwrote {args.output}")
    return report


if __name__ == "__main__":
    raise SystemExit(run_command(PROG, main))
