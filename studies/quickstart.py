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

Run: ``python -m studies.quickstart [--seed N] [--num-episodes N] [--families NAME ...]
[--out results.csv] [--run-file run.json]``; ``--from-run-file run.json`` prints the tables of a
saved run without fitting anything. A run file holds the tidy table, the arguments and the
machine it ran on (CPU model, cores, versions, git commit): the same machine and seed give the
same tables, another CPU may not (its BLAS rounds differently and the fits drift apart).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from checks.cli import (
    CommandParser,
    integer,
    output_file,
    refuse_repeats,
    run_command,
    seed,
)

if TYPE_CHECKING:
    import pandas as pd

# The heavy modules (torch alone takes seconds to import) are imported inside the functions that
# use them, so that --help and malformed arguments are answered at once:
# `python -X importtime -m studies.quickstart --help 2>&1 | sort -t'|' -k2 -n | tail`.

PROG = "python -m studies.quickstart"
TRAIN_MASS = 65.0
EVAL_MASSES = (65.0, 60.0, 30.0, 10.0, 5.0, 100.0)
WINDOW_SIZE = 2
FAMILIES = (
    "BBB",
    "MC-dropout",
    "thakur2019 (25 members)",
    "exact GP",
    "sparse GP",
    "deep ensemble",
)
MAX_EPISODES = 1000
"""Evaluation episodes per mass at most (all masses' episodes run as one batch)."""
RUN_FILE_KIND = "unsure.quickstart-run"
RUN_FILE_VERSION = 1


