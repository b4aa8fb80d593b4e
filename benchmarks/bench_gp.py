"""Benchmark of the GP policies and the deep-ensemble controller (not a timed test).

What it measures, on a synthetic HalfCheetah-sized problem (window-2 inputs: 43, actions: 6)
unless stated otherwise, each number the median of repeats:

1. Exact GP, marginal likelihood: seconds per step (one loss + gradient evaluation) and the
   wall time of a whole default L-BFGS fit (to convergence or to the default budget of 100
   iterations, whichever comes first; the row says which) against `n`, with the solver that
   actually ran (recorded from linear_operator); where CG is timed too (from ``cg_min_n``), the
   Cholesky and CG steps alternate, so that their ratio is measured side by side;
2. the same against the input dimension `D` at fixed `n`;
3. sparse variational GP: k-means initialisation, seconds per minibatch step and total fit time
   up to 100,000 points (plus a held-out RMSE, to show the fit is not a no-op);
4. per-call cost of the controllers for one observation (and a batch of 16): exact GP at 1,000
   and 5,000 points, sparse GP, deep ensembles of 5 and 25 members; and, for comparison, one
   ``predict`` call (GPyTorch's path, which re-factorises the training covariance), the calls
   timed side by side in rotating rounds (:func:`benchmarks.timing.time_rotating`);
5. with ``--baseline-rev REV``, one exact-GP marginal-likelihood step (loss and gradient) of
   today's ``inference/gp.py`` against the same step of that file at git revision ``REV``, on
   the same conditioned policy, in rotating rounds, for each kernel of the scaling study at the
   ``baseline_points`` sizes (default: 2,000 windows of the scaling study's HalfCheetah k = 5
   input, D = 113, where its exact-GP fits cost most).

From ``large_n`` (5,000) points one exact-GP step or ``predict`` call takes tens of seconds
here: those are timed ``large_n_repeats`` times (3 by default, alternating), without a warm-up
(the cost is the O(A n^3) algebra, not a first-call effect). Every row records its repeats; a
row timed once says ``"statistic": "single run"``.

Run (the full sizes take much longer than ``--quick``; the JSON records the wall time of the
run):

    nice -n 10 .venv/bin/python -m benchmarks.bench_gp --threads 1
    nice -n 10 .venv/bin/python -m benchmarks.bench_gp --quick
    nice -n 10 .venv/bin/python -m benchmarks.bench_gp --baseline-only --baseline-rev REV \
        --output benchmarks/results/gp_step_vs_baseline.json

It prints a table and writes JSON with its command (``benchmarks/results/gp.json`` by default).
:func:`run_gp_benchmark` runs it for a :class:`GPBenchmarkConfig` (``benchmarks/run_all.py``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from benchmarks.machine import git_revision
from checks.cli import CommandParser, exit_quietly_on_interrupt, integer, output_file, run_command

PROG = "python -m benchmarks.bench_gp"
# Upper bounds refuse typos that would run for days or exhaust memory (a 10^9-episode run);
# they are far above any setting the benchmarks use.


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: nothing heavy is imported to build or parse it)."""
    parser = CommandParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, few repeats (~1 min)")
    parser.add_argument(
        "--threads",
        type=integer(minimum=1, maximum=os.cpu_count() or 1),
        default=1,
        help="torch.set_num_threads, at most the machine's cores (default 1)",
    )
    parser.add_argument(
        "--baseline-rev",
        type=git_revision,
        metavar="REV",
        help="also time an exact-GP step of inference/gp.py as of this git revision",
    )
    parser.add_argument(
        "--baseline-only",
        action="store_true",
        help="time only that comparison (needs --baseline-rev)",
    )
    parser.add_argument(
        "--output",
        type=output_file(".json"),
        default=Path("benchmarks/results/gp.json"),
        help="JSON file",
    )
    return parser


if __name__ == "__main__":
    # --help and malformed arguments are answered before the imports below (torch alone takes
    # seconds): `python -X importtime -m benchmarks.bench_gp --help`.
    exit_quietly_on_interrupt(PROG)
    build_parser().parse_args()

