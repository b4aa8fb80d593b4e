"""The machine a benchmark ran on, recorded the same way by every benchmark.

Every script in ``benchmarks/`` (and the runner, ``benchmarks/run_all.py``) stores
:func:`describe_machine` under the key ``"machine"`` of its JSON when it starts, and calls
:func:`finish_machine` on that dict when it ends, so that each result says what the machine was
doing around the numbers: CPU model, cores (all and usable), platform, load average and the
busiest other processes at start and end, nice, Python and library versions, torch threads,
``OMP_NUM_THREADS``, git SHA (and whether tracked files differed from it) and the date.

Call :func:`describe_machine` after the script has set its torch thread count, so that
``torch_threads`` is the count the benchmark ran with. What a script sets beyond this (a dtype,
a note) goes beside the dict, in the script's own results, or (the runner's ``--note``) into it
under its own key.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[1]


def read_cpu_model() -> str:
    """The CPU's ``model name`` from ``/proc/cpuinfo`` (``platform.processor()`` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def read_git_state() -> dict[str, Any]:
    """HEAD's SHA and whether tracked files differ from it."""

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], capture_output=True, text=True, check=True, cwd=REPO_ROOT
        ).stdout.strip()

    try:
        return {
            "git_sha": git("rev-parse", "HEAD"),
            "git_tracked_changes": bool(git("status", "--porcelain", "--untracked-files=no")),
        }
    except (OSError, subprocess.CalledProcessError):
        return {"git_sha": None, "git_tracked_changes": None}


def git_revision(text: str) -> str:
    """An argparse ``type``: a revision of this repository that names a commit (``HEAD~3``, a
    SHA, a branch), checked with ``git rev-parse`` before the benchmark runs."""
    try:
        subprocess.run(
            ["git", "rev-parse", "--verify", "--quiet", f"{text}^{{commit}}"],
            capture_output=True,
            check=True,
            cwd=REPO_ROOT,
            timeout=30,
        )
    except (OSError, subprocess.SubprocessError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a commit of this repository") from None
    return text


def list_busy_processes(limit: int = 6) -> list[dict[str, Any]]:
    """The other processes using the most CPU: program and script (no further arguments), nice,
    and ``ps``'s %CPU (the average over each process's lifetime)."""
    try:
        out = subprocess.run(
            ["ps", "-eo", "pid=,ni=,pcpu=,args=", "--sort=-pcpu"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return []
    rows = []
    for line in out.splitlines():
        parts = line.split(None, 3)
        if len(parts) < 4 or int(parts[0]) == os.getpid():
            continue
        try:
            cpu = float(parts[2])
        except ValueError:
            continue
        if cpu < 5.0:
            break
        program = " ".join(parts[3].split()[:2])
        rows.append({"program": program, "nice": parts[1], "cpu_percent_lifetime": cpu})
        if len(rows) >= limit:
            break
    return rows


def describe_machine() -> dict[str, Any]:
    """CPU, cores, load, versions, threads, git state and date at the start of the run."""
    import gpytorch
    import gymnasium
    import mujoco
    import numpy
    import pyro
    import scipy
    import torch

    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    return {
        "cpu_model": read_cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": affinity,
        "platform": platform.platform(),
        "load_average_at_start": list(os.getloadavg()),
        "nice": os.nice(0),
        "busy_processes_at_start": list_busy_processes(),
        "python": platform.python_version(),
        "versions": {
            "torch": torch.__version__,
            "numpy": numpy.__version__,
            "mujoco": mujoco.__version__,
            "pyro": pyro.__version__,
            "gpytorch": gpytorch.__version__,
            "gymnasium": gymnasium.__version__,
            "scipy": scipy.__version__,
        },
        "torch_threads": torch.get_num_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        **read_git_state(),
        "date_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def finish_machine(machine: dict[str, Any]) -> dict[str, Any]:
    """Add the load average and the busiest other processes at the end of the run to ``machine``
    (a dict from :func:`describe_machine`, changed in place); returns it."""
    machine["load_average_at_end"] = list(os.getloadavg())
    machine["busy_processes_at_end"] = list_busy_processes()
    return machine
