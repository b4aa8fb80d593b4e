"""Every benchmark in one command: one summary table on stdout, one JSON file.

Run from the repository root::

    nice -n 5 .venv/bin/python -m benchmarks            # full: 15-20 minutes on 2 cores
    nice -n 5 .venv/bin/python -m benchmarks --quick    # a few minutes, a smoke check
    .venv/bin/python -m benchmarks --smoke              # seconds: structure only (the test)

Options: ``--only SECTION ...`` runs some sections; ``--output PATH`` (default
``benchmarks/results/summary.json``, ``summary_quick.json`` / ``summary_smoke.json`` for the
small modes); ``--note TEXT`` is stored with the machine description (say what else was
running); ``--verbose`` shows the benchmarks' own output.

Sections, each a call of an existing benchmark's function (their modules document what they
measure):

* ``predictive``: :func:`benchmarks.bench_predictive.run_predictive_benchmark` (BBB fast path
  against Pyro ``Predictive`` and a bare batched matmul; MC-dropout batched against looped);
* ``rollouts``: :func:`benchmarks.bench_rollouts.run_rollout_benchmark`;
* ``training``: :func:`benchmarks.bench_training.run_training_benchmark`;
* ``gp``: :func:`benchmarks.bench_gp.run_gp_benchmark` (exact and sparse GP fits, the GP and
  ensemble controllers);
* ``low_dim_envs``: ``benchmarks.bench_low_dim_envs.main``;
* ``mujoco_steps``: ``benchmarks.bench_mujoco_steps.main`` (env steps/s with the committed
  expert, medians over rotating rounds);
* ``end_to_end``: wall time of the main job (``python -m studies.quickstart``, what ``make run``
  runs) and of every study profile found by :func:`discover_study_jobs`.

Every figure in the table says what it was compared with, measured side by side in the same
run, the ratio, and the issue's target where it states one. The JSON holds the machine (CPU
model, cores, load average at start and end, versions, threads, git SHA, date:
:func:`benchmarks.machine.describe_machine`, as in every benchmark's own JSON), the settings of
the mode, every section's raw results and the table's rows.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import json
import math
import os
import pkgutil
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from benchmarks.machine import describe_machine, finish_machine
from benchmarks.timing import write_json

REPO_ROOT = Path(__file__).resolve().parents[1]
SECTIONS = (
    "predictive",
    "rollouts",
    "training",
    "gp",
    "low_dim_envs",
    "mujoco_steps",
    "end_to_end",
)
MODES = ("smoke", "quick", "full")
#: The current main job (``make run``), timed in every mode but smoke.
MAIN_JOB_ARGV = ("-m", "studies.quickstart")


# ---------------------------------------------------------------------------------------------
# Settings of the modes


@dataclass(frozen=True, kw_only=True)
class PredictiveSectionConfig:
    """Arguments of :func:`benchmarks.bench_predictive.run_predictive_benchmark`."""

    rounds: int = 20
    """Rotating rounds per case (every variant timed once per round; medians over rounds)."""
    block_seconds: float = 0.03
    """Target wall time of one block of calls."""
    hidden_sizes: tuple[tuple[int, ...], ...] = ((90, 30, 10), (100, 100))
    """BBB / MC-dropout architectures."""
    num_samples: int = 100
    """Posterior draws `S`."""
    num_rows: int = 20_000
    """Synthetic windows (the fits use the first 2,000)."""
    num_check_samples: int = 20_000
    """Draws of the controller-against-Pyro mean check."""
    include_thakur: bool = True
    """Also the thakur2019 ensemble's controller."""


@dataclass(frozen=True, kw_only=True)
class TrainingSectionConfig:
    """Arguments of :func:`benchmarks.bench_training.run_training_benchmark`."""

    repeats: int = 3
    """Fits per loss path and family."""
    epochs: int = 3
    """Epochs per measured fit."""
    min_run_time: float = 1.0
    """Seconds per one-step timing."""
    families: tuple[str, ...] = ("bbb", "mc_dropout", "thakur2019")
    """Families measured."""
    full_fit_families: tuple[str, ...] = ("bbb",)
    """Families whose whole default-length fit is timed once (measured, not projected)."""
    num_rows: int = 20_000
    """HalfCheetah-sized synthetic windows."""


@dataclass(frozen=True, kw_only=True)
class EndToEndSectionConfig:
    """Which jobs the end-to-end section times."""

    include_main_job: bool = True
    """Time the main job (``python -m studies.quickstart``)."""
    profiles: tuple[str, ...] = ("smoke", "default")
    """Study profiles to time, for every study that declares them (:func:`discover_study_jobs`)."""
    repeats: int = 3
    """Runs per job (the median is reported)."""