def quick_policies() -> dict[str, tuple[Callable[[int, int], Any], Any]]:
    """Each family of :data:`FAMILIES` with a fit budget of seconds (the studies use the full
    budgets)."""
    from inference.ensemble import DeepEnsembleFitConfig
    from inference.gp import ExactGPFitConfig, SparseGPFitConfig
    from inference.svi import SVIConfig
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
    )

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

    Raises:
        ValueError: an unknown or repeated family.
    """
    unknown = sorted(set(families or ()) - set(FAMILIES))
    if unknown:
        raise ValueError(f"unknown policy families {unknown}; choose from {list(FAMILIES)}")
    if families is not None and len(set(families)) != len(families):
        raise ValueError(f"policy families repeated in {list(families)}")
    import pandas as pd

    import inference  # noqa: F401  (registers every fitting routine)
    from envs.demonstrations import collect_demonstrations
    from envs.domains import get_domain
    from envs.rollouts import ExpertPolicy, rollout
    from envs.windows import WindowConfig, build_window_dataset
    from inference.fit import fit
    from lfd.active import make_policy_fn, mean_reward_by_context
    from models import seed_everything

    window = WindowConfig(size=WINDOW_SIZE)
    seed_everything(seed)
    domain = get_domain("SlidingBlock")
    train = domain.family.make_context(mass=TRAIN_MASS)
    contexts = [domain.family.make_context(mass=m) for m in EVAL_MASSES]
    demos = collect_demonstrations(
        domain, train, None, None, seed, initial_states="thakur2019-grid"
    )
    data = build_window_dataset(demos, window)
    # The reference is the exact optimum of the 20-step episode (time-varying finite-horizon
    # gains): the infinite-horizon demonstrator is beaten by a learned policy at some masses.
    optimal = ExpertPolicy({c: domain.make_expert(c, gains="finite_horizon") for c in contexts})
    optimal_rewards = mean_reward_by_context(
        rollout(domain, contexts, optimal, num_episodes=num_episodes, seed=seed + 1, window=window)
    )
    policies = quick_policies()
    rows = []
    for name in families or FAMILIES:
        make, fit_config = policies[name]
        policy = make(data.inputs.shape[1], data.targets.shape[1])
        start = time.perf_counter()
        fit(policy, data.inputs, data.targets, config=fit_config, seed=seed, progress=False)
        fit_time = time.perf_counter() - start
        act = make_policy_fn(policy.controller(num_samples=50, seed=seed), "epistemic")
        result = rollout(
            domain, contexts, act, num_episodes=num_episodes, seed=seed + 1, window=window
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


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: nothing heavy is imported to build or parse it)."""
    parser = CommandParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=seed, default=0, help="the run seed (default 0)")
    parser.add_argument(
        "--num-episodes",
        type=integer(minimum=1, maximum=MAX_EPISODES),
        default=6,
        metavar="N",
        help=f"evaluation episodes per mass, 1..{MAX_EPISODES} (default 6)",
    )
    parser.add_argument(
        "--families",
        nargs="+",
        choices=FAMILIES,
        default=None,
        metavar="NAME",
        help=f"policy families to fit, each once (default all: {', '.join(FAMILIES)})",
    )
    parser.add_argument(
        "--out", type=output_file(".csv"), default=None, help="also write the tidy table as CSV"
    )
    parser.add_argument(
        "--run-file",
        type=output_file(".json"),
        default=None,
        help="also write a run file: the table, the arguments and the machine (JSON)",
    )
    parser.add_argument(
        "--from-run-file",
        type=Path,
        default=None,
        metavar="RUN_FILE",
        help="fit nothing: print the tables of a saved run file (and the machine it names)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    refuse_repeats(parser, "--families", args.families)
    if args.from_run_file is not None:
        given = [
            opt for opt, value in (("--out", args.out), ("--run-file", args.run_file)) if value
        ]
        if given:
            parser.error(f"argument --from-run-file: not allowed with {' '.join(given)}")
        try:
            run = read_run_file(args.from_run_file)
        except ValueError as err:
            parser.error(f"argument --from-run-file: {err}")
        return run_command(PROG, lambda: print_run(run))
    command = " ".join([PROG, *(sys.argv[1:] if argv is None else argv)])
    return run_command(PROG, lambda: _run(args, command))


def _run(args: argparse.Namespace, command: str) -> int:
    import torch

    torch.set_num_threads(1)
    print(
        f"Sliding block: fitting every policy on 720 LQR windows at mass {TRAIN_MASS:g}, then "
        f"acting at masses {', '.join(f'{m:g}' for m in EVAL_MASSES)}",
        file=sys.stderr,
    )
    started = time.perf_counter()
    table = run_quickstart(seed=args.seed, num_episodes=args.num_episodes, families=args.families)
    wall_time = time.perf_counter() - started
    print(format_summary(table))
    if args.out is not None:
        from envs.atomic import atomic_write

        atomic_write(args.out, lambda tmp: table.to_csv(tmp, index=False))
    if args.run_file is not None:
        write_run_file(args.run_file, table, args=args, command=command, wall_time_s=wall_time)
    return 0


def write_run_file(
    path: str | os.PathLike,
    table: pd.DataFrame,
    *,
    args: argparse.Namespace,
    command: str,
    wall_time_s: float,
) -> Path:
    """Write a run file: the tidy table, the arguments, the machine, versions and git state.

    The machine and versions come from :mod:`studies.provenance`, as in every study's manifest.
    """
    import torch

    from envs.atomic import atomic_write_text
    from studies.provenance import describe_git, describe_machine, package_versions, utc_now

    run = {
        "kind": RUN_FILE_KIND,
        "format_version": RUN_FILE_VERSION,
        "command": command,
        "arguments": {
            "seed": args.seed,
            "num_episodes": args.num_episodes,
            "families": list(args.families) if args.families else list(FAMILIES),
        },
        "finished_utc": utc_now(),
        "wall_time_s": round(wall_time_s, 1),
        "machine": {
            **describe_machine(),
            "torch_threads": torch.get_num_threads(),
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        },
        "git": describe_git(),
        "packages": package_versions(),
        "rows": table.to_dict(orient="records"),
    }
    return atomic_write_text(path, json.dumps(run, indent=1) + "\n")


def read_run_file(path: str | os.PathLike) -> dict[str, Any]:
    """A run file written by :func:`write_run_file` (``ValueError`` naming the file if not)."""
    path = Path(path)
    try:
        run = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is not a readable run file ({err})") from None
    if not isinstance(run, dict) or run.get("kind") != RUN_FILE_KIND:
        raise ValueError(f"{path} is not a quickstart run file")
    if run.get("format_version") != RUN_FILE_VERSION:
        raise ValueError(f"{path} has unsupported format version {run.get('format_version')!r}")
    rows = run.get("rows")
    if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
        raise ValueError(f"{path} has no table rows")
    return run


def run_table(run: dict[str, Any]) -> pd.DataFrame:
    """The tidy table of a run file."""
    import pandas as pd

    return pd.DataFrame(run["rows"])


def describe_run(run: dict[str, Any]) -> str:
    """One line: the run's command, machine, torch and git commit."""
    machine, git = run["machine"], run["git"]
    commit = str(git.get("commit"))[:10] + (" (with local changes)" if git.get("dirty") else "")
    return (
        f"{run['command']}: {machine['cpu_model']}, {machine['cpu_count']} cores, torch "
        f"{run['packages'].get('torch')} with {machine.get('torch_threads')} thread(s), git "
        f"{commit}, {run['finished_utc']}"
    )


def print_run(run: dict[str, Any]) -> int:
    print(describe_run(run), file=sys.stderr)
    try:
        print(format_summary(run_table(run)))
    except (KeyError, ValueError) as err:
        print(f"{PROG}: error: the run file's table is malformed ({err})", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
