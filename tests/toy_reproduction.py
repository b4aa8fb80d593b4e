"""The toy study's reproduction under one root, as the reproduction's and its benchmarks' tests
run it: ``root/runs`` (the runs), ``root/paper`` (what is published), ``root/cache``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from studies.reproduce import ReproductionSummary, reproduce


def reproduce_toy(root: Path, **options: Any) -> ReproductionSummary:
    """``reproduce`` of the toy's smoke profile on one worker into ``root``; ``options`` add to
    or replace its arguments (``num_seeds=1`` for a first pass)."""
    return reproduce(
        **{
            "studies": ("toy",),
            "profile": "smoke",
            "out": root / "paper",
            "runs_dir": root / "runs",
            "workers": 1,
            "cache_dir": root / "cache",
            "progress": False,
            **options,
        }
    )
