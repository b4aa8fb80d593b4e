"""The end-to-end section: wall time of the main job and of every study profile.

Each job runs in a fresh process with one BLAS thread, as ``make run`` runs the main job.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmarks.suite_config import REPO_ROOT, EndToEndSectionConfig

__all__ = ["MAIN_JOB_ARGV", "StudyJob", "discover_study_jobs", "run_end_to_end", "time_study_job"]

#: The current main job (``make run``), timed in every mode but smoke.
MAIN_JOB_ARGV = ("-m", "studies.quickstart")


@dataclass(frozen=True)
class StudyJob:
    """One command whose wall time the end-to-end section measures."""

    study: str
    profile: str
    argv: tuple[str, ...]
    """Arguments after the Python interpreter."""


def discover_study_jobs(profiles: Sequence[str], *, package: str = "studies") -> list[StudyJob]:
    """The ``profiles`` of every study module in ``package`` that declares them.

    The convention of the studies: a study module declares a module-level mapping ``PROFILES`` from
    profile name (``"smoke"``, ``"default"``, ``"paper"``) to its config, and its CLI (``python -m
    studies.<name>``) takes ``--profile NAME``. Modules without ``PROFILES`` (such as the
    quickstart) are not studies and are skipped; the main job is timed separately. No study declares
    profiles yet, so for now this finds nothing.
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
