"""Score the committed MuJoCo experts and write their transfer matrices to ``reports/experts/``.

For every committed expert of a domain and every listed context ``0..9`` (``--contexts``), the
mean return of 10 seeded deterministic 1000-step episodes (the same seeds as the training
script's own-context score: on the machine that trained the experts the diagonal reproduces the
score recorded in each expert's JSON exactly; on another CPU the episodes diverge, and the
diagonal agrees with the recorded score only statistically, within the bands of
``tests/envs/test_experts.py``).
Needs only the runtime packages (no stable-baselines3)::

    nice -n 10 .venv/bin/python scripts/evaluate_experts.py

Outputs (overwritten atomically):

* ``reports/experts/scores.csv``: one row per expert (own-context score, bar, pass, training
  provenance);
* ``reports/experts/transfer_<Domain>.csv``: long format, one row per (expert, context) with
  the mean and std of the 10 returns;
* ``reports/experts/experts.json``: all of the above plus every episode return;
* ``reports/experts/README.md``: the markdown summary with both matrices.

Each expert's returns are cached in ``runs/expert-evaluation/`` (``--cache-dir``) under a key
made of the expert's file hashes, the contexts, seeds, episode length and the MuJoCo version, so
an interrupted or repeated run evaluates only the experts that changed (``--no-cache`` ignores
the cache).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from checks.cli import (
    CommandParser,
    existing_directory,
    exit_quietly_on_interrupt,
    output_directory,
    refuse_repeats,
    run_command,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
PROG = "scripts/evaluate_experts.py"
DOMAINS = ("HalfCheetah", "Swimmer")


def parse_label_range(text: str) -> list[str]:
    """``"0-9"`` (or ``"3"``) as the labels ``["0", ..., "9"]``; argparse type."""
    lo, dash, hi = text.partition("-")
    if not (lo.isdigit() and (hi.isdigit() if dash else not hi)) or int(hi or lo) < int(lo):
        raise argparse.ArgumentTypeError(f"expected LO-HI or N with LO <= HI, got {text!r}")
    return [str(i) for i in range(int(lo), int(hi or lo) + 1)]


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: nothing heavy is imported to build or parse it)."""
    parser = CommandParser(prog=PROG, description=__doc__.split("\n")[0])
    parser.add_argument("--domains", nargs="+", choices=DOMAINS, default=list(DOMAINS))
    parser.add_argument(
        "--contexts",
        type=parse_label_range,
        default=parse_label_range("0-9"),
        metavar="LO-HI",
        help="the contexts to run every expert in (default 0-9)",
    )
    parser.add_argument(
        "--out-dir", type=output_directory, default=REPO_ROOT / "reports" / "experts"
    )
    parser.add_argument(
        "--experts-dir",
        type=existing_directory,
        default=None,
        help="a folder with <Domain>/context-*.json experts (default: the committed experts)",
    )
    parser.add_argument(
        "--cache-dir", type=output_directory, default=REPO_ROOT / "runs" / "expert-evaluation"
    )
    parser.add_argument("--no-cache", action="store_true", help="evaluate every expert again")
    return parser


