"""Whether a fixed number of gradient steps trains each family to convergence, at the data sizes
the reproduction fits: the evidence behind the paper profiles' step budgets.

The paper profiles train every family for a fixed number of optimiser steps (``bnn_steps``,
``thakur2019_steps``, ``ensemble_steps``, ``sparse_gp_steps``) instead of epochs whose steps grow
with the data. A budget suffices where more steps no longer help: for each domain, family,
number of training contexts and budget this fits the family exactly as the uncertainty_reward
study's paper profile does (its section's network, batch and learning-rate settings, with the
family's step field set to the budget) on the expert's demonstrations of the domain's first
contexts, and scores the fit on held-out expert windows of the same contexts (another seed's
demonstrations): the normalised validation MSE of the predictive mean (1: no better than the
mean action), the validation NLL of the predictive distribution, the training loss's late
improvement (:func:`inference.fit.late_improvement`), and the fit's CPU seconds. A budget is
enough where doubling it changes the validation MSE by less than the spread between seeds.

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_convergence \\
        --domains HalfCheetah --families bbb --contexts 1 10 --steps 1000 2000 4000

Each call adds its cells to ``--out`` (same cell: replaced), so domains can be measured in parts.
``--summary`` prints the file's cells as a Markdown table (per domain, family, number of
contexts and budget: the seeds, the mean validation nMSE with its range over seeds, the mean
validation NLL, late improvement and CPU seconds), the table ``benchmarks/README.md`` quotes.
"""

from __future__ import annotations

import json
import math
import resource
import time
from pathlib import Path

from checks.cli import CommandParser, output_file, run_command

PROG = "python -m benchmarks.bench_convergence"
STEP_FIELDS = {
    "bbb": "bnn_steps",
    "mc_dropout": "bnn_steps",
    "thakur2019": "thakur2019_steps",
    "deep_ensemble": "ensemble_steps",
    "sparse_gp": "sparse_gp_steps",
}
"""The section field that holds each family's step budget."""
MAX_VALIDATION_WINDOWS = 5000


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _windows(domain, section, contexts, seed_index: int):
    from studies.uncertainty_reward.trial import demonstration_windows

    return demonstration_windows(
        domain, section, contexts, run_seed=0, seed_index=seed_index, cache=None
    )


def measure(config, domain_name: str, family: str, num_contexts: int, steps: int, seed: int):
    """One fit at ``steps`` steps and its held-out scores."""
    import dataclasses

    import numpy as np
    import torch

    from studies.uncertainty_reward.trial import fit_policy, make_domain, make_policy

    section = config.section(domain_name)
    section = dataclasses.replace(section, **{STEP_FIELDS[family]: steps})
    domain = make_domain(domain_name, section)
    listed = [domain.family.label_of(c) for c in domain.family.contexts()]
    labels = list(section.eval_labels or listed)[:num_contexts]
    contexts = [domain.family.resolve(label) for label in labels]
    inputs, targets = _windows(domain, section, contexts, seed_index=seed)
    val_x, val_y = _windows(domain, section, contexts, seed_index=1000 + seed)
    if val_x.shape[0] > MAX_VALIDATION_WINDOWS:
        rows = np.random.default_rng(seed).choice(
            val_x.shape[0], MAX_VALIDATION_WINDOWS, replace=False
        )
        val_x, val_y = val_x[rows], val_y[rows]
    model, policy, fit_config = make_policy(
        family, section, inputs.shape[1], targets.shape[1], inputs.shape[0]
    )
    cpu, wall = _cpu_s(), time.perf_counter()
    policy, record = fit_policy(policy, fit_config, inputs, targets, seed=seed, cache=None)
    cpu, wall = _cpu_s() - cpu, time.perf_counter() - wall
    with torch.no_grad():
        prediction = policy.predict(torch.from_numpy(val_x), num_samples=25, seed=seed)
        mean = prediction.mean.double().numpy()
        std = prediction.std.double().numpy()
    variance = val_y.var(axis=0)
    variance[variance == 0] = 1.0
    nmse = float((((mean - val_y) ** 2).mean(axis=0) / variance).mean())
    nll = float((0.5 * np.log(2 * math.pi * std**2) + 0.5 * ((val_y - mean) / std) ** 2).mean())
    return {
        "domain": domain_name,
        "family": family,
        "model": model,
        "num_contexts": num_contexts,
        "contexts": labels,
        "num_windows": int(inputs.shape[0]),
        "steps": int(steps),
        "steps_taken": int(record["num_steps"]),
        "seed": seed,
        "validation_nmse": nmse,
        "validation_nll": nll,
        "final_loss": record["final_loss"],
        "late_improvement": record["late_improvement"],
        "loss_curve": record["loss_curve"],
        "loss_curve_steps": record["loss_curve_steps"],
        "fit_cpu_s": cpu,
        "fit_wall_s": wall,
    }


def _key(cell: dict) -> str:
    return "/".join(str(cell[k]) for k in ("domain", "family", "num_contexts", "steps", "seed"))


