"""The "Training budgets" section shared by the studies that record their fits' loss curves:
whether each family's fixed step budget trained it to a plateau.

A study that trains by a fixed number of optimiser steps (the reproduction's budgets) keeps, per
fit, a 50-point loss curve (``loss_curves``) and its late improvement (``fits``:
:func:`inference.fit.late_improvement`). This section draws the curves, one panel per domain and
family, and tabulates the late improvements, so a reader sees where a budget still left the loss
falling.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from studies.reports.figures import new_figure
from studies.reports.model import Figure, Section, Table

__all__ = ["CURVE_IDS", "LATE_IMPROVEMENT_BAR", "budget_text", "training_section"]

LATE_IMPROVEMENT_BAR = 0.05
"""A fit whose last fifth of steps still gained more than this share of the whole fit's gain
is counted as not at a plateau."""

_KEYS = ["domain", "family"]


def _budget(section: dict, family: str) -> str:
    if family in ("bbb", "mc_dropout"):
        steps = section.get("bnn_steps") or 0
        return f"{steps} steps" if steps else f"{section['bnn_epochs']} epochs"
    if family == "thakur2019":
        steps = section.get("thakur2019_steps") or 0
        if steps:
            return f"{steps} steps of {section['thakur2019_batch_size']} rows"
        return f"{section['thakur2019_epochs']} epochs of 20 minibatches"
    if family == "deep_ensemble":
        return f"{section['ensemble_steps']} steps"
    if family == "sparse_gp":
        return f"{section['sparse_gp_steps']} steps"
    if family == "exact_gp":
        return (
            f"{section['exact_gp_steps']} L-BFGS iterations (the sparse GP's budget above "
            f"{section['exact_gp_max_points']} windows)"
        )
    return "?"


def budget_text(
    config: dict, sections: dict[str, str], families: list[str] | None = None
) -> str:
    """One paragraph naming each domain's budget per family, from a run's config
    (``sections``: domain name to its config section's key; ``families``: those named, where
    the sections do not list theirs)."""
    parts = []
    for domain in config["domains"]:
        section = config[sections[domain]]
        named = families if families is not None else section["families"]
        budgets = ", ".join(f"{f} {_budget(section, f)}" for f in named)
        parts.append(f"{domain}: {budgets}")
    return (
        "Each family's training budget per domain (steps: a fixed number of optimiser steps on "
        "fixed-size minibatches, whatever the number of training windows; epochs: passes over "
        "the data, whose steps grow with it; the exact GP: L-BFGS iterations on the whole "
        "data): " + "; ".join(parts) + "."
    )


def _summary(fits: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    def one(group: pd.DataFrame) -> pd.Series:
        late = group["late_improvement"].to_numpy(float)
        known = late[np.isfinite(late)]
        sizes = group["num_windows"].astype(int)
        return pd.Series(
            {
                "fits": len(group),
                "steps": ", ".join(str(s) for s in sorted(set(group["fit_steps"].astype(int)))),
                "windows": f"{sizes.min()} to {sizes.max()}",
                "late_improvement_median": float(np.median(known)) if known.size else np.nan,
                "late_improvement_max": float(known.max()) if known.size else np.nan,
                f"fits_above_{LATE_IMPROVEMENT_BAR:g}": int((known > LATE_IMPROVEMENT_BAR).sum()),
                "fits_without_value": int((~np.isfinite(late)).sum()),
            }
        )

    rows = [
        {**dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True)), **one(g)}
        for key, g in fits.groupby(keys, sort=False)
    ]
    return pd.DataFrame(rows)


def _curves_figure(
    curves: pd.DataFrame, domains: list[str], families: list[str], curve_ids: tuple[str, ...]
) -> Figure:
    figure, axes = new_figure(
        2.6 * len(families) + 0.6,
        2.2 * len(domains) + 0.4,
        nrows=len(domains),
        ncols=len(families),
        squeeze=False,
    )
    colours: dict = {}
    values_of_labels: dict = {}

    def _value_of(handle: Any) -> Any:
        return values_of_labels.get(handle.get_label())
    for i, domain in enumerate(domains):
        for j, family in enumerate(families):
            ax = axes[i][j]
            rows = curves[(curves["domain"] == domain) & (curves["family"] == family)]
            if rows.empty:
                ax.set_axis_off()
                continue
            tails = []
            ids = [c for c in curve_ids if c in rows.columns]
            for key, curve in rows.groupby(ids, sort=False):
                curve = curve.sort_values("step")
                steps, loss = curve["step"].to_numpy(float), curve["loss"].to_numpy(float)
                # One colour per training setting (or size), the same in every panel.
                shade = dict(zip(ids, key if isinstance(key, tuple) else (key,), strict=True))
                value = shade.get(ids[0]) if ids else None
                label = None if value in colours else f"{ids[0]} {value}" if ids else None
                if label is not None:
                    values_of_labels[label] = value
                colour = colours.setdefault(value, f"C{len(colours)}")
                ax.plot(steps, loss, lw=0.7, alpha=0.6, color=colour, label=label)
                # The first tenth of a fit falls by orders of magnitude (the ELBO's KL term, an
                # untrained network); the axis shows the rest, where a plateau is visible.
                tails.append(loss[steps >= 0.1 * steps.max()])
            tail = np.concatenate(tails) if tails else np.array([])
            tail = tail[np.isfinite(tail)]
            if tail.size:
                low, high = tail.min(), tail.max()
                pad = 0.05 * (high - low) if high > low else 0.05 * max(abs(high), 1.0)
                ax.set_ylim(low - pad, high + pad)
            ax.set_title(f"{domain}: {family}", fontsize="x-small")
            ax.tick_params(labelsize="xx-small")
            if i == len(domains) - 1:
                ax.set_xlabel("optimiser step", fontsize="x-small")
            if j == 0:
                ax.set_ylabel("training loss", fontsize="x-small")
    handles = [h for row in axes for ax in row for h in ax.get_lines() if h.get_label()[:1] != "_"]
    if len(handles) > 1:
        # In the key's order (numbers as numbers), beside the panels rather than over one.
        order = {value: i for i, value in enumerate(sorted(colours, key=_sort_key))}
        labelled = {h.get_label(): h for h in handles}
        handles = sorted(labelled.values(), key=lambda h: order.get(_value_of(h), 0))
        figure.legend(handles=handles, loc="outside right upper", fontsize="x-small")
    return Figure(
        "loss-curves",
        figure,
        "Training loss of every fit (one line per fit, coloured by the legend's key; each point "
        "the "
        "mean over a fiftieth of the fit's steps), one panel per domain and family, in the "
        "fitting routine's own units (the fits table's fit_method). The vertical axis leaves "
        "out the first tenth of the steps: a flat end means the step budget reached a plateau.",
    )


def _sort_key(value: Any) -> tuple:
    """Numbers before strings, each in their own order."""
    if isinstance(value, (int, float, np.integer, np.floating)):
        return (0, float(value), "")
    return (1, 0.0, str(value))


CURVE_IDS = ("setting", "num_windows", "seed_index", "window", "candidate")
"""Columns that tell one fit's curve from another's (by default); the first present colours
the lines."""


def training_section(
    fits: pd.DataFrame,
    curves: pd.DataFrame,
    *,
    budget_text: str,
    keys: list[str] | None = None,
    domains: list[str] | None = None,
    curve_ids: tuple[str, ...] = CURVE_IDS,
) -> Section | None:
    """The section, or ``None`` where the run recorded no loss curves.

    Args:
        fits: one row per fit with ``domain``, ``family``, ``fit_steps``, ``num_windows`` and
            ``late_improvement`` (NaN where undefined).
        curves: the ``loss_curves`` rows: ``domain``, ``family``, ``step``, ``loss`` and the
            columns that tell one fit's curve from another's (setting, seed, size).
        budget_text: one paragraph: what the budgets were and how they were chosen.
        keys: the summary table's grouping (default domain and family).
        domains: the panels' row order (default: as the curves list them).
        curve_ids: the columns that tell one fit's curve from another's; the first present
            colours the lines.
    """
    if curves.empty or "late_improvement" not in fits:
        return None
    keys = keys or _KEYS
    present = set(curves["domain"])
    domains = [d for d in (domains or []) if d in present] or list(dict.fromkeys(curves["domain"]))
    families = list(dict.fromkeys(curves["family"]))
    summary = _summary(fits, keys)
    late = fits["late_improvement"].to_numpy(float)
    known = late[np.isfinite(late)]
    above = int((known > LATE_IMPROVEMENT_BAR).sum())
    if known.size:
        verdict = (
            f"Of {len(fits)} fits, {above} still gained more than {LATE_IMPROVEMENT_BAR:.0%} of "
            f"their whole fall in loss over their last fifth of steps (median late improvement "
            f"{np.median(known):.3f}); {len(fits) - known.size} have no value."
        )
    else:
        verdict = f"None of the {len(fits)} fits has a late improvement (no loss fell)."
    prose = (budget_text, verdict)
    return Section(
        "Training budgets",
        prose=prose,
        tables=(
            Table(
                "Late improvement of the fits' training loss",
                summary,
                "Per group: the fits, their step budgets and training windows, the median and "
                "largest late improvement (the loss's fall over the last fifth of steps as a "
                "share of its fall from the first fifth to the last; near 0: a plateau), and "
                f"how many fits exceed {LATE_IMPROVEMENT_BAR:g} or have no value (a loss that "
                "did not fall).",
            ),
        ),
        figures=(_curves_figure(curves, domains, families, curve_ids),),
    )