@dataclass(frozen=True, kw_only=True)
class BenchmarkSuiteConfig:
    """Settings of every section for one mode (build them with :meth:`for_mode`)."""

    mode: str
    """``"smoke"``, ``"quick"`` or ``"full"``."""
    predictive: PredictiveSectionConfig
    rollouts: Any  # benchmarks.bench_rollouts.RolloutBenchmarkConfig (imported lazily)
    training: TrainingSectionConfig
    gp: Any  # benchmarks.bench_gp.GPBenchmarkConfig (imported lazily)
    low_dim_envs_argv: tuple[str, ...]
    """Arguments of ``bench_low_dim_envs.main`` (its own ``--quick`` or full sizes)."""
    mujoco_steps_argv: tuple[str, ...]
    """Arguments of ``bench_mujoco_steps.main``."""
    end_to_end: EndToEndSectionConfig
    sections: tuple[str, ...] = SECTIONS
    """The sections to run, in this order."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(
                f"BenchmarkSuiteConfig: mode must be one of {MODES}, got {self.mode!r}"
            )
        unknown = sorted(set(self.sections) - set(SECTIONS))
        if unknown:
            raise ValueError(f"BenchmarkSuiteConfig: unknown sections {unknown}; known: {SECTIONS}")

    @classmethod
    def for_mode(cls, mode: str, *, sections: Sequence[str] | None = None) -> BenchmarkSuiteConfig:
        """The settings of ``mode`` (``"smoke"``, ``"quick"``, ``"full"``)."""
        from benchmarks.bench_gp import GPBenchmarkConfig
        from benchmarks.bench_rollouts import RolloutBenchmarkConfig

        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        chosen = SECTIONS if sections is None else tuple(sections)
        if mode == "full":
            return cls(
                mode=mode,
                predictive=PredictiveSectionConfig(),
                rollouts=RolloutBenchmarkConfig(),
                training=TrainingSectionConfig(),
                # bench_gp's own full run takes ~25 minutes; the same sizes with fewer repeats,
                # whole fits only at n = 500 and 60 sparse steps keep this section at 7-12
                # (most of it the 3 alternating Cholesky/CG steps and 3 GPyTorch predicts at
                # n = 5,000: large_n_repeats, not cut, as the README quotes those ratios).
                gp=GPBenchmarkConfig(
                    converge_max_n=500,
                    sparse_steps=60,
                    repeats=3,
                    controller_repeats=5,
                ),
                low_dim_envs_argv=(),
                mujoco_steps_argv=(
                    "--domains",
                    "HalfCheetah",
                    "Swimmer",
                    "--steps",
                    "1000",
                    "--batch",
                    "10",
                    "--rounds",
                    "5",
                ),
                end_to_end=EndToEndSectionConfig(),
                sections=chosen,
            )
        if mode == "quick":
            return cls(
                mode=mode,
                predictive=PredictiveSectionConfig(
                    rounds=7,
                    block_seconds=0.02,
                    hidden_sizes=((90, 30, 10),),
                    num_rows=2000,
                    include_thakur=False,
                ),
                rollouts=RolloutBenchmarkConfig.quick(),
                training=TrainingSectionConfig(
                    repeats=1, epochs=1, min_run_time=0.2, full_fit_families=()
                ),
                gp=GPBenchmarkConfig(
                    exact_sizes=(500, 1000),
                    converge_max_n=0,
                    dims=(6, 60),
                    dim_n=300,
                    fit_dims=False,
                    sparse_sizes=(10_000,),
                    sparse_steps=20,
                    num_inducing=128,
                    repeats=2,
                    controller_sizes=(1000,),
                    controller_repeats=5,
                    ensemble_steps=20,
                ),
                low_dim_envs_argv=("--quick",),
                mujoco_steps_argv=(
                    "--domains",
                    "HalfCheetah",
                    "--steps",
                    "200",
                    "--batch",
                    "10",
                    "--rounds",
                    "3",
                ),
                end_to_end=EndToEndSectionConfig(profiles=("smoke",), repeats=1),
                sections=chosen,
            )
        return cls(
            mode=mode,
            predictive=PredictiveSectionConfig(
                rounds=2,
                block_seconds=0.002,
                hidden_sizes=((16,),),
                num_samples=4,
                num_rows=300,
                num_check_samples=200,
                include_thakur=False,
            ),
            rollouts=RolloutBenchmarkConfig.smoke(),
            training=TrainingSectionConfig(
                repeats=1,
                epochs=1,
                min_run_time=0.005,
                families=("bbb",),
                full_fit_families=(),
                num_rows=512,
            ),
            gp=GPBenchmarkConfig(
                exact_sizes=(40,),
                cg_min_n=10**9,
                converge_max_n=0,
                dims=(6,),
                dim_n=40,
                fit_dims=False,
                sparse_sizes=(300,),
                sparse_steps=3,
                num_inducing=8,
                repeats=1,
                controller_sizes=(40,),
                controller_repeats=1,
                ensemble_members=(2,),
                ensemble_steps=2,
            ),
            low_dim_envs_argv=("--smoke",),
            mujoco_steps_argv=(
                "--domains",
                "HalfCheetah",
                "--steps",
                "5",
                "--batch",
                "2",
                "--rounds",
                "1",
            ),
            end_to_end=EndToEndSectionConfig(
                include_main_job=False, profiles=("smoke",), repeats=1
            ),
            sections=chosen,
        )


# ---------------------------------------------------------------------------------------------
# End to end: the main job and the study profiles


@dataclass(frozen=True)
class StudyJob:
    """One command whose wall time the end-to-end section measures."""

    study: str
    profile: str
    argv: tuple[str, ...]
    """Arguments after the Python interpreter."""


def discover_study_jobs(profiles: Sequence[str], *, package: str = "studies") -> list[StudyJob]:
    """The ``profiles`` of every study module in ``package`` that declares them.

    The convention (``shared/design/architecture.md``, section 5): a study module declares a
    module-level mapping ``PROFILES`` from profile name (``"smoke"``, ``"default"``, ``"paper"``)
    to its config, and its CLI (``python -m studies.<name>``) takes ``--profile NAME``. Modules
    without ``PROFILES`` (such as the quickstart) are not studies and are skipped; the main job
    is timed separately. No study declares profiles yet, so for now this finds nothing.
    """
    root = importlib.import_module(package)
    jobs = []
    for info in sorted(pkgutil.iter_modules(root.__path__), key=lambda m: m.name):
        if info.ispkg or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{package}.{info.name}")
        declared = getattr(module, "PROFILES", None)
        if not isinstance(declared, dict):
            continue
        for profile in profiles:
            if profile in declared:
                argv = ("-m", f"{package}.{info.name}", "--profile", profile)
                jobs.append(StudyJob(study=info.name, profile=profile, argv=argv))
    return jobs


def time_study_job(job: StudyJob, *, repeats: int, cwd: Path = REPO_ROOT) -> dict[str, Any]:
    """Wall time of ``repeats`` runs of the job in fresh processes (one thread, as ``make run``)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    times, returncodes, error = [], [], None
    for _ in range(repeats):
        start = time.perf_counter()
        done = subprocess.run(
            [sys.executable, *job.argv], cwd=cwd, env=env, capture_output=True, text=True
        )
        times.append(time.perf_counter() - start)
        returncodes.append(done.returncode)
        if done.returncode != 0:
            error = done.stderr[-2000:]
            break
    return {
        "study": job.study,
        "profile": job.profile,
        "command": " ".join(["python", *job.argv]),
        "repeats": len(times),
        "wall_s_median": statistics.median(times),
        "wall_s_all": times,
        "returncodes": returncodes,
        "ok": error is None,
        **({"stderr_tail": error} if error is not None else {}),
    }


