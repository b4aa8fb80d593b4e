"""The toy study's report: adaptive Monte Carlo against budget-matched Halton, by dimension."""

from __future__ import annotations

import numpy as np
import pandas as pd

from studies.reports.figures import new_figure
from studies.reports.model import Figure, Section, Statistic, Table
from studies.reports.stats import bootstrap_mean_ci
from studies.store import RunResult

METHODS = {"adaptive": "adaptive Monte Carlo", "halton_matched": "Halton, same points"}
COLOURS = {"adaptive": "#1f77b4", "halton_matched": "#d62728"}


def _errors(run: RunResult) -> pd.DataFrame:
    """Absolute errors by dimension, seed and method (the Halton rows only where they exist)."""
    frames = []
    for method, table in (("adaptive", "estimates"), ("halton_matched", "matched")):
        if table in run.tables and len(run.tables[table]):
            frame = run.tables[table][["dim", "seed_index", "abs_error"]]
            frames.append(frame.assign(method=method))
    if not frames:
        return pd.DataFrame(columns=["dim", "seed_index", "abs_error", "method"])
    return pd.concat(frames, ignore_index=True)


def headline(run: RunResult) -> list[Statistic]:
    errors = _errors(run)
    statistics = []
    for method, label in METHODS.items():
        values = errors.loc[errors["method"] == method, "abs_error"].to_numpy()
        if values.size:
            mean, low, high = bootstrap_mean_ci(values)
            statistics.append(
                Statistic(
                    f"mean |error|, {label}",
                    mean,
                    low,
                    high,
                    unit="volume",
                    detail=f"95% percentile bootstrap over {values.size} trials, dimensions pooled",
                )
            )
    wide = errors.pivot_table(index=["dim", "seed_index"], columns="method", values="abs_error")
    if set(METHODS) <= set(wide.columns):
        paired = (wide["halton_matched"] - wide["adaptive"]).dropna().to_numpy()
        mean, low, high = bootstrap_mean_ci(paired)
        statistics.append(
            Statistic(
                "Halton minus adaptive |error|, same seed and points",
                mean,
                low,
                high,
                unit="volume",
                detail=f"95% percentile bootstrap over {paired.size} pairs; below 0: Halton wins",
            )
        )
    return statistics


def _error_figure(errors: pd.DataFrame) -> Figure:
    import seaborn as sns

    figure, ax = new_figure(6.4, 4.0)
    methods = [m for m in METHODS if (errors["method"] == m).any()]
    # Each method gets its own lane beside the dimension: its seeds' points, then its mean.
    lanes = dict(zip(methods, np.linspace(-0.15, 0.15, len(methods)), strict=True))
    shown = errors.assign(x=errors["dim"] + errors["method"].map(lanes) - 0.04)
    sns.scatterplot(
        data=shown,
        x="x",
        y="abs_error",
        hue="method",
        hue_order=methods,
        palette=COLOURS,
        alpha=0.7,
        s=30,
        legend=False,
        zorder=3,
        ax=ax,
    )
    for method in methods:
        rows = []
        for dim, group in errors[errors["method"] == method].groupby("dim", sort=True):
            mean, low, high = bootstrap_mean_ci(group["abs_error"].to_numpy())
            if low is None:  # one seed: no interval
                low = high = mean
            rows.append((dim + lanes[method] + 0.04, mean, low, high))
        x, mean, low, high = map(np.array, zip(*rows, strict=True))
        ax.errorbar(
            x,
            mean,
            yerr=[mean - low, high - mean],
            color=COLOURS[method],
            marker="D",
            markersize=7,
            capsize=4,
            linewidth=1.5,
            label=f"{METHODS[method]} (mean, 95% CI)",
        )
    ax.set_xticks(sorted(errors["dim"].unique()))
    ax.set_xlabel("dimension d")
    ax.set_ylabel("absolute error of the volume")
    ax.set_ylim(bottom=0)
    figure.legend(loc="outside lower center", ncols=len(methods), fontsize="small")
    ax.set_title("Error against dimension, one point per seed")
    return Figure(
        "error-by-dimension",
        figure,
        "Absolute error of each estimate against the ball's dimension: small dots are single "
        "seeds, diamonds beside them the mean over seeds with a 95% percentile-bootstrap "
        "interval.",
    )


def sections(run: RunResult) -> list[Section]:
    config = run.manifest["config"]
    errors = _errors(run)
    prose = (
        "How accurately does an adaptive Monte Carlo estimate find the volume of the unit ball in "
        f"{', '.join(map(str, config['dims']))} dimensions, and does a scrambled Halton sequence "
        "given exactly the same number of points do better?",
        f"For each dimension and each of {config['num_seeds']} seeds the adaptive estimate draws "
        f"uniform points in [-1, 1]^d in batches of {config['batch_size']} until its standard "
        f"error is below {config['tolerance']} or {config['max_points']:,} points are used; the "
        "Halton estimate then gets the points the adaptive one used, as a random-request "
        "baseline gets an active learner's budget. Every trial's seed derives from the run seed "
        f"({config['seed']}) and the trial's key.",
    )
    notes = []
    if "summary" not in run.tables:
        notes.append(
            "The summary table is computed once every trial has finished; this run is not "
            "complete (see the run's trial counts and failures below)."
        )
    if not (errors["method"] == "halton_matched").any():
        notes.append(
            "No Halton estimates yet: that stage starts only after every adaptive estimate has "
            "finished."
        )
    tables = []
    if "summary" in run.tables:
        tables.append(
            Table(
                "Mean absolute error by dimension and method",
                run.tables["summary"],
                "One row per dimension and method, over all seeds.",
            )
        )
    figures = (_error_figure(errors),) if len(errors) else ()
    return [
        Section(
            "Ball volumes by dimension",
            prose=prose,
            statistics=tuple(headline(run)),
            tables=tuple(tables),
            figures=figures,
            notes=tuple(notes),
        )
    ]
