"""SVI training speed of the Pyro MLP policies: the fused torch loss against Pyro's ELBO.

For HalfCheetah-sized windows (43 inputs, 6 actions, 20,000 synthetic rows) measures, for both
``SVIConfig.loss`` paths side by side in one run:

* whole fits through ``inference.fit``: steps per second and wall time of a few epochs, and the
  time a full fit of the default length would take at that rate (a projection, labelled so):
  BBB 43-90-30-10-6 with batch 256 (default ``SVIConfig``, 500 epochs), MC-dropout of the same
  shape, and thakur2019's 25-member ensemble with the original's training
  (``SVIConfig.thakur2019()``: 20 minibatches of 1,000 rows, Monte Carlo KL, best-minibatch-MSE
  snapshot, 10001 epochs);
* one loss-and-backward step of each path on a fixed minibatch (``torch.utils.benchmark``);
* one Adam step with ``foreach=True`` (the fit's previous optimiser) and ``fused=True`` (now);
* with ``--baseline-rev REV``, also the fit routine as it was at git revision ``REV`` (its
  ``inference/svi.py`` loaded beside the current one), for a before/after comparison.

Fits alternate between the paths (baseline, pyro, fused, baseline, ...) so that all see the same
machine load, and every number is the median over ``--repeats``. The machine is shared: only
ratios measured side by side in one run mean much. ``torch.set_num_threads(1)``.

With ``--full-fit FAMILY`` (repeatable) one whole fit of the default length is also timed
(measured, not projected), e.g. ``--full-fit bbb``: the time to fit BBB on the 20,000 windows.

Usage: ``nice -n 10 .venv/bin/python benchmarks/bench_training.py [--repeats R] [--epochs E]
[--baseline-rev REV] [--full-fit FAMILY] [--output PATH]``; prints a table and writes JSON to
``benchmarks/results/training.json``. :func:`run_training_benchmark` is the same run as a
function (``benchmarks/run_all.py``).
"""

from __future__ import annotations

import argparse
import statistics
import time
import types
from collections.abc import Sequence
from dataclasses import fields, replace
from pathlib import Path

from benchmarks.machine import git_revision
from checks.cli import (
    CommandParser,
    exit_quietly_on_interrupt,
    integer,
    number,
    output_file,
    refuse_repeats,
    run_command,
)

PROG = "python -m benchmarks.bench_training"
# Upper bounds refuse typos that would run for days or exhaust memory (a 10^9-episode run);
# they are far above any setting the benchmarks use.