# ruff: noqa: E402  (the imports below come after the early parse above, on purpose)
import torch

from benchmarks.machine import describe_machine, finish_machine
from benchmarks.timing import (
    RotatingTimes,
    command_line,
    load_module_at,
    time_rotating,
    write_json,
)
from inference.ensemble import DeepEnsembleFitConfig
from inference.fit import fit
from inference.gp import ExactGPFitConfig, SparseGPFitConfig, negative_log_marginal_likelihood
from models.ensemble import DeepEnsembleConfig, DeepEnsemblePolicy
from models.gp import (
    ExactGPConfig,
    ExactGPPolicy,
    SparseGPConfig,
    SparseGPPolicy,
    record_linear_algebra,
)

INPUT_DIM, ACTION_DIM = 43, 6


@dataclass(frozen=True, kw_only=True)
class GPBenchmarkConfig:
    """Sizes and repeats (defaults: the full run; :meth:`quick` the ``--quick`` one)."""

    exact_sizes: tuple[int, ...] = (500, 1000, 2000, 5000)
    """Training-set sizes `n` of the exact-GP marginal-likelihood timings."""
    cg_min_n: int = 2000
    """From this `n` on, the CG solver is timed too (it only pays off, if at all, for large n)."""
    converge_max_n: int = 1000
    """Whole default L-BFGS fits are timed up to this `n` (0: none)."""
    dims: tuple[int, ...] = (6, 18, 43, 60)
    """Input dimensions of the dimension sweep."""
    dim_n: int = 500
    """`n` of the dimension sweep."""
    fit_dims: bool = True
    """Also time a whole fit at every dimension."""
    sparse_sizes: tuple[int, ...] = (10_000, 100_000)
    """Training-set sizes of the sparse GP."""
    sparse_steps: int = 200
    """Minibatch steps of each sparse fit."""
    num_inducing: int = 256
    """Inducing points of the sparse GP."""
    repeats: int = 5
    """Repeats of each step timing below ``large_n`` (after one warm-up step)."""
    large_n: int = 5000
    """From this `n` on, exact-GP steps and ``predict`` calls take tens of seconds: they are
    timed ``large_n_repeats`` times, without a warm-up."""
    large_n_repeats: int = 3
    """Repeats (alternating Cholesky/CG; rounds of the controller timing) from ``large_n``."""
    controller_sizes: tuple[int, ...] = (1000, 5000)
    """Exact-GP training sizes of the controller timings."""
    controller_repeats: int = 20
    """Rotating rounds of the controller timings (below ``large_n``)."""
    controller_block_seconds: float = 0.1
    """Target seconds of one block of controller calls."""
    ensemble_members: tuple[int, ...] = (5, 25)
    """Deep-ensemble sizes of the controller timings."""
    ensemble_steps: int = 50
    """Fit steps of those ensembles (their speed does not depend on how well they fit)."""
    baseline_points: tuple[tuple[int, int], ...] = ((2000, 113),)
    """`(n, D)` sizes of the ``--baseline-rev`` step comparison."""
    baseline_kernels: tuple[str, ...] = ("rbf", "matern52")
    """Kernels of that comparison (the scaling study's ``gp_kernels``)."""
    baseline_rounds: int = 3
    """Rotating rounds of that comparison (one step per variant and round)."""

    def __post_init__(self) -> None:
        for name in (
            "cg_min_n",
            "dim_n",
            "sparse_steps",
            "num_inducing",
            "repeats",
            "large_n",
            "large_n_repeats",
            "controller_repeats",
            "ensemble_steps",
            "baseline_rounds",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"GPBenchmarkConfig: {name} must be an int >= 1, got {value!r}")
        if not self.controller_block_seconds > 0:
            raise ValueError(
                "GPBenchmarkConfig: controller_block_seconds must be > 0, got "
                f"{self.controller_block_seconds!r}"
            )
        value = self.converge_max_n
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(
                f"GPBenchmarkConfig: converge_max_n must be an int >= 0, got {value!r}"
            )

    @classmethod
    def quick(cls) -> GPBenchmarkConfig:
        """The ``--quick`` sizes (about 2 minutes)."""
        return cls(
            exact_sizes=(500, 1000),
            converge_max_n=500,
            dims=(6, 43),
            sparse_sizes=(10_000,),
            sparse_steps=30,
            num_inducing=128,
            repeats=3,
            controller_sizes=(1000,),
            controller_repeats=12,
        )