def run_end_to_end(config: EndToEndSectionConfig, log: Callable[[str], None]) -> dict[str, Any]:
    jobs = []
    if config.include_main_job:
        jobs.append(StudyJob(study="quickstart", profile="main job", argv=MAIN_JOB_ARGV))
    jobs += discover_study_jobs(config.profiles)
    rows = []
    for job in jobs:
        log(f"  end to end: {' '.join(job.argv)} x {config.repeats}")
        rows.append(time_study_job(job, repeats=config.repeats))
    failed = [r["command"] for r in rows if not r["ok"]]
    if failed:
        raise RuntimeError(f"end-to-end jobs failed: {failed}")
    return {"profiles_looked_for": list(config.profiles), "jobs": rows}


# ---------------------------------------------------------------------------------------------
# Sections


def run_section(name: str, config: BenchmarkSuiteConfig, log: Callable[[str], None]) -> Any:
    """Run one section at the settings of ``config``; returns its raw results."""
    if name == "predictive":
        from benchmarks.bench_predictive import run_predictive_benchmark

        return run_predictive_benchmark(**asdict(config.predictive), include_svi=False)
    if name == "rollouts":
        from benchmarks.bench_rollouts import run_rollout_benchmark

        return run_rollout_benchmark(config.rollouts, log=log)
    if name == "training":
        from benchmarks.bench_training import run_training_benchmark

        return run_training_benchmark(**asdict(config.training))
    if name == "gp":
        from benchmarks.bench_gp import run_gp_benchmark

        return run_gp_benchmark(config.gp, log=lambda row: log(f"  gp: {json.dumps(row)}"))
    if name == "low_dim_envs":
        from benchmarks import bench_low_dim_envs

        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "low_dim_envs.json"
            bench_low_dim_envs.main([*config.low_dim_envs_argv, "--output", str(out)])
            return json.loads(out.read_text())
    if name == "mujoco_steps":
        from benchmarks import bench_mujoco_steps

        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "mujoco_steps.json"
            bench_mujoco_steps.main([*config.mujoco_steps_argv, "--out", str(out)])
            return json.loads(out.read_text())
    if name == "end_to_end":
        return run_end_to_end(config.end_to_end, log)
    raise ValueError(f"unknown section {name!r}; known: {SECTIONS}")