def parse_arguments(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The checked arguments; a malformed invocation exits with status 2 and one line.

    Only the context labels' check imports the envs (no torch), after parsing.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    refuse_repeats(parser, "--domains", args.domains)
    from envs.domains import find_unlisted_labels

    for domain_name, label in find_unlisted_labels(args.domains, args.contexts)[:1]:
        parser.error(f"argument --contexts: {domain_name} has no context {label!r}")
    return args


if __name__ == "__main__":
    # --help and malformed arguments are answered before the imports below (MuJoCo and the
    # envs take most of a second): `python -X importtime scripts/evaluate_experts.py --help`.
    exit_quietly_on_interrupt(PROG)
    parse_arguments()

# ruff: noqa: E402  (the imports below come after the early parse above, on purpose)
import mujoco
import numpy as np

from envs.atomic import atomic_write_text
from envs.domains import get_domain
from envs.experts import list_expert_paths, load_expert

EVAL_SEEDS = tuple(range(10_000, 10_010))
NUM_STEPS = 1000


def evaluate_expert_on_contexts(
    domain_name: str, expert_path: Path, labels: Sequence[str]
) -> dict[str, list[float]]:
    """Returns of the expert's deterministic episodes on each context: ``{label: [10 returns]}``.

    All contexts and seeds run as one batch (`len(labels) * 10` rows), so the expert's MLP is
    evaluated once per step for all of them.
    """
    expert = load_expert(expert_path)
    domain = get_domain(domain_name, physics=expert.physics)
    contexts = [domain.family.get_context(label) for label in labels]
    rows = [(label, context) for label, context in zip(labels, contexts, strict=True)]
    batched = domain.make_batched_env(
        [context for _, context in rows for _ in EVAL_SEEDS], horizon=NUM_STEPS
    )
    obs = batched.reset(list(EVAL_SEEDS) * len(rows))
    total = np.zeros(batched.num_envs)
    for t in range(NUM_STEPS):
        obs, rewards, _, _ = batched.step(expert(obs, step=t))
        total += rewards
    per_context = total.reshape(len(rows), len(EVAL_SEEDS))
    return {label: per_context[i].tolist() for i, (label, _) in enumerate(rows)}


def _cache_key(expert_path: Path, labels: Sequence[str]) -> str:
    digest = hashlib.sha256()
    for path in (expert_path, expert_path.with_suffix(".safetensors")):
        digest.update(path.read_bytes())
    setting = {
        "labels": list(labels),
        "seeds": list(EVAL_SEEDS),
        "num_steps": NUM_STEPS,
        "mujoco": mujoco.__version__,
    }
    digest.update(json.dumps(setting, sort_keys=True).encode())
    return digest.hexdigest()


def cached_evaluation(
    domain_name: str, expert_path: Path, labels: Sequence[str], cache_dir: Path | None
) -> dict[str, list[float]]:
    """:func:`evaluate_expert_on_contexts`, reusing a cached result with the same key."""
    if cache_dir is None:
        return evaluate_expert_on_contexts(domain_name, expert_path, labels)
    key = _cache_key(expert_path, labels)
    cache_path = cache_dir / domain_name / f"{expert_path.stem}.json"
    if cache_path.is_file():
        try:
            cached = json.loads(cache_path.read_text())
        except (OSError, json.JSONDecodeError):
            cached = {}
        if cached.get("key") == key:
            return cached["returns"]
    returns = evaluate_expert_on_contexts(domain_name, expert_path, labels)
    atomic_write_text(cache_path, json.dumps({"key": key, "returns": returns}) + "\n")
    return returns


def _matrix_markdown(table: dict[str, dict[str, list[float]]], labels: list[str]) -> str:
    header = "| expert \\ context | " + " | ".join(labels) + " |"
    lines = [header, "|" + "---|" * (len(labels) + 1)]
    for expert_label, row in table.items():
        cells = []
        for label in labels:
            value = float(np.mean(row[label]))
            text = f"{value:.0f}"
            cells.append(f"**{text}**" if label == expert_label else text)
        lines.append(f"| {expert_label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _domain_dir(experts_dir: str | None, domain_name: str) -> Path | None:
    return None if experts_dir is None else Path(experts_dir) / domain_name


def training_summary(report: dict[str, Any], experts_dir: str | None) -> list[str]:
    """Markdown bullets describing each domain's training configuration (from the JSONs)."""
    lines = []
    for domain_name in report["domains"]:
        paths = list_expert_paths(domain_name, _domain_dir(experts_dir, domain_name))
        if not paths:
            continue
        config = load_expert(paths[0]).config.training["config"]
        hyper = ", ".join(f"{k}={v}" for k, v in config["hyperparameters"].items())
        lines.append(
            f"- {domain_name}: {config['algorithm']} ({hyper}); {config['num_envs']} env(s)"
            f"{', VecNormalize observations' if config['normalize_observations'] else ''}; "
            f"physics `{config['physics']}`; at most {config['total_timesteps']} steps and "
            f"{config['max_cpu_seconds']:.0f} CPU-s per expert (all its attempts together); "
            "early stop once the progress evaluation (3 deterministic episodes, seeds "
            f"20000-20002, after every "
            f"{config['checkpoint_every']} steps, not before {config['min_timesteps']}) reaches "
            f"{config['target_return']}; the best progress snapshot is exported and scored; "
            f"below the bar ({config['quality_bar']}) a second seed is tried on what is left of "
            "the budget and the better attempt kept."
        )
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_arguments(argv)
    return run_command(PROG, lambda: evaluate(args))


def evaluate(args: argparse.Namespace) -> int:
    """Score every expert on every context and write the reports (arguments checked)."""
    cache_dir = None if args.no_cache else Path(args.cache_dir)
    labels = args.contexts
    out_dir = Path(args.out_dir)

    report: dict[str, Any] = {"seeds": list(EVAL_SEEDS), "num_steps": NUM_STEPS, "domains": {}}
    score_rows: list[dict[str, Any]] = []
    for domain_name in args.domains:
        paths = list_expert_paths(domain_name, _domain_dir(args.experts_dir, domain_name))
        transfer: dict[str, dict[str, list[float]]] = {}
        experts_info = {}
        for path in paths:
            config = load_expert(path).config
            start = time.perf_counter()
            transfer[config.context_label] = cached_evaluation(domain_name, path, labels, cache_dir)
            print(
                f"{domain_name} expert {config.context_label}: "
                f"{len(labels)} contexts in {time.perf_counter() - start:.0f}s",
                flush=True,
            )
            own = transfer[config.context_label].get(config.context_label)
            own_mean = float(np.mean(own)) if own is not None else float("nan")
            recorded = config.evaluation["own_context"]["mean_return"]
            training = config.training
            info = {
                "domain": domain_name,
                "context": config.context_label,
                "context_id": config.context_id,
                "algorithm": config.algorithm,
                "physics": config.physics,
                "own_mean_return": own_mean,
                "own_std_return": float(np.std(own)) if own is not None else float("nan"),
                "recorded_mean_return": recorded,
                "quality_bar": config.evaluation["quality_bar"],
                "passed": bool(own_mean >= config.evaluation["quality_bar"]),
                "seed": training["seed"],
                "num_timesteps": training["num_timesteps"],
                "selected_timesteps": training["selected_timesteps"],
                "stop_reason": training["stop_reason"],
                "cpu_seconds": training["cpu_seconds"],
                "num_attempts": len(training.get("attempts", [])),
            }
            experts_info[config.context_label] = info
            score_rows.append(info)
        report["domains"][domain_name] = {"experts": experts_info, "transfer": transfer}

        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["domain", "expert_context", "eval_context", "mean_return", "std_return"])
        for expert_label, row in transfer.items():
            for label in labels:
                returns = row[label]
                writer.writerow(
                    [
                        domain_name,
                        expert_label,
                        label,
                        f"{np.mean(returns):.3f}",
                        f"{np.std(returns):.3f}",
                    ]
                )
        atomic_write_text(out_dir / f"transfer_{domain_name}.csv", buffer.getvalue())

    buffer = io.StringIO()
    if score_rows:
        writer = csv.DictWriter(buffer, fieldnames=list(score_rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(score_rows)
    atomic_write_text(out_dir / "scores.csv", buffer.getvalue())
    atomic_write_text(out_dir / "experts.json", json.dumps(report, indent=1) + "\n")

    lines = [
        "# MuJoCo experts: scores and transfer matrices",
        "",
        "Generated by `scripts/evaluate_experts.py` from the committed experts in",
        "`envs/experts/`. Each number is the mean return of 10 deterministic 1000-step episodes",
        f"(reset seeds {EVAL_SEEDS[0]}..{EVAL_SEEDS[-1]}) in the expert's physics mode; rows are",
        "experts (the context they were trained on), columns the contexts they were run in; the",
        "diagonal (bold) is each expert's own-context score. Quality bars: HalfCheetah 3,000,",
        "Swimmer 250. Training: `scripts/train_experts.py` (see each expert's JSON for the",
        "algorithm, hyperparameters, seed, steps and CPU time).",
        "",
        "## How they were trained",
        "",
        *training_summary(report, args.experts_dir),
        "",
        "## Own-context scores",
        "",
        "| domain | context | algorithm | mean return | std | bar | passed | steps trained "
        "| steps selected | stop | CPU s | attempts |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in score_rows:
        lines.append(
            f"| {r['domain']} | {r['context']} | {r['algorithm']} | {r['own_mean_return']:.1f} | "
            f"{r['own_std_return']:.1f} | {r['quality_bar']:g} | {'yes' if r['passed'] else 'NO'} "
            f"| {r['num_timesteps']} | {r['selected_timesteps']} | {r['stop_reason']} | "
            f"{r['cpu_seconds']:.0f} | {r['num_attempts']} |"
        )
    for domain_name, data in report["domains"].items():
        lines += ["", f"## {domain_name} transfer matrix", ""]
        lines.append(_matrix_markdown(data["transfer"], labels))
    atomic_write_text(out_dir / "README.md", "\n".join(lines) + "\n")
    print(f"wrote {out_dir}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