def summary_table(record: dict) -> str:
    """The cells of a results file as a Markdown table, one row per domain, family, number of
    contexts and budget (seeds pooled)."""
    groups: dict[tuple, list[dict]] = {}
    for cell in record["cells"].values():
        key = (cell["domain"], cell["family"], cell["num_contexts"], cell["steps"])
        groups.setdefault(key, []).append(cell)
    lines = [
        "| domain | family | contexts | windows | steps | seeds | val nMSE (range) | val NLL "
        "| late improvement | fit CPU s |",
        "|---|---|---:|---:|---:|---:|---|---:|---:|---:|",
    ]

    def mean(values: list[float]) -> float:
        return sum(values) / len(values)

    for key in sorted(groups):
        cells = groups[key]
        nmse = [c["validation_nmse"] for c in cells]
        late = [c["late_improvement"] for c in cells if c["late_improvement"] is not None]
        spread = f" ({min(nmse):.4f} to {max(nmse):.4f})" if len(cells) > 1 else ""
        lines.append(
            f"| {key[0]} | {key[1]} | {key[2]} | {cells[0]['num_windows']} | {key[3]} | "
            f"{len(cells)} | {mean(nmse):.4f}{spread} | "
            f"{mean([c['validation_nll'] for c in cells]):.3f} | "
            f"{f'{mean(late):.3f}' if late else 'n/a'} | "
            f"{mean([c['fit_cpu_s'] for c in cells]):.1f} |"
        )
    return "\n".join(lines)


def _run(args, argv) -> int:
    from benchmarks.machine import describe_machine, finish_machine
    from studies.config import resolve_config
    from studies.registry import get_study

    study = get_study("uncertainty_reward")
    config = resolve_config(study.config_class, profile=study.profiles[args.profile])
    out = Path(args.out)
    record = json.loads(out.read_text()) if out.exists() else {"cells": {}}
    record.setdefault("commands", []).append(
        " ".join(["OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_convergence", *argv])
    )
    record["profile"] = args.profile
    record["machine"] = describe_machine()
    for domain in args.domains:
        for family in args.families:
            for num_contexts in args.contexts:
                for steps in args.steps:
                    for seed in range(args.seeds):
                        cell = measure(config, domain, family, num_contexts, steps, seed)
                        record["cells"][_key(cell)] = cell
                        late = cell["late_improvement"]
                        print(
                            f"{domain:12s} {family:13s} contexts {num_contexts:2d} "
                            f"n {cell['num_windows']:6d} steps {steps:5d} seed {seed}: "
                            f"val nMSE {cell['validation_nmse']:.4f} NLL "
                            f"{cell['validation_nll']:8.3f} late "
                            f"{'n/a' if late is None else f'{late:.3f}'} "
                            f"cpu {cell['fit_cpu_s']:7.1f} s",
                            flush=True,
                        )
                        out.parent.mkdir(parents=True, exist_ok=True)
                        tmp = out.with_suffix(".json.tmp")
                        tmp.write_text(json.dumps(record, indent=2) + "\n")
                        tmp.replace(out)
    record["machine"] = finish_machine(record["machine"])
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(out)
    return 0


def main(argv: list[str] | None = None) -> int:
    import sys

    from studies.uncertainty_reward.config import DOMAINS

    argv = sys.argv[1:] if argv is None else argv
    parser = CommandParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--domains", nargs="+", choices=DOMAINS)
    parser.add_argument("--families", nargs="+", choices=sorted(STEP_FIELDS))
    parser.add_argument(
        "--contexts", nargs="+", type=int, default=[1], help="numbers of training contexts"
    )
    parser.add_argument("--steps", nargs="+", type=int, help="step budgets")
    parser.add_argument("--seeds", type=int, default=1, help="seeds per cell")
    parser.add_argument(
        "--profile", default="paper", help="uncertainty_reward profile whose sections are used"
    )
    parser.add_argument(
        "--out",
        type=output_file(".json"),
        default="benchmarks/results/convergence.json",
        help="JSON of the cells measured (added to if it exists)",
    )
    parser.add_argument(
        "--summary", action="store_true", help="print --out's cells as a Markdown table and stop"
    )
    args = parser.parse_args(argv)
    if args.summary:
        if not Path(args.out).is_file():
            parser.error(f"--out {args.out} does not exist: nothing to summarise")
        try:
            record = json.loads(Path(args.out).read_text())
            print(summary_table(record))
        except (ValueError, KeyError, TypeError) as error:
            parser.error(f"--out {args.out} is not a bench_convergence results file ({error})")
        return 0
    missing = [f"--{n}" for n in ("domains", "families", "steps") if not getattr(args, n)]
    if missing:
        parser.error(f"the following arguments are required: {', '.join(missing)}")
    for name in ("contexts", "steps"):
        if any(value < 1 for value in getattr(args, name)):
            parser.error(f"--{name} must be positive integers")
    if args.seeds < 1:
        parser.error("--seeds must be a positive integer")
    return run_command(PROG, lambda: _run(args, argv))


if __name__ == "__main__":
    raise SystemExit(main())