# ---------------------------------------------------------------------------------------------
# The summary table


@dataclass(frozen=True)
class SummaryRow:
    """One figure of the summary table."""

    section: str
    figure: str
    """What was measured."""
    value: float
    unit: str
    compared_with: str = ""
    """What it was compared with, side by side in the same run (empty: no comparison)."""
    ratio: float | None = None
    ratio_meaning: str = ""
    """How to read the ratio, e.g. ``"x faster"`` or ``"x the time"``."""
    target: str = ""
    """The issue's target, if it states one."""
    meets_target: bool | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def _ms(seconds: float) -> float:
    return 1e3 * seconds


def _rounds_extra(row: dict[str, Any], key: str) -> dict[str, Any]:
    """The per-round view of a rotating-rounds ratio (absent from results of older versions)."""
    ratio = row.get("ratios", {}).get(key)
    if ratio is None:
        return {}
    return {
        "rounds": row["timing"]["rounds"],
        "ratio_median_of_rounds": ratio["median_of_rounds"],
        "ratio_min_of_rounds": ratio["min_of_rounds"],
        "ratio_max_of_rounds": ratio["max_of_rounds"],
    }


def collect_predictive_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    for row in result["predictive"]:
        s = row["seconds"]
        arch = f"{row['family']} {'-'.join(map(str, row['hidden_sizes']))}, S={row['num_samples']}"
        if row["family"] == "bbb":
            fast = s["controller"]
            label = f"BBB fast path, 1 obs ({arch})"
            for key, name, ratio_key in (
                (
                    "pyro_predictive_parallel",
                    "Predictive(parallel=True)",
                    "speedup_vs_predictive_parallel",
                ),
                (
                    "pyro_predictive_serial",
                    "Predictive(parallel=False)",
                    "speedup_vs_predictive_serial",
                ),
            ):
                parallel = key.endswith("parallel")
                ratio = s[key] / fast
                rows.append(
                    SummaryRow(
                        "predictive",
                        label,
                        _ms(fast),
                        "ms",
                        f"{name} {_ms(s[key]):.2f} ms",
                        ratio,
                        "x faster",
                        ">= 50x faster" if parallel else "",
                        (ratio >= 50) if parallel else None,
                        extra=_rounds_extra(row, ratio_key),
                    )
                )
            ratio = fast / s["bare_baddbmm"]
            rows.append(
                SummaryRow(
                    "predictive",
                    label,
                    _ms(fast),
                    "ms",
                    f"bare batched matmul {_ms(s['bare_baddbmm']):.3f} ms",
                    ratio,
                    "x the time",
                    "within 3x",
                    ratio <= 3,
                    extra=_rounds_extra(row, "controller_over_bare"),
                )
            )
            if "controller_network_only" in s:  # summaries from before it was measured lack it
                network = s["controller_network_only"]
                rows.append(
                    SummaryRow(
                        "predictive",
                        f"BBB fast path, network only, 1 obs ({arch})",
                        _ms(network),
                        "ms",
                        f"bare batched matmul {_ms(s['bare_baddbmm']):.3f} ms",
                        s["bare_baddbmm"] / network,
                        "x faster",
                        extra=_rounds_extra(row, "bare_over_controller_network"),
                    )
                )
            rows.append(
                SummaryRow(
                    "predictive",
                    f"BBB fast path, 16 obs ({arch})",
                    _ms(s["controller_batch16"]),
                    "ms",
                    f"16 calls of 1 obs {16 * _ms(fast):.2f} ms",
                    16 * fast / s["controller_batch16"],
                    "x faster",
                )
            )
            rows.append(
                SummaryRow(
                    "predictive",
                    f"BBB policy.predict, fresh draws, 1 obs ({arch})",
                    _ms(s["predict_fresh_draws"]),
                    "ms",
                    f"fast path {_ms(fast):.3f} ms",
                    s["predict_fresh_draws"] / fast,
                    "x the time",
                    extra=_rounds_extra(row, "predict_fresh_draws_over_controller"),
                )
            )
        elif row["family"] == "mc_dropout":
            rows.append(
                SummaryRow(
                    "predictive",
                    f"MC-dropout batched, 1 obs ({arch})",
                    _ms(s["controller"]),
                    "ms",
                    f"Python loop over masks {_ms(s['python_loop_over_masks']):.2f} ms",
                    s["python_loop_over_masks"] / s["controller"],
                    "x faster",
                    extra=_rounds_extra(row, "speedup_vs_python_loop"),
                )
            )
        elif row["family"] == "thakur2019":
            key = "pyro_predictive_one_pass_of_25_members"
            rows.append(
                SummaryRow(
                    "predictive",
                    f"thakur2019 25-member controller, 1 obs ({arch})",
                    _ms(s["controller"]),
                    "ms",
                    f"Pyro Predictive, one pass {_ms(s[key]):.2f} ms",
                    s[key] / s["controller"],
                    "x faster",
                    extra=_rounds_extra(row, "speedup_vs_pyro_one_pass"),
                )
            )
    return rows


