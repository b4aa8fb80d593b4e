"""The end-to-end section: wall time of the main job and of every study profile.

Each job runs in a fresh process with one BLAS thread, as ``make run`` runs the main job.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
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
    fresh_run_dir: bool = False
    """Append ``--out DIR --cache-dir DIR`` with new, empty directories to every repeat, so that
    no repeat resumes an earlier one's run or reuses its cached fits."""


def discover_study_jobs(
    profiles: Sequence[str], *, workers: int = 2, studies: Mapping[str, Any] | None = None
) -> list[StudyJob]:
    """The ``profiles`` of every registered study (:mod:`studies.registry`) that declares them,
    each run through the runner's CLI: ``python -m studies run STUDY --profile P --workers N``
    (without a report or progress bar), in a fresh run directory and cache per repeat."""
    from studies.registry import STUDIES, get_study

    jobs = []
    for name in sorted(STUDIES if studies is None else studies):
        declared = get_study(name).profiles if studies is None else studies[name]
        for profile in profiles:
            if profile in declared:
                argv = ("-m", "studies", "run", name, "--profile", profile)
                argv += ("--workers", str(workers), "--no-progress")
                jobs.append(StudyJob(study=name, profile=profile, argv=argv, fresh_run_dir=True))
    return jobs


def time_study_job(job: StudyJob, *, repeats: int, cwd: Path = REPO_ROOT) -> dict[str, Any]:
    """Wall time of ``repeats`` runs of the job in fresh processes (one thread, as ``make run``)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    times, returncodes, error = [], [], None
    with tempfile.TemporaryDirectory(prefix="unsure-end-to-end-") as scratch:
        for repeat in range(repeats):
            argv = list(job.argv)
            if job.fresh_run_dir:
                base = Path(scratch) / f"repeat-{repeat}"
                argv += ["--out", str(base / "run"), "--cache-dir", str(base / "cache")]
            start = time.perf_counter()
            done = subprocess.run(
                [sys.executable, *argv], cwd=cwd, env=env, capture_output=True, text=True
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
    jobs += discover_study_jobs(config.profiles, workers=config.study_workers)
    rows = []
    for job in jobs:
        log(f"  end to end: {' '.join(job.argv)} x {config.repeats}")
        rows.append(time_study_job(job, repeats=config.repeats))
    failed = [r["command"] for r in rows if not r["ok"]]
    if failed:
        raise RuntimeError(f"end-to-end jobs failed: {failed}")
    return {"profiles_looked_for": list(config.profiles), "jobs": rows}
