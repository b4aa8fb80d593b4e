"""A runner self-test: Monte Carlo volumes of unit balls, and a budget-matched baseline.

It exercises every part of the runner in a few milliseconds per trial: an axis of seeds and an
axis of grid values, a second stage that reads the first (a quasi-Monte Carlo estimate given the
same number of points as the adaptive estimate used, as a random-request baseline is given the
active learner's budget), an aggregate over all seeds, and options that make trials fail or take
time (for the failure and SIGKILL tests).

Stage ``estimate``: for each dimension ``d`` and seed, draw uniform points in ``[-1, 1]^d`` in
batches until the standard error of the volume estimate is below ``tolerance`` or ``max_points``
are used. Stage ``matched``: a scrambled Halton estimate with exactly that many points.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import time
from collections.abc import Mapping

import numpy as np
import pandas as pd

from checks import check_int, check_number
from studies.config import study_config
from studies.schemas import Column, TableSchema
from studies.study import Stage, Study, TrialContext, TrialOutput

NAME = "toy"


@study_config
class ToyConfig:
    """Configuration of the toy study (every field can be set with ``--set``)."""

    seed: int = 0
    """Run seed; every trial's seed derives from it and the trial's key."""

    num_seeds: int = 3
    """Seeds per dimension (an axis: raising it extends a run)."""

    dims: tuple[int, ...] = (2, 3)
    """Dimensions of the unit balls (an axis: adding values extends a run)."""

    batch_size: int = 256
    """Points drawn per batch by the adaptive estimate."""

    max_points: int = 20_000
    """Most points the adaptive estimate may draw."""

    tolerance: float = 0.02
    """Target standard error of the adaptive estimate."""

    fail_seeds: tuple[int, ...] = ()
    """Seed indices whose ``estimate`` trial raises (for the runner's failure tests)."""

    crash_seeds: tuple[int, ...] = ()
    """Seed indices whose ``estimate`` trial kills its own process with SIGKILL, as the kernel's
    out-of-memory killer would (for the runner's lost-worker tests; not in this process: a
    serial run refuses it)."""

    sleep_s: float = 0.0
    """Seconds each ``estimate`` trial sleeps (for the runner's interruption tests)."""

    def __post_init__(self) -> None:
        owner = "ToyConfig"
        check_int(owner, "num_seeds", self.num_seeds, minimum=1)
        for d in self.dims:
            check_int(owner, "dims", d, minimum=1, maximum=20)
        if len(set(self.dims)) != len(self.dims):
            raise ValueError(f"{owner}: dims must not repeat, got {list(self.dims)}")
        check_int(owner, "batch_size", self.batch_size, minimum=1)
        check_int(owner, "max_points", self.max_points, minimum=self.batch_size)
        check_number(owner, "tolerance", self.tolerance, positive=True)
        check_number(owner, "sleep_s", self.sleep_s, minimum=0.0, maximum=3600.0)


PROFILES: dict[str, dict] = {
    "smoke": {"num_seeds": 2, "dims": [2, 3], "max_points": 4096, "tolerance": 0.04},
    "default": {"num_seeds": 10, "dims": [2, 3, 5, 8]},
    "paper": {"num_seeds": 30, "dims": [2, 3, 5, 8, 12], "tolerance": 0.005, "max_points": 400_000},
}


def ball_volume(d: int) -> float:
    """Volume of the unit ball in ``d`` dimensions, ``pi^(d/2) / Gamma(d/2 + 1)``."""
    return math.pi ** (d / 2) / math.gamma(d / 2 + 1)


def estimate_keys(config: ToyConfig, upstream: Mapping[str, pd.DataFrame]) -> list[dict]:
    return [{"dim": d, "seed_index": s} for d in config.dims for s in range(config.num_seeds)]


def run_estimate(config: ToyConfig, key: dict, context: TrialContext) -> TrialOutput:
    if key["seed_index"] in config.crash_seeds:
        if multiprocessing.parent_process() is None:
            raise RuntimeError("crash_seeds would kill the runner itself: use --workers 2 or more")
        os.kill(os.getpid(), signal.SIGKILL)
    if key["seed_index"] in config.fail_seeds:
        raise RuntimeError(f"seed index {key['seed_index']} is in fail_seeds")
    if config.sleep_s:
        time.sleep(config.sleep_s)
    start = time.perf_counter()
    rng = np.random.default_rng(context.seed)
    d, cube = key["dim"], 2.0 ** key["dim"]
    hits = used = 0
    while used < config.max_points:
        points = rng.uniform(-1.0, 1.0, size=(config.batch_size, d))
        hits += int((np.square(points).sum(axis=1) <= 1.0).sum())
        used += config.batch_size
        share = hits / used
        if hits and cube * math.sqrt(share * (1 - share) / used) < config.tolerance:
            break
    estimate = cube * hits / used
    row = {
        "points_used": used,
        "estimate": estimate,
        "exact": ball_volume(d),
        "abs_error": abs(estimate - ball_volume(d)),
        "wall_time_s": time.perf_counter() - start,
    }
    return TrialOutput(tables={"estimates": pd.DataFrame([row])})


def matched_keys(config: ToyConfig, upstream: Mapping[str, pd.DataFrame]) -> list[dict]:
    estimates = upstream["estimates"]
    return [
        {"dim": int(r.dim), "seed_index": int(r.seed_index), "budget": int(r.points_used)}
        for r in estimates.itertuples()
    ]


def run_matched(config: ToyConfig, key: dict, context: TrialContext) -> TrialOutput:
    from scipy.stats import qmc

    d, budget = key["dim"], key["budget"]
    # Halton, not Sobol: the budget is any integer, and Sobol's balance needs a power of two.
    sampler = qmc.Halton(d, scramble=True, seed=np.random.default_rng(context.seed))
    points = qmc.scale(sampler.random(budget), -1.0, 1.0)
    estimate = 2.0**d * float((np.square(points).sum(axis=1) <= 1.0).mean())
    row = {"points_used": budget, "estimate": estimate, "abs_error": abs(estimate - ball_volume(d))}
    return TrialOutput(tables={"matched": pd.DataFrame([row])})


def aggregate(config: ToyConfig, tables: Mapping[str, pd.DataFrame]) -> dict[str, pd.DataFrame]:
    rows = []
    for method, name in (("adaptive", "estimates"), ("halton_matched", "matched")):
        for d, group in tables[name].groupby("dim", sort=True):
            errors = group["abs_error"].to_numpy()
            rows.append(
                {
                    "dim": int(d),
                    "method": method,
                    "num_trials": len(errors),
                    "mean_points": float(group["points_used"].mean()),
                    "mean_abs_error": float(errors.mean()),
                    "std_abs_error": float(errors.std(ddof=1)) if len(errors) > 1 else 0.0,
                }
            )
    return {"summary": pd.DataFrame(rows)}


SCHEMAS = (
    TableSchema(
        NAME,
        "estimates",
        "One adaptive Monte Carlo estimate of a unit ball's volume per dimension and seed.",
        (
            Column("dim", "int", "dimension of the ball"),
            Column("seed_index", "int", "seed number within the dimension"),
            Column("points_used", "int", "uniform points drawn", "points"),
            Column("estimate", "float", "estimated volume", "volume"),
            Column("exact", "float", "exact volume", "volume"),
            Column("abs_error", "float", "absolute error of the estimate", "volume"),
            Column("wall_time_s", "float", "time the estimate took", "s", timing=True),
        ),
        keys=("dim", "seed_index"),
    ),
    TableSchema(
        NAME,
        "matched",
        "One scrambled-Halton estimate per adaptive estimate, with the same number of points.",
        (
            Column("dim", "int", "dimension of the ball"),
            Column("seed_index", "int", "seed number of the adaptive estimate it matches"),
            Column("budget", "int", "points the adaptive estimate used", "points"),
            Column("points_used", "int", "Halton points used (equals budget)", "points"),
            Column("estimate", "float", "estimated volume", "volume"),
            Column("abs_error", "float", "absolute error of the estimate", "volume"),
        ),
        keys=("dim", "seed_index"),
    ),
    TableSchema(
        NAME,
        "summary",
        "Mean absolute error per dimension and method over all seeds (an aggregate).",
        (
            Column("dim", "int", "dimension of the ball"),
            Column("method", "str", "adaptive or halton_matched"),
            Column("num_trials", "int", "estimates averaged"),
            Column("mean_points", "float", "mean points used", "points"),
            Column("mean_abs_error", "float", "mean absolute error", "volume"),
            Column("std_abs_error", "float", "standard deviation of the absolute error", "volume"),
        ),
        keys=("dim", "method"),
    ),
)

STUDY = Study(
    name=NAME,
    config_class=ToyConfig,
    profiles=PROFILES,
    stages=(
        Stage("estimate", estimate_keys, run_estimate),
        Stage("matched", matched_keys, run_matched, reads=("estimate",)),
    ),
    schemas=SCHEMAS,
    axes=("num_seeds", "dims"),
    aggregate=aggregate,
)