FAMILIES = ("bbb", "mc_dropout", "thakur2019")
"""The families :func:`make_cases` measures (named here so that the parser needs no torch)."""


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: nothing heavy is imported to build or parse it)."""
    parser = CommandParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument(
        "--output", type=output_file(".json"), default=Path("benchmarks/results/training.json")
    )
    parser.add_argument(
        "--repeats",
        type=integer(minimum=1, maximum=1000),
        default=5,
        help="fits per path and family",
    )
    parser.add_argument(
        "--epochs",
        type=integer(minimum=1, maximum=100_000),
        default=3,
        help="epochs per measured fit",
    )
    parser.add_argument(
        "--min-run-time",
        type=number(positive=True, maximum=3600.0),
        default=2.0,
        help="seconds per step timing",
    )
    parser.add_argument(
        "--baseline-rev",
        type=git_revision,
        default=None,
        help="also time the fit routine of this git revision",
    )
    parser.add_argument(
        "--full-fit",
        action="append",
        choices=FAMILIES,
        default=[],
        metavar="FAMILY",
        help=f"also time one whole default-length fit of FAMILY ({', '.join(FAMILIES)}; "
        "repeatable)",
    )
    return parser


def parse_arguments(argv: list[str] | None = None) -> argparse.Namespace:
    """The checked arguments; a malformed invocation exits with status 2 and one line."""
    parser = build_parser()
    args = parser.parse_args(argv)
    refuse_repeats(parser, "--full-fit", args.full_fit)
    return args


if __name__ == "__main__":
    # --help and malformed arguments are answered before the imports below (torch alone takes
    # seconds): `python -X importtime -m benchmarks.bench_training --help`.
    exit_quietly_on_interrupt(PROG)
    parse_arguments()

# ruff: noqa: E402  (the imports below come after the early parse above, on purpose)
import pyro
import torch
from torch.utils import benchmark

import inference  # noqa: F401  (registers the fit routines)
from benchmarks.bench_predictive import make_windows
from benchmarks.machine import describe_machine, finish_machine
from benchmarks.timing import load_module_at, write_json
from inference.fit import fit
from inference.svi import (
    FusedELBOLoss,
    SVIConfig,
    fit_svi,
    minibatch_elbo_loss,
    resolve_batching,
)
from models.bbb import BBBConfig, BBBPolicy
from models.mc_dropout import MCDropoutConfig, MCDropoutPolicy
from models.pyro_policy import PyroMLPPolicy
from models.thakur2019 import Thakur2019Policy

INPUT_DIM, ACTION_DIM, NUM_ROWS = 43, 6, 20_000
LOSS_PATHS = ("pyro", "fused")


def make_cases() -> list[dict]:
    """Policy builders and their full training configs (the measured fits shorten them)."""
    return [
        {
            "family": "bbb",
            "build": lambda: BBBPolicy(
                input_dim=INPUT_DIM, action_dim=ACTION_DIM, config=BBBConfig()
            ),
            "config": SVIConfig(batch_size=256, learning_rate=1e-3),
        },
        {
            "family": "mc_dropout",
            "build": lambda: MCDropoutPolicy(
                input_dim=INPUT_DIM, action_dim=ACTION_DIM, config=MCDropoutConfig()
            ),
            "config": SVIConfig(batch_size=256, learning_rate=1e-3),
        },
        {
            "family": "thakur2019",
            "build": lambda: Thakur2019Policy(input_dim=INPUT_DIM, action_dim=ACTION_DIM),
            "config": SVIConfig.thakur2019(),
        },
    ]


def load_svi_at(revision: str) -> types.ModuleType:
    """``inference/svi.py`` as of a git revision, as a separate module (the models are today's).

    Importing it registers its ``fit_svi`` with ``inference.fit``; today's is registered back.
    """
    module = load_module_at(revision, "inference/svi.py")
    fit.register(PyroMLPPolicy)(fit_svi)
    return module


def run_baseline_fit(baseline: types.ModuleType, policy, x, y, config: SVIConfig, seed: int):
    """The baseline's fit with the fields of ``config`` that it knows."""
    known = {f.name for f in fields(baseline.SVIConfig)}
    values = {f.name: getattr(config, f.name) for f in fields(config) if f.name in known}
    return baseline.fit_svi(
        policy, x, y, config=baseline.SVIConfig(**values), seed=seed, progress=False
    )


def median_seconds(fn, min_run_time: float) -> float:
    for _ in range(3):  # warm-up
        fn()
    timer = benchmark.Timer(stmt="fn()", globals={"fn": fn}, num_threads=1)
    return timer.blocked_autorange(min_run_time=min_run_time).median


def bench_fits(
    case: dict,
    x,
    y,
    *,
    num_epochs: int,
    repeats: int,
    baseline: types.ModuleType | None = None,
) -> dict:
    full_config = case["config"]
    paths = LOSS_PATHS if baseline is None else ("baseline", *LOSS_PATHS)
    runs: dict[str, list[dict]] = {path: [] for path in paths}
    for repeat in range(repeats):
        shift = repeat % len(paths)  # rotate the order, so that no path always runs first
        for path in paths[shift:] + paths[:shift]:
            policy = case["build"]()
            if path == "baseline":
                config = replace(full_config, num_epochs=num_epochs)
                result = run_baseline_fit(baseline, policy, x, y, config, seed=repeat)
            else:
                config = replace(full_config, num_epochs=num_epochs, loss=path)
                result = fit(policy, x, y, config=config, seed=repeat, progress=False)
            runs[path].append(
                {
                    "steps_per_second": result.details["steps_per_second"],
                    "wall_time_s": result.wall_time_s,
                    "final_loss": result.final_loss,
                }
            )
    batch_size, per_epoch = resolve_batching(full_config, x.shape[0])
    row: dict = {
        "family": case["family"],
        "num_data": x.shape[0],
        "batch_size": batch_size,
        "batches_per_epoch": per_epoch,
        "measured_epochs": num_epochs,
        "default_epochs": full_config.num_epochs,
        "num_particles": full_config.num_particles,
        "analytic_kl": full_config.analytic_kl,
        "snapshot": full_config.snapshot,
        "repeats": repeats,
    }
    for path in paths:
        rate = statistics.median(r["steps_per_second"] for r in runs[path])
        row[path] = {
            "steps_per_second_median": rate,
            "steps_per_second_all": [r["steps_per_second"] for r in runs[path]],
            "fit_wall_time_s_median": statistics.median(r["wall_time_s"] for r in runs[path]),
            "projected_full_fit_s": full_config.num_epochs * per_epoch / rate,
            "final_losses": [r["final_loss"] for r in runs[path]],
        }
    # Per-repeat ratios (each pair ran back to back, in rotating order), then their median.
    ratios = [
        f["steps_per_second"] / p["steps_per_second"]
        for p, f in zip(runs["pyro"], runs["fused"], strict=True)
    ]
    row["speedup_fused_over_pyro_median"] = statistics.median(ratios)
    row["speedup_fused_over_pyro_all"] = ratios
    if baseline is not None:
        ratios = [
            f["steps_per_second"] / b["steps_per_second"]
            for b, f in zip(runs["baseline"], runs["fused"], strict=True)
        ]
        row["speedup_fused_over_baseline_median"] = statistics.median(ratios)
        row["speedup_fused_over_baseline_all"] = ratios
    return row


def bench_step_parts(case: dict, x, y, min_run_time: float) -> dict:
    """One loss-and-backward step of each path on one minibatch, and one Adam step."""
    policy = case["build"]()
    config = case["config"]
    batch_size, _ = resolve_batching(config, x.shape[0])
    policy.input_normalizer.fit(x)
    policy.output_normalizer.fit(y)
    z, t = policy.input_normalizer.transform(x), policy.output_normalizer.transform(y)
    idx = torch.randperm(x.shape[0], generator=torch.Generator().manual_seed(0))[:batch_size]
    zb, tb = z[idx], t[idx]
    policy.train()
    fused = FusedELBOLoss(policy, num_data=x.shape[0], config=config)

    def pyro_step() -> None:
        loss = minibatch_elbo_loss(
            policy, zb, tb, num_data=x.shape[0], subsample=idx, config=config
        )
        loss.backward()

    def fused_step() -> None:
        loss, _ = fused(zb, tb)
        loss.backward()

    params = [p for p in policy.parameters() if p.requires_grad]
    for p in params:
        p.grad = torch.randn_like(p)
    adam_foreach = torch.optim.Adam(params, lr=1e-6, foreach=True)
    adam_fused = torch.optim.Adam(params, lr=1e-6, fused=True)
    seconds = {
        "pyro_loss_and_backward": median_seconds(pyro_step, min_run_time),
        "fused_loss_and_backward": median_seconds(fused_step, min_run_time),
        "adam_step_foreach": median_seconds(adam_foreach.step, min_run_time),
        "adam_step_fused": median_seconds(adam_fused.step, min_run_time),
    }
    return {
        "family": case["family"],
        "batch_size": batch_size,
        "num_parameter_tensors": len(params),
        "num_parameters": sum(p.numel() for p in params),
        "seconds": seconds,
        "loss_speedup": seconds["pyro_loss_and_backward"] / seconds["fused_loss_and_backward"],
        "adam_speedup": seconds["adam_step_foreach"] / seconds["adam_step_fused"],
    }


def bench_full_fit(case: dict, x, y, *, seed: int = 0) -> dict:
    """One fit of the default length (the case's full config), timed as a whole."""
    policy = case["build"]()
    config = case["config"]
    result = fit(policy, x, y, config=config, seed=seed, progress=False)
    batch_size, _ = resolve_batching(config, x.shape[0])
    return {
        "family": case["family"],
        "num_data": x.shape[0],
        "batch_size": batch_size,
        "num_epochs": config.num_epochs,
        "num_steps": result.num_steps,
        "loss": config.loss,
        "wall_time_s": result.wall_time_s,
        "steps_per_second": result.details["steps_per_second"],
        "final_loss": result.final_loss,
    }


def format_table(results: dict) -> str:
    machine = results["machine"]
    lines = [
        f"threads {machine['torch_threads']}, torch {machine['versions']['torch']}, "
        f"pyro {machine['versions']['pyro']}, load average at start "
        f"{machine['load_average_at_start'][0]:.2f}, at end "
        f"{machine['load_average_at_end'][0]:.2f}",
        "",
        f"{'fit (median of repeats)':<34}{'pyro steps/s':>14}{'fused steps/s':>15}"
        f"{'speed-up':>10}{'full fit pyro':>15}{'full fit fused':>16}",
    ]
    for row in results["fits"]:
        label = f"{row['family']} N={row['num_data']} B={row['batch_size']}"
        pyro_row, fused_row = row["pyro"], row["fused"]
        lines.append(
            f"{label:<34}{pyro_row['steps_per_second_median']:>14.1f}"
            f"{fused_row['steps_per_second_median']:>15.1f}"
            f"{row['speedup_fused_over_pyro_median']:>9.2f}x"
            f"{pyro_row['projected_full_fit_s'] / 60:>12.1f} min"
            f"{fused_row['projected_full_fit_s'] / 60:>12.1f} min"
        )
        if "baseline" in row:
            base = row["baseline"]
            lines.append(
                f"{'  baseline ' + results['baseline_rev'] + ' (before)':<34}"
                f"{base['steps_per_second_median']:>14.1f}{'':>15}"
                f"{row['speedup_fused_over_baseline_median']:>9.2f}x"
                f"{base['projected_full_fit_s'] / 60:>12.1f} min"
            )
    for row in results.get("full_fits", []):
        lines.append(
            f"{row['family'] + ' whole default fit (measured)':<34}"
            f"{row['steps_per_second']:>29.1f}{'':>10}{'':>15}"
            f"{row['wall_time_s'] / 60:>12.1f} min   ({row['num_steps']} steps, {row['loss']})"
        )
    lines.append(
        "(full fit: projected from the measured rate for the default epochs: "
        + ", ".join(f"{r['family']} {r['default_epochs']}" for r in results["fits"])
        + ")"
    )
    lines += ["", f"{'one step (median)':<34}{'pyro':>12}{'fused':>12}{'speed-up':>10}"]
    for row in results["steps"]:
        s = row["seconds"]
        lines.append(
            f"{row['family'] + ' loss+backward':<34}{s['pyro_loss_and_backward'] * 1e3:>9.2f} ms"
            f"{s['fused_loss_and_backward'] * 1e3:>9.2f} ms{row['loss_speedup']:>9.2f}x"
        )
        lines.append(
            f"{row['family'] + ' Adam foreach / fused':<34}"
            f"{s['adam_step_foreach'] * 1e3:>9.2f} ms{s['adam_step_fused'] * 1e3:>9.2f} ms"
            f"{row['adam_speedup']:>9.2f}x"
        )
    return "\n".join(lines)


def run_training_benchmark(
    *,
    repeats: int = 5,
    epochs: int = 3,
    min_run_time: float = 2.0,
    baseline_rev: str | None = None,
    families: Sequence[str] | None = None,
    full_fit_families: Sequence[str] = (),
    num_rows: int = NUM_ROWS,
) -> dict:
    """The benchmark as a function; the defaults are the script's run.

    Args:
        repeats: fits per path and family.
        epochs: epochs per measured fit.
        min_run_time: seconds per one-step timing.
        baseline_rev: also time the fit routine of this git revision.
        families: the families to measure (default: all of :func:`make_cases`).
        full_fit_families: families whose whole default-length fit is also timed once.
        num_rows: synthetic windows.
    """
    cases = make_cases()
    known = [c["family"] for c in cases]
    unknown = sorted(set(families or ()) - set(known)) + sorted(set(full_fit_families) - set(known))
    if unknown:
        raise ValueError(f"unknown families {unknown}; known: {known}")
    if families is not None:
        cases = [c for c in cases if c["family"] in families]
    baseline = None if baseline_rev is None else load_svi_at(baseline_rev)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    pyro.set_rng_seed(0)
    x, y = make_windows(num_rows)
    start = time.time()
    results: dict = {
        "baseline_rev": baseline_rev,
        "machine": describe_machine(),
        "dtype": str(torch.get_default_dtype()),
        "fits": [],
        "steps": [],
    }
    for case in cases:
        results["fits"].append(
            bench_fits(case, x, y, num_epochs=epochs, repeats=repeats, baseline=baseline)
        )
    for case in cases:
        results["steps"].append(bench_step_parts(case, x, y, min_run_time))
    if full_fit_families:
        results["full_fits"] = [
            bench_full_fit(case, x, y)
            for case in make_cases()
            if case["family"] in full_fit_families
        ]
    finish_machine(results["machine"])
    results["wall_time_s"] = time.time() - start
    return results


def main(argv: list[str] | None = None) -> dict:
    args = parse_arguments(argv)
    results = run_training_benchmark(
        repeats=args.repeats,
        epochs=args.epochs,
        min_run_time=args.min_run_time,
        baseline_rev=args.baseline_rev,
        full_fit_families=args.full_fit,
    )
    results["command"] = (
        "nice -n 10 .venv/bin/python benchmarks/bench_training.py "
        f"--repeats {args.repeats} --epochs {args.epochs} --min-run-time {args.min_run_time}"
        + ("" if args.baseline_rev is None else f" --baseline-rev {args.baseline_rev}")
        + "".join(f" --full-fit {f}" for f in args.full_fit)
    )
    print(format_table(results))
    write_json(args.output, results, allow_nan=True)
    print(f"wrote {args.output}")
    return results


if __name__ == "__main__":
    raise SystemExit(run_command(PROG, main))