def collect_gp_controller_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    for row in result["controllers"]:
        if row["family"] == "exact_gp":
            label = f"exact GP controller, n={row['n']:,}, 1 obs"
            if row.get("predict_repeats") == 1:
                label += " (single run)"
        elif row["family"] == "sparse_gp":
            label = f"sparse GP controller, M={row['num_inducing']}, 1 obs"
        else:
            label = f"deep ensemble controller, K={row['num_members']}, 1 obs"
        rows.append(
            SummaryRow(
                "predictive",
                label,
                _ms(row["call_1_s"]),
                "ms",
                f"policy.predict {_ms(row['predict_1_s']):.2f} ms",
                row["predict_1_s"] / row["call_1_s"],
                "x faster",
                extra={
                    "call_16_ms": _ms(row["call_16_s"]),
                    "setup_s": row["setup_s"],
                    "predict_repeats": row.get("predict_repeats"),
                    **(
                        {"ratio_median_of_rounds": row["predict_over_call_1"]["median_of_rounds"]}
                        if "predict_over_call_1" in row
                        else {}
                    ),
                },
            )
        )
    return rows


def collect_rollout_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    for row in result["cases"]:
        v = row["variants"]
        label = (
            f"{row['domain']} rollout, {row['num_episodes']} episodes x {row['horizon']} steps, "
            f"BBB S={row['num_samples']} ({row['input_dim']} in, {row['action_dim']} out)"
        )
        target = row["target_policy_over_physics"]
        rows.append(
            SummaryRow(
                "rollouts",
                label,
                v["bbb"]["episodes_per_s"],
                "episodes/s",
                f"random actions {v['random_actions']['episodes_per_s']:.1f} episodes/s",
                row["policy_over_physics"],
                "policy time / physics time",
                "" if target is None else f"<= {target:g}",
                row.get("meets_target"),
            )
        )
        replayed = v["bbb_actions_replayed"]
        rows.append(
            SummaryRow(
                "rollouts",
                label,
                v["bbb"]["episodes_per_s"],
                "episodes/s",
                f"BBB's actions replayed {replayed['episodes_per_s']:.1f} episodes/s",
                row["policy_over_physics_same_actions"],
                "policy time / physics time",
            )
        )
    return rows


def collect_training_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    for row in result["fits"]:
        fused, pyro_path = row["fused"], row["pyro"]
        rows.append(
            SummaryRow(
                "training",
                f"SVI steps/s, {row['family']}, N={row['num_data']:,}, batch {row['batch_size']}",
                fused["steps_per_second_median"],
                "steps/s",
                f"Pyro ELBO loss {pyro_path['steps_per_second_median']:.1f} steps/s",
                # Older results lack the ratio of the medians: computed from the same medians.
                fused["steps_per_second_median"] / pyro_path["steps_per_second_median"],
                "x faster",
                extra={"ratio_median_of_rounds": row["speedup_fused_over_pyro_median"]},
            )
        )
    projected = {row["family"]: row["fused"]["projected_full_fit_s"] for row in result["fits"]}
    for row in result.get("full_fits", []):
        rows.append(
            SummaryRow(
                "training",
                f"whole {row['family']} fit on {row['num_data']:,} windows "
                f"({row['num_epochs']} epochs, {row['num_steps']:,} steps)",
                row["wall_time_s"],
                "s",
                f"projected from the short fits {projected[row['family']]:.0f} s"
                if row["family"] in projected
                else "",
                row["wall_time_s"] / projected[row["family"]]
                if row["family"] in projected
                else None,
                "x the projection",
            )
        )
    for row in result["fits"]:
        if not any(r["family"] == row["family"] for r in result.get("full_fits", [])):
            rows.append(
                SummaryRow(
                    "training",
                    f"{row['family']} default fit on {row['num_data']:,} windows "
                    f"({row['default_epochs']} epochs), projected",
                    row["fused"]["projected_full_fit_s"],
                    "s",
                )
            )
    return rows


