"""One call per section of ``python -m benchmarks``: each runs an existing benchmark's function.

The benchmark modules are imported when their section runs, so choosing sections (``--only``)
loads only what they need.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from benchmarks.end_to_end import run_end_to_end
from benchmarks.suite_config import SECTIONS, BenchmarkSuiteConfig

__all__ = ["run_section"]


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
