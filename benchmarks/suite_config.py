"""The settings of every section of ``python -m benchmarks`` in each mode (smoke, quick, full).

:meth:`BenchmarkSuiteConfig.for_mode` gives them; the runner (:mod:`benchmarks.suite`) passes each
section's part to its benchmark (:mod:`benchmarks.sections`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "MODES",
    "REPO_ROOT",
    "SECTIONS",
    "BenchmarkSuiteConfig",
    "EndToEndSectionConfig",
    "PredictiveSectionConfig",
    "TrainingSectionConfig",
]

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
    study_workers: int = 2
    """``--workers`` of the study runs (one process per core of the 2-core reference machine)."""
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
                # bench_gp's own full sizes with fewer repeats, whole fits only at n = 500 and
                # 60 sparse steps, to keep the section short; the alternating Cholesky/CG steps
                # and GPyTorch predicts at n = 5,000 (large_n_repeats) are not cut, since the
                # README quotes those ratios. The summary records each section's wall_time_s.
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
