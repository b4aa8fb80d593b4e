"""The study's aggregates: pure functions of the ``cost`` and ``accuracy`` tables.

Intervals come from a bootstrap that resamples seeds with all their rows
(:func:`studies.statistics.cluster_bootstrap`): a seed fixes the demonstrations, the test
episodes and the fits, so rows of one seed are not independent, and the GP and the BNN of a seed
stay paired.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lfd.seeds import derive_seed
from studies.scaling.schemas import GP_VS_BNN, SLOPES
from studies.statistics import cluster_bootstrap

__all__ = ["COST_MEASURES", "EVALUATIONS", "fixed_effects_slope", "gp_vs_bnn_table", "slopes_table"]

COST_MEASURES = ("fit_time_s", "latency_single_ms", "latency_batch_ms")
"""The ``cost`` columns whose growth the slopes table fits."""

SLOPE_VARIABLES = {"num_windows": "input_dim", "input_dim": "num_windows"}
"""Each variable a slope is taken against, and the one held fixed (by fixed effects)."""

EVALUATIONS = {"visited": "visited_mse", "heldout": "heldout_mse"}
"""Where the gp_vs_bnn table takes its error: the states the policy visited (the paper's) or
the held-out expert episodes."""


def fixed_effects_slope(
    x: np.ndarray, y: np.ndarray, groups: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """The weighted least-squares slope of ``y`` on ``x`` with one intercept per group.

    Args:
        x, y: `N` values.
        groups: `N` integer group codes ``0 .. G - 1``.
        weights: `... x N` frequency weights (leading axes: independent resamples).

    Returns:
        `...` slopes; NaN where ``x`` does not vary within any group of the resample.
    """
    weights = np.asarray(weights, dtype=np.float64)
    onehot = np.eye(int(groups.max()) + 1)[groups]  # N x G
    total = weights @ onehot
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_x = (weights * x) @ onehot / total
        mean_y = (weights * y) @ onehot / total
        dx = np.where(weights > 0, x - np.take(mean_x, groups, axis=-1), 0.0)
        dy = np.where(weights > 0, y - np.take(mean_y, groups, axis=-1), 0.0)
        denominator = (weights * dx * dx).sum(axis=-1)
        slope = (weights * dx * dy).sum(axis=-1) / denominator
    return np.where(denominator > 1e-12, slope, np.nan)


def slopes_table(
    cost: pd.DataFrame, *, num_resamples: int, confidence_level: float, seed: int
) -> pd.DataFrame:
    """Log-log slopes of each cost measure against n and against the input dimension, per
    domain and family (rows where the family's own model ran)."""
    rows = []
    own = cost[cost["model"] == cost["family"]]
    for (domain, family), frame in own.groupby(["domain", "family"], sort=True):
        frame = frame.reset_index(drop=True)
        for variable, fixed in SLOPE_VARIABLES.items():
            x = np.log(frame[variable].to_numpy(np.float64))
            levels = int(frame[variable].nunique())
            if levels < 2:
                continue
            groups = pd.factorize(frame[fixed])[0]
            for measure in COST_MEASURES:
                values = frame[measure].to_numpy(np.float64)
                if not (values > 0).all():
                    continue
                y = np.log(values)

                def statistic(
                    w: np.ndarray, x: np.ndarray = x, y: np.ndarray = y, g: np.ndarray = groups
                ) -> np.ndarray:
                    return fixed_effects_slope(x, y, g, w)[None]

                result = cluster_bootstrap(
                    statistic,
                    frame["seed_index"].to_numpy(),
                    num_resamples=num_resamples,
                    confidence_level=confidence_level,
                    seed=derive_seed(seed, "slopes", domain, family, measure, variable),
                )
                rows.append(
                    {
                        "domain": domain,
                        "family": family,
                        "measure": measure,
                        "variable": variable,
                        "slope": float(result.estimate[0]),
                        "slope_low": float(result.low[0]),
                        "slope_high": float(result.high[0]),
                        "num_levels": levels,
                        "num_trials": len(frame),
                        "num_seeds": int(frame["seed_index"].nunique()),
                        "confidence_level": confidence_level,
                    }
                )
    # A grid with one n and one k has no slope: an empty table, still with its columns.
    return pd.DataFrame(rows, columns=list(SLOPES.column_names))


def _weighted_means(columns: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """`K x ...` weighted means of the `K x N` columns under `... x N` weights."""
    weights = np.asarray(weights, dtype=np.float64)
    return np.einsum("...n,kn->k...", weights, columns) / weights.sum(axis=-1)


def _paired(accuracy: pd.DataFrame, gp: str, bnn: str, column: str) -> pd.DataFrame:
    """GP and BNN log10 errors side by side per (domain, n, k, seed, context)."""
    where = ["domain", "num_windows", "window", "seed_index", "context_id"]
    pick = [*where, "input_dim", "model", column]
    left = accuracy.loc[accuracy["family"] == gp, pick]
    right = accuracy.loc[accuracy["family"] == bnn, [*where, column]]
    paired = left.merge(right, on=where, suffixes=("_gp", "_bnn"))
    # Errors span orders of magnitude across contexts (the paper plots them on a log axis); the
    # mean of log10 keeps one bad context from being the whole average. The floor only guards
    # an exact zero.
    paired["gp"] = np.log10(np.maximum(paired[f"{column}_gp"].to_numpy(float), 1e-300))
    paired["bnn"] = np.log10(np.maximum(paired[f"{column}_bnn"].to_numpy(float), 1e-300))
    return paired


def gp_vs_bnn_table(
    accuracy: pd.DataFrame,
    *,
    gp_family: str,
    bnn_family: str,
    num_resamples: int,
    confidence_level: float,
    seed: int,
) -> pd.DataFrame:
    """The GP's and the BNN's log10 MSE, their difference per k, and its change from the
    smallest to the largest k (window 0), per domain, n and evaluation (see the schema)."""
    rows = []
    for evaluation, column in EVALUATIONS.items():
        paired = _paired(accuracy, gp_family, bnn_family, column)
        for (domain, num_windows), frame in paired.groupby(["domain", "num_windows"], sort=True):
            common = {
                "domain": domain,
                "num_windows": int(num_windows),
                "evaluation": evaluation,
                "gp_family": gp_family,
                "bnn_family": bnn_family,
                "confidence_level": confidence_level,
            }
            windows = sorted(frame["window"].unique())
            cells = []
            for window in windows:
                cell = frame[frame["window"] == window].reset_index(drop=True)
                values = cell[["gp", "bnn"]].to_numpy(float).T
                values = np.vstack([values, values[0] - values[1]])
                cells.append(
                    (
                        int(window),
                        int(cell["input_dim"].iloc[0]),
                        ";".join(sorted(cell["model"].unique())),
                        cell,
                        values,
                    )
                )
            if len(windows) >= 2:
                first, last = cells[0][3], cells[-1][3]
                joined = first.merge(
                    last, on=["seed_index", "context_id"], suffixes=("_first", "_last")
                )
                change = np.vstack(
                    [
                        joined["gp_last"] - joined["gp_first"],
                        joined["bnn_last"] - joined["bnn_first"],
                    ]
                ).astype(float)
                change = np.vstack([change, change[0] - change[1]])
                models = sorted(set(first["model"]) | set(last["model"]))
                cells.append((0, 0, ";".join(models), joined, change))
            for window, input_dim, models, cell, values in cells:

                def statistic(w: np.ndarray, v: np.ndarray = values) -> np.ndarray:
                    return _weighted_means(v, w)

                result = cluster_bootstrap(
                    statistic,
                    cell["seed_index"].to_numpy(),
                    num_resamples=num_resamples,
                    confidence_level=confidence_level,
                    seed=derive_seed(
                        seed, "gp_vs_bnn", domain, int(num_windows), evaluation, window
                    ),
                )
                row = {
                    **common,
                    "window": window,
                    "input_dim": input_dim,
                    "gp_model": models,
                    "num_seeds": int(cell["seed_index"].nunique()),
                    "num_contexts": int(cell["context_id"].nunique()),
                }
                for k, name in enumerate(("gp_log10_mse", "bnn_log10_mse", "difference")):
                    row[name] = float(result.estimate[k])
                    row[f"{name}_low"] = float(result.low[k])
                    row[f"{name}_high"] = float(result.high[k])
                rows.append(row)
    return pd.DataFrame(rows, columns=list(GP_VS_BNN.column_names))