def collect_gp_fit_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    by_n = result["exact_gp_vs_n"]
    smallest = min(
        (r for r in by_n if r["solver"] == "cholesky"), key=lambda r: r["n"], default=None
    )
    cholesky = {r["n"]: r for r in by_n if r["solver"] == "cholesky"}
    for row in by_n:
        label = (
            f"exact GP marginal-likelihood step, n={row['n']:,}, D={row['input_dim']} "
            f"({row['solver_used']}" + (", single run)" if row.get("step_repeats") == 1 else ")")
        )
        extra: dict[str, Any] = {"step_repeats": row.get("step_repeats")}
        if row["solver"] == "cg" and row["n"] in cholesky:
            base = cholesky[row["n"]]
            compared = f"Cholesky at the same n {base['step_s']:.3f} s"
            ratio, meaning = base["step_s"] / row["step_s"], "x faster"
            if "cholesky_over_cg" in row:  # alternating runs (absent from older results)
                extra["ratio_median_of_rounds"] = row["cholesky_over_cg"]["median_of_rounds"]
        elif smallest is not None and row is not smallest:
            compared = f"n={smallest['n']:,} {smallest['step_s']:.3f} s"
            ratio, meaning = row["step_s"] / smallest["step_s"], "x the time"
        else:
            compared, ratio, meaning = "", None, ""
        rows.append(
            SummaryRow("training", label, row["step_s"], "s", compared, ratio, meaning, extra=extra)
        )
    sweeps = [(row, "n sweep") for row in by_n]
    sweeps += [(row, "D sweep") for row in result["exact_gp_vs_dim"]]
    for row, sweep in sweeps:
        if "fit_s" in row:
            rows.append(
                SummaryRow(
                    "training",
                    f"exact GP whole fit (L-BFGS, <= 100 iterations), n={row['n']:,}, "
                    f"D={row['input_dim']} ({sweep})",
                    row["fit_s"],
                    "s",
                    extra={
                        "evaluations": row["fit_evaluations"],
                        "converged": row["fit_converged"],
                    },
                )
            )
    by_dim = result["exact_gp_vs_dim"]
    lowest = min(by_dim, key=lambda r: r["input_dim"], default=None)
    for row in by_dim:
        compare = lowest is not None and row is not lowest
        rows.append(
            SummaryRow(
                "training",
                f"exact GP marginal-likelihood step, n={row['n']:,}, D={row['input_dim']}",
                row["step_s"],
                "s",
                f"D={lowest['input_dim']} {lowest['step_s']:.3f} s" if compare else "",
                row["step_s"] / lowest["step_s"] if compare else None,
                "x the time" if compare else "",
            )
        )
    sparse = result["sparse_gp"]
    first = sparse[0] if sparse else None
    for row in sparse:
        compare = first is not None and row is not first
        rows.append(
            SummaryRow(
                "training",
                f"sparse GP fit, n={row['n']:,}, M={row['num_inducing']}, "
                f"{row['num_steps']} steps of {row['batch_size']}",
                row["fit_s"],
                "s",
                f"n={first['n']:,} {first['fit_s']:.1f} s" if compare else "",
                row["fit_s"] / first["fit_s"] if compare else None,
                "x the time" if compare else "",
                extra={
                    "step_s": row["step_s"],
                    "init_s": row["init_s"],
                    "heldout_rmse": row["heldout_rmse"],
                    "heldout_rmse_of_mean_predictor": row["heldout_rmse_of_mean_predictor"],
                },
            )
        )
    return rows