def make_problem(num_rows: int, input_dim: int, *, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Six smooth ridge functions ``sin(z w_a)`` of standard-normal ``z`` (``w_a ~ N(0, I / D)``,
    so ``z w_a`` has unit spread), observed through raw-scale inputs ``x = 2 z + 1``, plus
    noise of std 0.1. The weights depend on ``seed`` and ``input_dim`` only, not on ``num_rows``.
    """
    g = torch.Generator().manual_seed(seed)
    w = torch.randn(input_dim, ACTION_DIM, generator=g, dtype=torch.float64) / math.sqrt(input_dim)
    z = torch.randn(num_rows, input_dim, generator=g, dtype=torch.float64)
    noise = 0.1 * torch.randn(num_rows, ACTION_DIM, generator=g, dtype=torch.float64)
    return 2.0 * z + 1.0, torch.sin(z @ w) + noise


def statistic(repeats: int, alternating: bool = False) -> str:
    if repeats == 1:
        return "single run"
    return f"median of {repeats} runs" + (" (alternating Cholesky/CG)" if alternating else "")


def exact_gp_step(policy: ExactGPPolicy, record: dict[str, str]) -> Callable[[], None]:
    """One marginal-likelihood evaluation with its gradient under the policy's solver settings;
    the solver that ran goes to ``record["solver_used"]``."""
    model = policy.model

    def step() -> None:
        model.train()
        with record_linear_algebra() as used, policy.solver_settings():
            model.zero_grad(set_to_none=True)
            negative_log_marginal_likelihood(policy).backward()
        record["solver_used"] = used.solver_used

    return step


def conditioned_exact_gp(x, y, *, solver: str = "cholesky") -> ExactGPPolicy:
    policy = ExactGPPolicy(
        input_dim=x.shape[1], action_dim=ACTION_DIM, config=ExactGPConfig(solver=solver)
    )
    fit(policy, x, y, config=ExactGPFitConfig(max_steps=0), progress=False)
    return policy


def time_exact_steps(
    policies: dict[str, ExactGPPolicy], *, repeats: int, warmup: int
) -> tuple[RotatingTimes, dict[str, str]]:
    """Steps of the policies alternating (rotating order), ``repeats`` each after ``warmup``."""
    records: dict[str, dict[str, str]] = {name: {} for name in policies}
    steps = {name: exact_gp_step(p, records[name]) for name, p in policies.items()}
    for step in steps.values():
        for _ in range(warmup):
            step()
    times = time_rotating(steps, rounds=repeats, calls={name: 1 for name in steps})
    for policy in policies.values():
        policy.model.eval()
    return times, {name: r["solver_used"] for name, r in records.items()}


def bench_exact_n(
    sizes,
    converge_max_n: int,
    repeats: int,
    log,
    cg_min_n: int = 2000,
    large_n: int = 5000,
    large_n_repeats: int = 3,
) -> list[dict[str, Any]]:
    rows = []
    for n in sizes:
        solvers = ("cholesky", "cg") if n >= cg_min_n else ("cholesky",)  # CG pays off, if at
        x, y = make_problem(n, INPUT_DIM, seed=n)  # all, only for large n
        policies = {solver: conditioned_exact_gp(x, y, solver=solver) for solver in solvers}
        reps, warmup = (repeats, 1) if n < large_n else (large_n_repeats, 0)
        times, used = time_exact_steps(policies, repeats=reps, warmup=warmup)
        for solver in solvers:
            row = {"n": n, "input_dim": INPUT_DIM, "outputs": ACTION_DIM, "solver": solver}
            row.update({"solver_used": used[solver], "step_s": times.median(solver)})
            row.update({"step_repeats": reps, "statistic": statistic(reps, len(solvers) > 1)})
            row["step_s_all"] = times.per_round[solver]
            if solver == "cg":
                row["cholesky_over_cg"] = times.ratio("cholesky", "cg")
            if solver == "cholesky" and n <= converge_max_n:
                row.update(fit_to_convergence(x, y))
            rows.append(row)
            log(row)
        del policies
    return rows


def fit_to_convergence(x, y) -> dict[str, Any]:
    policy = ExactGPPolicy(input_dim=x.shape[1], action_dim=ACTION_DIM)
    start = time.perf_counter()
    result = fit(policy, x, y, config=ExactGPFitConfig(), progress=False)
    restart = result.details["restarts"][0]
    return {
        "fit_s": time.perf_counter() - start,
        "fit_evaluations": restart["evaluations"],
        "fit_iterations": restart["iterations"],
        "fit_converged": restart["converged"],
        "fit_solver_used": result.details["solver_used"],
        "fit_final_loss": result.details["final_loss"],
    }


def bench_exact_dim(dims, n: int, repeats: int, log, fit: bool = True) -> list[dict[str, Any]]:
    rows = []
    for d in dims:
        x, y = make_problem(n, d, seed=d)
        times, used = time_exact_steps(
            {"cholesky": conditioned_exact_gp(x, y)}, repeats=repeats, warmup=1
        )
        row = {"n": n, "input_dim": d, "outputs": ACTION_DIM, "solver": "cholesky"}
        row.update({"solver_used": used["cholesky"], "step_s": times.median("cholesky")})
        row.update({"step_repeats": repeats, "statistic": statistic(repeats)})
        row["step_s_all"] = times.per_round["cholesky"]
        if fit:
            row.update(fit_to_convergence(x, y))
        rows.append(row)
        log(row)
    return rows


def bench_sparse(sizes, num_steps: int, num_inducing: int, log):
    rows, last = [], None
    for n in sizes:
        x, y = make_problem(n + 2000, INPUT_DIM, seed=n)
        x_train, y_train, x_test, y_test = x[:n], y[:n], x[n:], y[n:]
        policy = SparseGPPolicy(
            input_dim=INPUT_DIM,
            action_dim=ACTION_DIM,
            config=SparseGPConfig(num_inducing=num_inducing),
        )
        config = SparseGPFitConfig(num_steps=num_steps, batch_size=1024)
        start = time.perf_counter()
        result = fit(policy, x_train, y_train, config=config, progress=False)
        total = time.perf_counter() - start
        loop = result.wall_time_s  # the training loop only (LossMonitor starts after the init)
        rmse = (policy.predict(x_test, num_samples=1).mean - y_test).square().mean().sqrt()
        baseline = (y_train.mean(0) - y_test).square().mean().sqrt()
        row = {
            "n": n,
            "input_dim": INPUT_DIM,
            "outputs": ACTION_DIM,
            "num_inducing": result.details["num_inducing"],
            "batch_size": result.details["batch_size"],
            "num_steps": num_steps,
            "num_epochs": result.details["num_epochs"],
            "init_s": total - loop,
            "step_s": loop / num_steps,
            "fit_s": total,
            "solver_used": result.details["solver_used"],
            "heldout_rmse": rmse.item(),
            "heldout_rmse_of_mean_predictor": baseline.item(),
        }
        rows.append(row)
        log(row)
        last = policy
    return rows, last


def bench_controllers(
    exact_sizes,
    sparse_policy,
    repeats: int,
    log,
    ensemble_members: tuple[int, ...] = (5, 25),
    ensemble_steps: int = 50,
    large_n: int = 5000,
    large_n_repeats: int = 3,
    block_seconds: float = 0.1,
) -> list[dict[str, Any]]:
    rows = []
    g = torch.Generator().manual_seed(7)
    one = torch.randn(1, INPUT_DIM, generator=g, dtype=torch.float64) * 2.0 + 1.0
    batch = torch.randn(16, INPUT_DIM, generator=g, dtype=torch.float64) * 2.0 + 1.0
    policies: list[tuple[str, dict[str, Any], Any]] = []
    for n in exact_sizes:
        x, y = make_problem(n, INPUT_DIM, seed=n)
        policies.append(("exact_gp", {"n": n, "dtype": "float64"}, conditioned_exact_gp(x, y)))
    if sparse_policy is not None:
        info = {"num_inducing": sparse_policy.num_inducing, "dtype": "float64"}
        policies.append(("sparse_gp", info, sparse_policy))
    x, y = make_problem(2000, INPUT_DIM, seed=1)
    for k in ensemble_members:
        policy = DeepEnsemblePolicy(
            input_dim=INPUT_DIM,
            action_dim=ACTION_DIM,
            config=DeepEnsembleConfig(num_members=k, hidden_sizes=(64, 64)),
        )
        fit(policy, x, y, config=DeepEnsembleFitConfig(num_steps=ensemble_steps), progress=False)
        info = {"num_members": k, "hidden_sizes": [64, 64], "dtype": "float32"}
        policies.append(("ensemble", info, policy))
    for family, info, policy in policies:
        setup_start = time.perf_counter()
        controller = policy.controller(num_samples=policy_samples(family, info), seed=0)
        setup = time.perf_counter() - setup_start
        q1, q16 = one.to(policy.dtype), batch.to(policy.dtype)
        row = {"family": family, **info, "num_samples": controller.num_samples}
        row["setup_s"] = setup
        # GPyTorch's predict re-factorises the training covariance every call: from large_n
        # points each call is a whole O(n^3) factorisation (the table shows its time), so fewer
        # rounds and no warm-up for it.
        big = family == "exact_gp" and info["n"] >= large_n
        rounds = large_n_repeats if big else repeats
        times = time_rotating(
            {
                "call_1": lambda c=controller, q=q1: c(q),
                "call_16": lambda c=controller, q=q16: c(q),
                "predict_1": lambda p=policy, q=q1: p.predict(q, num_samples=1),
            },
            rounds=rounds,
            block_seconds=block_seconds,
            calls={"predict_1": 1} if big else None,
        )
        for name in ("call_1", "call_16", "predict_1"):
            row[f"{name}_s"] = times.median(name)
        row["predict_repeats"] = rounds
        row["statistic"] = "single run" if rounds == 1 else f"median of {rounds} rotating rounds"
        row["predict_over_call_1"] = times.ratio("predict_1", "call_1")
        row["timing"] = times.to_json()
        rows.append(row)
        log(row)
    return rows


def policy_samples(family: str, info: dict[str, Any]) -> int:
    # The ensemble controller uses min(S, K) members: S = K evaluates the whole ensemble.
    return info["num_members"] if family == "ensemble" else 1


def bench_against_baseline(
    revision: str,
    points: tuple[tuple[int, int], ...],
    kernels: tuple[str, ...],
    rounds: int,
    log: Callable[[dict[str, Any]], None],
) -> list[dict[str, Any]]:
    """One exact-GP step of today's loss and of ``revision``'s, side by side (see the module
    docstring, part 5)."""
    import inference.gp

    baseline = load_module_at(revision, "inference/gp.py")
    # Importing the old module registered its fit routines with inference.fit: today's are put
    # back, so nothing but the timed loss comes from the old file.
    fit.register(ExactGPPolicy, inference.gp.fit_exact_gp)
    fit.register(SparseGPPolicy, inference.gp.fit_sparse_gp)
    rows = []
    for n, dim in points:
        x, y = make_problem(n, dim, seed=0)
        for kernel in kernels:
            policy = ExactGPPolicy(
                input_dim=dim, action_dim=ACTION_DIM, config=ExactGPConfig(kernel=kernel)
            )
            fit(policy, x, y, config=ExactGPFitConfig(max_steps=0), progress=False)
            model = policy.model
            values: dict[str, float] = {}

            def step(module: Any, name: str, policy=policy, model=model, values=values) -> None:
                model.train()
                with policy.solver_settings():
                    model.zero_grad(set_to_none=True)
                    loss = module.negative_log_marginal_likelihood(policy)
                    loss.backward()
                values[name] = float(loss.detach())

            times = time_rotating(
                {
                    "today": lambda step=step: step(inference.gp, "today"),
                    "baseline": lambda step=step: step(baseline, "baseline"),
                },
                rounds=rounds,
                calls={"today": 1, "baseline": 1},
            )
            model.eval()
            row = {
                "n": n,
                "input_dim": dim,
                "kernel": kernel,
                "baseline_rev": revision,
                "today_step_s": times.median("today"),
                "baseline_step_s": times.median("baseline"),
                "baseline_over_today": times.ratio("baseline", "today"),
                # The two losses are the same function: a speed-up that changed it is a bug.
                "loss_difference": abs(values["today"] - values["baseline"]),
                "rounds": rounds,
                "times": times.to_json(),
            }
            log(row)
            rows.append(row)
    return rows


def format_table(results: dict[str, Any]) -> str:
    lines = [f"threads={results['machine']['torch_threads']}  quick={results['meta']['quick']}"]
    if "exact_gp_vs_n" in results:
        lines.append("\nExact GP marginal likelihood (6 outputs)")
        lines.append(
            f"{'n':>6} {'D':>4} {'solver':>9} {'ran':>9} {'s/step':>9} {'runs':>4} {'fit s':>8} "
            f"{'evals':>6} {'conv':>5}   (fit: default L-BFGS, at most 100 iterations)"
        )
        for row in results["exact_gp_vs_n"] + results["exact_gp_vs_dim"]:
            fit_s = f"{row['fit_s']:8.1f}" if "fit_s" in row else f"{'-':>8}"
            evals = f"{row['fit_evaluations']:6d}" if "fit_s" in row else f"{'-':>6}"
            conv = f"{row['fit_converged']!s:>5}" if "fit_s" in row else f"{'-':>5}"
            lines.append(
                f"{row['n']:>6} {row['input_dim']:>4} {row['solver']:>9} {row['solver_used']:>9} "
                f"{row['step_s']:9.3f} {row['step_repeats']:>4} {fit_s} {evals} {conv}"
                + (
                    f"   Cholesky/CG {row['cholesky_over_cg']['of_medians']:.2f}x"
                    if "cholesky_over_cg" in row
                    else ""
                )
            )
        lines.append("\nSparse variational GP (minibatch ELBO)")
        lines.append(
            f"{'n':>7} {'M':>4} {'batch':>5} {'steps':>5} {'init s':>7} {'s/step':>7} {'fit s':>7} "
            f"{'rmse':>6} {'rmse0':>6}"
        )
        for row in results["sparse_gp"]:
            lines.append(
                f"{row['n']:>7} {row['num_inducing']:>4} {row['batch_size']:>5} "
                f"{row['num_steps']:>5} {row['init_s']:7.2f} {row['step_s']:7.4f} "
                f"{row['fit_s']:7.1f} "
                f"{row['heldout_rmse']:6.3f} {row['heldout_rmse_of_mean_predictor']:6.3f}"
            )
        lines.append("\nControllers, HalfCheetah-sized (43 inputs, 6 outputs), per call")
        lines.append(
            f"{'family':>10} {'size':>10} {'setup s':>8} {'1 obs ms':>9} {'16 obs ms':>9} "
            f"{'predict ms':>10} {'rounds':>6}"
        )
        for row in results["controllers"]:
            size = (
                f"n={row['n']}"
                if "n" in row
                else f"M={row['num_inducing']}"
                if "num_inducing" in row
                else f"K={row['num_members']}"
            )
            lines.append(
                f"{row['family']:>10} {size:>10} {row['setup_s']:8.3f} "
                f"{1e3 * row['call_1_s']:9.3f} {1e3 * row['call_16_s']:9.3f} "
                f"{1e3 * row['predict_1_s']:10.2f} "
                f"{row['predict_repeats']:>6}"
            )
    if "exact_gp_step_vs_baseline" in results:
        lines.append("\nExact GP step (loss + gradient), today against a baseline revision")
        lines.append(
            f"{'n':>6} {'D':>4} {'kernel':>9} {'today s':>8} {'base s':>8} {'base/today':>10} "
            f"{'rounds':>6} {'|dloss|':>8}"
        )
        for row in results["exact_gp_step_vs_baseline"]:
            lines.append(
                f"{row['n']:>6} {row['input_dim']:>4} {row['kernel']:>9} "
                f"{row['today_step_s']:8.3f} {row['baseline_step_s']:8.3f} "
                f"{row['baseline_over_today']['median_of_rounds']:10.2f} {row['rounds']:>6} "
                f"{row['loss_difference']:8.1e}   (baseline {row['baseline_rev']})"
            )
    return "\n".join(lines)


def run_gp_benchmark(
    config: GPBenchmarkConfig,
    log: Callable[[dict[str, Any]], None] | None = None,
    *,
    baseline_rev: str | None = None,
    baseline_only: bool = False,
) -> dict[str, Any]:
    """Run every part at the sizes of ``config`` (only the baseline comparison with
    ``baseline_only``; it runs where ``baseline_rev`` names a revision); ``log`` gets each row
    as it is measured."""
    if log is None:

        def log(row: dict[str, Any]) -> None:
            print(json.dumps(row), file=sys.stderr, flush=True)

    torch.manual_seed(0)
    started = time.perf_counter()
    results: dict[str, Any] = {
        "meta": {
            "benchmark": "bench_gp",
            "config": asdict(config),
            "quick": config == GPBenchmarkConfig.quick(),
            "problem": "six ridge functions sin(z w_a) + N(0, 0.1^2), z ~ N(0, I), x = 2 z + 1",
            "statistic": "median of repeats (alternating where compared); rows timed once say"
            ' "single run"',
        },
        "machine": describe_machine(),
    }
    if baseline_rev is not None:
        results["meta"]["baseline_rev"] = baseline_rev
        results["exact_gp_step_vs_baseline"] = bench_against_baseline(
            baseline_rev,
            config.baseline_points,
            config.baseline_kernels,
            config.baseline_rounds,
            log,
        )
    if baseline_only:
        finish_machine(results["machine"])
        results["meta"]["total_s"] = time.perf_counter() - started
        return results
    results["exact_gp_vs_n"] = bench_exact_n(
        config.exact_sizes,
        config.converge_max_n,
        config.repeats,
        log,
        config.cg_min_n,
        config.large_n,
        config.large_n_repeats,
    )
    results["exact_gp_vs_dim"] = bench_exact_dim(
        config.dims, config.dim_n, config.repeats, log, config.fit_dims
    )
    results["sparse_gp"], sparse_policy = bench_sparse(
        config.sparse_sizes, config.sparse_steps, config.num_inducing, log
    )
    results["controllers"] = bench_controllers(
        config.controller_sizes,
        sparse_policy,
        config.controller_repeats,
        log,
        config.ensemble_members,
        config.ensemble_steps,
        config.large_n,
        config.large_n_repeats,
        config.controller_block_seconds,
    )
    finish_machine(results["machine"])
    results["meta"]["total_s"] = time.perf_counter() - started
    return results


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.baseline_only and args.baseline_rev is None:
        parser.error("--baseline-only needs --baseline-rev REV")
    torch.set_num_threads(args.threads)
    config = GPBenchmarkConfig.quick() if args.quick else GPBenchmarkConfig()
    results = run_gp_benchmark(
        config, baseline_rev=args.baseline_rev, baseline_only=args.baseline_only
    )
    results["meta"]["command"] = command_line("python -m benchmarks.bench_gp", argv)
    print(format_table(results))
    write_json(args.output, results)
    print(f"\nwrote {args.output} ({results['meta']['total_s']:.0f} s)")
    return results


if __name__ == "__main__":
    raise SystemExit(run_command(PROG, main))