def collect_low_dim_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    for row in result["sliding_block_step"]:
        if row["B"] == 100:
            rows.append(
                SummaryRow(
                    "envs",
                    "sliding block batched step, B=100",
                    row["step_us"],
                    "us",
                    f"its vectorised dynamics alone {row['dynamics_only_us']:.1f} us",
                    row["step_us"] / row["dynamics_only_us"],
                    "x the time",
                )
            )
    linear = result["rollout_overhead"]["linear"]
    rows.append(
        SummaryRow(
            "envs",
            "sliding block rollout(), 100 episodes, linear policy",
            linear["rollout_ms_per_batch"],
            "ms",
            f"bare env loop {linear['bare_loop_ms_per_batch']:.2f} ms",
            linear["rollout_ms_per_batch"] / linear["bare_loop_ms_per_batch"],
            "x the time",
        )
    )
    expert = result["furuta_expert"]
    worst = min(expert["contexts"], key=lambda c: c["success_rate"])
    rows.append(
        SummaryRow(
            "envs",
            f"Furuta expert swing-up success, {expert['episodes_per_context']} episodes x "
            f"{len(expert['contexts'])} contexts (lowest context)",
            worst["success_rate"],
            "fraction",
        )
    )
    return rows


def collect_mujoco_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    by = {(r["domain"], r["variant"]): r for r in result["results"]}
    # Results of older versions hold the best of `repeats` sequential runs, not rounds.
    if "rounds" in result:
        statistic = (
            "single run" if result["rounds"] == 1 else f"median of {result['rounds']} rounds"
        )
    else:
        statistic = f"best of {result['repeats']}"
    for domain in dict.fromkeys(r["domain"] for r in result["results"]):
        single = by.get((domain, "gym.make single"))
        for (d, variant), row in by.items():
            if d != domain or not variant.startswith(("batched B=", "mujoco.rollout")):
                continue
            if variant == "batched B=1":
                continue
            per_round = row.get("rate_over_gym_single")
            extra = (
                {
                    "rounds": result["rounds"],
                    "ratio_median_of_rounds": per_round["median_of_rounds"],
                }
                if per_round is not None and single
                else {}
            )
            rows.append(
                SummaryRow(
                    "envs",
                    f"{domain} env steps/s with the expert, {variant} ({statistic})",
                    row["env_steps_per_second"],
                    "steps/s",
                    f"gym.make single {single['env_steps_per_second']:.0f} steps/s"
                    if single
                    else "",
                    row["env_steps_per_second"] / single["env_steps_per_second"]
                    if single
                    else None,
                    "x the rate" if single else "",
                    extra=extra,
                )
            )
    return rows


def collect_end_to_end_rows(result: dict[str, Any]) -> list[SummaryRow]:
    return [
        SummaryRow(
            "end to end",
            f"{job['command']} ({job['profile']}), wall time, median of {job['repeats']}",
            job["wall_s_median"],
            "s",
        )
        for job in result["jobs"]
    ]


def collect_rows(sections: dict[str, dict[str, Any]]) -> list[SummaryRow]:
    """The summary table's rows from the sections that ran (and did not fail)."""

    def ok(name: str) -> dict[str, Any] | None:
        entry = sections.get(name)
        return None if entry is None or "error" in entry else entry["result"]

    rows: list[SummaryRow] = []
    collectors = [
        ("predictive", collect_predictive_rows),
        ("gp", collect_gp_controller_rows),
        ("rollouts", collect_rollout_rows),
        ("training", collect_training_rows),
        ("gp", collect_gp_fit_rows),
        ("low_dim_envs", collect_low_dim_rows),
        ("mujoco_steps", collect_mujoco_rows),
        ("end_to_end", collect_end_to_end_rows),
    ]
    for name, collect in collectors:
        result = ok(name)
        if result is not None:
            rows += collect(result)
    return rows


def _format_value(value: float, unit: str) -> str:
    if unit == "fraction":
        return f"{value:.4f}"
    magnitude = abs(value)
    digits = 3 if magnitude < 1 else 2 if magnitude < 10 else 1 if magnitude < 1000 else 0
    return f"{value:,.{digits}f} {unit}"


def format_summary_table(rows: Sequence[SummaryRow]) -> str:
    """The table as Markdown (it reads as plain text too)."""
    lines = [
        "| figure | measured | compared with (same run) | ratio | target |",
        "|---|---:|---|---:|---|",
    ]
    section = None
    for row in rows:
        if row.section != section:
            section = row.section
            lines.append(f"| **{section}** | | | | |")
        ratio = "" if row.ratio is None else f"{row.ratio:,.2f} {row.ratio_meaning}"
        if row.ratio is not None and "ratio_median_of_rounds" in row.extra:
            ratio += f" (per-round median {row.extra['ratio_median_of_rounds']:,.2f})"
        target = row.target
        if row.meets_target is not None:
            target += " (met)" if row.meets_target else " (MISSED)"
        lines.append(
            f"| {row.figure} | {_format_value(row.value, row.unit)} | {row.compared_with} | "
            f"{ratio} | {target} |"
        )
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# The run


def check_finite(value: Any, path: str = "") -> None:
    """``ValueError`` naming the first NaN or inf in a JSON-ready structure."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"summary: {path or 'value'} is {value}")
    if isinstance(value, dict):
        for key, item in value.items():
            check_finite(item, f"{path}.{key}" if path else str(key))
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            check_finite(item, f"{path}[{i}]")


def run_suite(
    config: BenchmarkSuiteConfig,
    *,
    note: str | None = None,
    command: str | None = None,
    verbose: bool = False,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the sections of ``config``; returns the summary (machine, sections, table rows).

    A section that raises is recorded with its error and the others still run.
    """
    import torch

    log = log or (lambda message: print(message, file=sys.stderr, flush=True))
    torch.set_num_threads(1)  # every benchmark also sets it; recorded in the machine block
    started = time.perf_counter()
    machine = describe_machine()
    if note:
        machine["note"] = note
    sections: dict[str, dict[str, Any]] = {}
    for name in config.sections:
        log(f"[{datetime.now(UTC):%H:%M:%S}] {name} ...")
        section_start = time.perf_counter()
        captured = io.StringIO()
        try:
            with contextlib.redirect_stdout(sys.stdout if verbose else captured):
                result = run_section(name, config, log)
            sections[name] = {"result": result}
        except Exception as err:  # recorded; the other sections still run
            sections[name] = {"error": f"{type(err).__name__}: {err}"}
            log(traceback.format_exc())
        sections[name]["wall_time_s"] = time.perf_counter() - section_start
        log(f"[{datetime.now(UTC):%H:%M:%S}] {name} done in {sections[name]['wall_time_s']:.0f} s")
    finish_machine(machine)
    rows = collect_rows(sections)
    summary = {
        "suite": "unsure benchmarks (issue 6)",
        "mode": config.mode,
        "command": command,
        "machine": machine,
        "config": asdict(config),
        "wall_time_s": time.perf_counter() - started,
        "sections": sections,
        "figures": [asdict(row) for row in rows],
        "failed_sections": [name for name, entry in sections.items() if "error" in entry],
    }
    check_finite(summary)
    return summary


def format_run_header(summary: dict[str, Any]) -> str:
    """One line: mode, duration, machine, load, git state, date and the note."""
    machine = summary["machine"]
    return (
        f"unsure benchmarks, {summary['mode']} mode ({summary['wall_time_s'] / 60:.1f} min, "
        f"{machine['date_utc']}): {machine['cpu_model']}, {machine['cpu_count']} cores, torch "
        f"{machine['versions']['torch']} with {machine['torch_threads']} thread(s), load average "
        f"{machine['load_average_at_start'][0]:.2f} at start, "
        f"{machine['load_average_at_end'][0]:.2f} at end, git {str(machine['git_sha'])[:10]}"
        + (" (tracked changes)" if machine["git_tracked_changes"] else "")
        + (f"; note: {machine['note']}" if machine.get("note") else "")
    )


def default_output(mode: str) -> Path:
    name = "summary.json" if mode == "full" else f"summary_{mode}.json"
    return REPO_ROOT / "benchmarks" / "results" / name


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks", description=__doc__.split("\n\n")[0]
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--quick", action="store_true", help="a few minutes: a smoke check")
    group.add_argument("--smoke", action="store_true", help="seconds: tiny sizes, structure only")
    parser.add_argument("--only", nargs="+", choices=SECTIONS, default=None, help="sections to run")
    parser.add_argument("--output", type=Path, default=None, help="summary JSON path")
    parser.add_argument("--note", default=None, help="stored with the machine (what else ran)")
    parser.add_argument("--verbose", action="store_true", help="show the benchmarks' own output")
    parser.add_argument(
        "--from-json",
        type=Path,
        default=None,
        metavar="SUMMARY",
        help="run nothing: print the table of a saved summary (its rows rebuilt by this version)",
    )
    args = parser.parse_args(argv)
    if args.from_json is not None:
        summary = json.loads(args.from_json.read_text())
        print(format_run_header(summary))
        print()
        print(format_summary_table(collect_rows(summary["sections"])))
        return 0
    mode = "smoke" if args.smoke else "quick" if args.quick else "full"
    config = BenchmarkSuiteConfig.for_mode(mode, sections=args.only)
    command = " ".join(["python -m benchmarks", *(sys.argv[1:] if argv is None else argv)])
    summary = run_suite(config, note=args.note, command=command, verbose=args.verbose)
    print(format_run_header(summary))
    print()
    print(format_summary_table([SummaryRow(**row) for row in summary["figures"]]))
    output = args.output or default_output(mode)
    write_json(output, summary, indent=1)
    print(f"\nwrote {output}")
    if summary["failed_sections"]:
        print(f"FAILED sections: {summary['failed_sections']}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
