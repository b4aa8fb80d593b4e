"""The scaling study's report: the GP against the BNN as the window grows (the paper's Fig. 2),
how each family's cost grows with n and with the input dimension, and what made the comparison
fair.

Every number comes from the run's tables (``gp_vs_bnn``, ``slopes``, ``accuracy``, ``cost``,
``tuning``) and the manifest's config; the sentences that compare the run with the paper's claim
are worded from the intervals, so a run in which the GP keeps up says so.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from studies.reports.figures import new_figure
from studies.reports.model import Figure, Section, Statistic, Table
from studies.reports.sections.common import format_interval as _fmt
from studies.reports.sections.common import interval as _interval
from studies.reports.sections.common import table as _table
from studies.reports.sections.training import budget_text, training_section
from studies.store import RunResult

DOMAIN_SECTIONS = {
    "SlidingBlock": "sliding_block",
    "Furuta": "furuta",
    "HalfCheetah": "half_cheetah",
    "Swimmer": "swimmer",
}
"""Each domain's config section (as :data:`studies.scaling.config.DOMAIN_SECTIONS`; copied so
that the report does not import the study's trial code)."""

FAMILY_COLOURS = {
    "bbb": "#1f77b4",
    "thakur2019": "#ff7f0e",
    "mc_dropout": "#2ca02c",
    "exact_gp": "#d62728",
    "sparse_gp": "#9467bd",
    "deep_ensemble": "#8c564b",
}
"""One colour per family in every figure (the uncertainty study's)."""

MEASURE_NAMES = {
    "fit_time_s": "fit time",
    "latency_single_ms": "controller step, one observation",
    "latency_batch_ms": "controller step, a batch",
}
VARIABLE_NAMES = {"num_windows": "n", "input_dim": "the input dimension"}


def _claim_n(run: RunResult, domain: str, claim: pd.DataFrame) -> int | None:
    """The largest n of ``domain`` at which the exact GP is still exact (else the largest n)."""
    rows = claim[claim["domain"] == domain]
    if rows.empty:
        return None
    limit = run.manifest["config"][DOMAIN_SECTIONS[domain]]["exact_gp_max_points"]
    sizes = sorted(rows["num_windows"].unique())
    exact = [n for n in sizes if n <= limit]
    return int((exact or sizes)[-1])


def _claim_rows(
    run: RunResult, evaluation: str = "visited", *, every_n: bool = False
) -> list[pd.Series]:
    """The change rows (window 0) of the claim per domain: at its claim n, or at every n."""
    claim = _table(run, "gp_vs_bnn")
    if claim.empty:
        return []
    out = []
    for domain in run.manifest["config"]["domains"]:
        rows = claim[
            (claim["domain"] == domain)
            & (claim["evaluation"] == evaluation)
            & (claim["window"] == 0)
        ]
        if not every_n:
            rows = rows[rows["num_windows"] == _claim_n(run, domain, claim)]
        out += [row for _, row in rows.sort_values("num_windows").iterrows()]
    return out


def _seeds(count: int) -> str:
    return f"{count} seed{'' if count == 1 else 's'}"


def _windows_of(run: RunResult, domain: str) -> list[int]:
    return list(run.manifest["config"][DOMAIN_SECTIONS[domain]]["windows"])


def _claim_statistic(run: RunResult, row: pd.Series) -> Statistic | None:
    value, low, high = _interval(row, "difference")
    if value is None:
        return None
    windows = _windows_of(run, row["domain"])
    return Statistic(
        f"change of the GP's minus the BNN's log10 visited-state MSE from k = {min(windows)} to "
        f"k = {max(windows)} ({row['domain']}, n = {int(row['num_windows'])}; "
        f"{row['gp_family']} against {row['bnn_family']}; > 0: the GP falls behind)",
        value,
        low,
        high,
        unit="decades",
        detail=(
            f"{_seeds(int(row['num_seeds']))} x {int(row['num_contexts'])} contexts; "
            f"{row['confidence_level']:.0%} bootstrap over seeds; GP fitted as {row['gp_model']}"
        ),
    )


def headline(run: RunResult) -> list[Statistic]:
    """Per domain, how much further the GP falls behind the BNN from the smallest to the largest
    k (the paper's Fig. 2 claim), at the largest n the exact GP handles."""
    out = []
    for row in _claim_rows(run):
        statistic = _claim_statistic(run, row)
        if statistic is not None:
            out.append(statistic)
    return out


def _verdict(low: float | None, high: float | None) -> str:
    if low is None:
        return "cannot be judged (one seed: no interval)"
    if low > 0:
        return "agrees with the paper: the GP falls further behind as k grows"
    if high < 0:
        return "contradicts the paper: the GP gains on the BNN as k grows"
    return "is inconclusive: the interval includes no change"


def _claim_prose(run: RunResult) -> list[str]:
    claim = _table(run, "gp_vs_bnn")
    if claim.empty:
        return []
    lines = []
    for evaluation, where in (
        ("visited", "at the states the policies visited (the paper's measure)"),
        ("heldout", "on held-out expert episodes"),
    ):
        verdicts = []
        for row in _claim_rows(run, evaluation, every_n=True):
            value, low, high = _interval(row, "difference")
            verdicts.append(
                f"{row['domain']} (n = {int(row['num_windows'])}): {_fmt(value, low, high)} "
                f"decades, which {_verdict(low, high)}"
            )
        if verdicts:
            lines.append(
                f"The paper's claim, {where}: the change of the GP's minus the BNN's mean log10 "
                f"MSE from the smallest to the largest k is " + "; ".join(verdicts) + "."
            )
    per_k = claim[(claim["window"] > 0) & (claim["evaluation"] == "visited")]
    worse = per_k[per_k["difference_low"] > 0]
    better = per_k[per_k["difference_high"] < 0]
    lines.append(
        f"Cell by cell (domain x n x k, visited states): the GP is worse than the BNN with "
        f"confidence in {len(worse)} of {len(per_k)} cells and better in {len(better)}; the "
        "gp_vs_bnn table below holds every cell, the held-out episodes included."
    )
    return lines


def _asked(run: RunResult) -> list[str]:
    config = run.manifest["config"]
    lines = [
        f"Asked: does the GP fall behind the BNN as the temporal window k (and so the input "
        f"dimension) grows, and how does each family's cost grow? {_seeds(config['num_seeds'])}; "
        f"the paper's pair is {config['claim_gp_family']} against {config['claim_bnn_family']}."
    ]
    for domain in config["domains"]:
        section = config[DOMAIN_SECTIONS[domain]]
        lines.append(
            f"{domain}: trained on context {section['train_label']}; k in "
            f"{', '.join(map(str, section['windows']))}; n in "
            f"{', '.join(f'{n:,}' for n in section['num_windows'])} windows; families "
            f"{', '.join(section['families'])}; the exact GP is exact up to "
            f"{section['exact_gp_max_points']:,} windows and the sparse GP "
            f"({section['sparse_gp_inducing']} inducing points) above."
        )
    return lines


def _fairness(run: RunResult) -> list[str]:
    config = run.manifest["config"]
    tuning = _table(run, "tuning")
    kernels = ", ".join(config["gp_kernels"])
    factors = ", ".join(f"{f:g}" for f in config["learning_rate_factors"])
    lines = [
        "Same data: every family of a seed is fitted on the same n windows (one seeded subset of "
        "the same expert episodes, and the same (episode, step) rows at every k), validated on "
        "the same validation episodes of the training context, and scored on the same held-out "
        "windows of the same test episodes and from the same evaluation start states.",
        "Same normalisation: every policy z-scores its inputs and its targets with the training "
        "set's mean and population standard deviation (models.normalization.Standardizer).",
        "Same windows: training, validation, held-out and visited-state windows are built by one "
        "builder (envs.windows.build_window_dataset); at visited states the windows scored are "
        "checked against the windows the policy was given while acting (the original evaluated "
        "its GP on inputs shifted by one step), and a trial stops if they differ.",
        f"Same budget: each family tries {len(config['gp_kernels'])} settings, fitted on the "
        f"training windows and compared by validation {config['selection_metric'].upper()}, "
        f"never on the test episodes: the GPs the kernels {kernels} (their hyperparameters then "
        f"by the marginal likelihood or the ELBO), the networks the learning-rate factors "
        f"{factors} on their section's training budget; the tuning table records every "
        "candidate's validation scores and which one each trial kept.",
    ]
    if not tuning.empty:
        chosen = tuning[tuning["selected"]]
        shares = chosen.groupby(["family", "setting"]).size().unstack(fill_value=0)
        parts = [
            f"{family}: "
            + ", ".join(f"{setting} {int(count)}" for setting, count in row.items() if count)
            for family, row in shares.iterrows()
        ]
        failed = int(tuning["fit_failed"].sum())
        lines.append(
            "Settings kept (trials): "
            + "; ".join(parts)
            + f". Candidates whose fit diverged: {failed} of {len(tuning)}."
        )
    return lines


def _cost_prose(run: RunResult) -> list[str]:
    cost = _table(run, "cost")
    if cost.empty:
        return []
    lines = []
    gps = cost[cost["model"].isin(["exact_gp", "sparse_gp"])]
    if not gps.empty:
        ran = gps.groupby(["model", "solver", "solver_used"]).size()
        lines.append(
            "GP solvers (model, pinned, recorded: trials): "
            + "; ".join(f"{m}, {s}, {u}: {int(c)}" for (m, s, u), c in ran.items())
            + ". The exact GP is pinned to Cholesky at every size (GPyTorch would switch to "
            "conjugate gradients above 800 points)."
        )
        fallback = cost[(cost["family"] == "exact_gp") & (cost["model"] != "exact_gp")]
        if len(fallback):
            sizes = ", ".join(f"{n:,}" for n in sorted(fallback["num_windows"].unique()))
            lines.append(
                f"The exact_gp family fitted the sparse GP at n = {sizes} ({len(fallback)} "
                "trials); those are left out of the exact GP's slopes."
            )
    methods = ", ".join(sorted(cost["memory_method"].unique()))
    threads = ", ".join(str(t) for t in sorted(cost["torch_threads"].unique()))
    lines.append(
        f"Peak memory is the growth of the process's resident set during the fit ({methods}: "
        "the kernel's high-water mark reset just before it), so it counts torch's allocations, "
        "which tracemalloc cannot see. Latencies are the median controller call with "
        f"S = {int(cost['num_samples'].iloc[0])} frozen draws, for one observation and for "
        f"{int(cost['latency_batch_size'].iloc[0])}; torch used {threads} thread(s). "
        + _timing_provenance(run)
    )
    return lines


def _timing_provenance(run: RunResult) -> str:
    """Whose machine the timings are: one sitting's, or several (the manifest names only the
    last machine, each trial record its sitting's commit)."""
    sittings = len(run.manifest.get("sittings", []))
    if sittings <= 1:
        return "Timings are of the machine in the manifest, under whatever else it ran."
    # The published reproduction's sittings ran on machines of one description and unequal
    # speed: python -m benchmarks.bench_machine_speed (benchmarks/README.md, "The machines").
    return (
        f"Timings come from this run's {sittings} sittings, which may have run on different "
        "machines, under whatever else they ran (the manifest names the last machine; each "
        "trial record names its sitting's commit). Machines of one description can differ "
        "several-fold in speed, so costs of cells run in different sittings may compare the "
        "machines as well (python -m benchmarks.bench_machine_speed measures it for a "
        "published run)."
    )


def _slope_statistics(run: RunResult) -> list[Statistic]:
    slopes = _table(run, "slopes")
    if slopes.empty:
        return []
    out = []
    for _, row in slopes[slopes["measure"] == "fit_time_s"].iterrows():
        value, low, high = _interval(row, "slope")
        if value is None:
            continue
        out.append(
            Statistic(
                f"log-log slope of fit time against {VARIABLE_NAMES[row['variable']]} "
                f"({row['domain']}, {row['family']})",
                value,
                low,
                high,
                detail=(
                    f"{int(row['num_trials'])} trials at {int(row['num_levels'])} levels, "
                    f"{_seeds(int(row['num_seeds']))}; {row['confidence_level']:.0%} bootstrap "
                    "over seeds"
                ),
            )
        )
    return out


# -- figures -------------------------------------------------------------------------------------


def _log_axes(ax) -> None:
    """Log scales on both axes, labelled at the decades only (minor labels crowd a short axis)."""
    from matplotlib.ticker import NullFormatter

    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.yaxis.set_minor_formatter(NullFormatter())


def _context_axis(frame: pd.DataFrame, parameter: str) -> tuple[pd.Series, str, bool]:
    """The x values of the Fig. 2-style plot: the context parameter if there is one (a log axis
    where it is positive, as the sliding block's masses), else the contexts in label order."""
    if parameter and frame["context_value"].notna().all():
        values = frame["context_value"]
        return values, f"{parameter} (SI)", bool((values > 0).all())
    order = {label: i for i, label in enumerate(sorted(frame["context_label"].unique(), key=_key))}
    return frame["context_label"].map(order), "context (label order)", False


def _key(label: str) -> tuple[int, float | str]:
    try:
        return (0, float(label))
    except ValueError:
        return (1, label)


def _log_mean(values: pd.Series) -> float:
    return float(np.mean(np.log10(np.maximum(values.to_numpy(float), 1e-300))))


def _fig2(run: RunResult, domain: str, accuracy: pd.DataFrame) -> Figure | None:
    config = run.manifest["config"]
    claim = _table(run, "gp_vs_bnn")
    n = _claim_n(run, domain, claim) if not claim.empty else None
    rows = accuracy[accuracy["domain"] == domain]
    if n is None:
        sizes = sorted(rows["num_windows"].unique())
        n = int(sizes[-1]) if sizes else None
    rows = rows[rows["num_windows"] == n]
    pair = [config["claim_gp_family"], config["claim_bnn_family"]]
    rows = rows[rows["family"].isin(pair)]
    windows = sorted(rows["window"].unique())
    if rows.empty or not windows:
        return None
    figure, axes = new_figure(
        max(3.2 * len(windows), 5.0), 3.2, ncols=len(windows), sharey=True, squeeze=False
    )
    parameter = config[DOMAIN_SECTIONS[domain]]["context_parameter"]
    x_all, xlabel, log_x = _context_axis(rows, parameter)
    rows = rows.assign(x=x_all.to_numpy())
    for ax, window in zip(axes[0], windows, strict=True):
        for family in pair:
            cell = rows[(rows["window"] == window) & (rows["family"] == family)]
            if cell.empty:
                continue
            curve = cell.groupby("x")["visited_mse"].apply(_log_mean)
            spread = cell.groupby(["x", "seed_index"])["visited_mse"].first()
            per_seed = np.log10(np.maximum(spread.unstack().to_numpy(float), 1e-300))
            ax.plot(
                curve.index,
                10 ** curve.to_numpy(),
                marker="o",
                ms=3,
                label=family,
                color=FAMILY_COLOURS.get(family),
            )
            if per_seed.shape[1] > 1:
                ax.fill_between(
                    curve.index,
                    10 ** np.nanmin(per_seed, axis=1),
                    10 ** np.nanmax(per_seed, axis=1),
                    color=FAMILY_COLOURS.get(family),
                    alpha=0.15,
                    linewidth=0,
                )
        training = cell["is_training_context"] if not cell.empty else None
        if training is not None and training.any():
            ax.axvline(float(cell.loc[training, "x"].iloc[0]), color="grey", ls=":", lw=1)
        dim = int(rows.loc[rows["window"] == window, "input_dim"].iloc[0])
        ax.set_title(f"k = {window} (D = {dim})")
        ax.set_yscale("log")
        if log_x:
            ax.set_xscale("log")
        ax.set_xlabel(xlabel)
    axes[0][0].set_ylabel("MSE at visited states")
    axes[0][-1].legend(fontsize="small")
    figure.suptitle(f"{domain}, n = {n:,}")
    return Figure(
        f"fig2-{domain.lower()}",
        figure,
        f"The paper's Fig. 2 redone on {domain}: the squared error of the action each policy "
        f"applied against the context's expert's, at the states it visited, against the "
        f"context (dotted: the training context), one panel per window size, n = {n:,}. "
        "Lines: geometric mean over seeds; bands: the seeds' range.",
    )


def _error_by_dim(run: RunResult, accuracy: pd.DataFrame) -> Figure | None:
    domains = [d for d in run.manifest["config"]["domains"] if (accuracy["domain"] == d).any()]
    if not domains:
        return None
    figure, axes = new_figure(max(3.6 * len(domains), 5.0), 3.4, ncols=len(domains), squeeze=False)
    for ax, domain in zip(axes[0], domains, strict=True):
        rows = accuracy[accuracy["domain"] == domain]
        sizes = sorted(rows["num_windows"].unique())
        styles = dict(zip(sizes, ("-", "--", ":", "-."), strict=False))
        for (family, n), cell in rows.groupby(["family", "num_windows"]):
            curve = cell.groupby("input_dim")["heldout_mse"].apply(_log_mean)
            ax.plot(
                curve.index,
                10 ** curve.to_numpy(),
                marker="o",
                ms=3,
                ls=styles.get(n, "-"),
                color=FAMILY_COLOURS.get(family),
                label=f"{family}, n = {n:,}",
            )
        _log_axes(ax)
        ax.set_xlabel("input dimension D")
        ax.set_title(domain)
    axes[0][0].set_ylabel("held-out MSE (geometric mean)")
    axes[0][-1].legend(fontsize="x-small", ncol=2)
    return Figure(
        "error-by-dimension",
        figure,
        "Every family's error on held-out expert episodes against the input dimension (geometric "
        "mean over contexts and seeds); line style: n.",
    )


def _cost_figure(run: RunResult, cost: pd.DataFrame, variable: str) -> Figure | None:
    domains = [d for d in run.manifest["config"]["domains"] if (cost["domain"] == d).any()]
    if not domains or cost[variable].nunique() < 2:
        return None
    measures = ("fit_time_s", "latency_batch_ms")
    figure, axes = new_figure(6.2 * len(domains), 6.0, nrows=2, ncols=len(domains), squeeze=False)
    fixed = "input_dim" if variable == "num_windows" else "num_windows"
    slopes = _table(run, "slopes")
    for j, domain in enumerate(domains):
        rows = cost[(cost["domain"] == domain) & (cost["model"] == cost["family"])]
        # One level of the other variable: the largest, where the growth is clearest.
        rows = rows[rows[fixed] == rows[fixed].max()]
        for i, measure in enumerate(measures):
            ax = axes[i][j]
            for family, cell in rows.groupby("family"):
                curve = cell.groupby(variable)[measure].median()
                label = family
                if not slopes.empty:
                    hit = slopes[
                        (slopes["domain"] == domain)
                        & (slopes["family"] == family)
                        & (slopes["measure"] == measure)
                        & (slopes["variable"] == variable)
                    ]
                    if not hit.empty:
                        label = f"{family}: slope {_fmt(*_interval(hit.iloc[0], 'slope'))}"
                ax.plot(
                    curve.index,
                    curve.to_numpy(),
                    marker="o",
                    ms=3,
                    label=label,
                    color=FAMILY_COLOURS.get(family),
                )
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("n (training windows)" if variable == "num_windows" else "input dim D")
            ax.set_ylabel(MEASURE_NAMES[measure] + (" (s)" if measure.endswith("_s") else " (ms)"))
            ax.set_title(
                f"{domain}, {'D' if fixed == 'input_dim' else 'n'} = {int(rows[fixed].max()):,}"
                if len(rows)
                else domain
            )
            _log_axes(ax)
            ax.legend(fontsize="xx-small", loc="center left", bbox_to_anchor=(1.01, 0.5))
    name = "n" if variable == "num_windows" else "dimension"
    return Figure(
        f"cost-by-{name}",
        figure,
        f"Fit time and batched controller step against {VARIABLE_NAMES[variable]} (log-log; "
        "medians over seeds at the largest value of the other variable). The legend's slopes "
        "are the slopes table's: fitted over every level of the other variable, with bootstrap "
        "intervals over seeds. The exact GP's sparse fallback is left out.",
    )


def _claim_table(claim: pd.DataFrame) -> pd.DataFrame:
    out = claim.copy()
    out["window"] = out["window"].map(lambda k: "change" if k == 0 else str(k))
    for name in ("gp_log10_mse", "bnn_log10_mse", "difference"):
        out[name] = [_fmt(*_interval(row, name)) for _, row in out.iterrows()]
    return out[
        [
            "domain",
            "num_windows",
            "evaluation",
            "window",
            "input_dim",
            "gp_model",
            "gp_log10_mse",
            "bnn_log10_mse",
            "difference",
            "num_seeds",
        ]
    ]


def _slopes_table(slopes: pd.DataFrame) -> pd.DataFrame:
    out = slopes.copy()
    out["slope"] = [_fmt(*_interval(row, "slope")) for _, row in out.iterrows()]
    wide = out.pivot_table(
        index=["domain", "family"], columns=["measure", "variable"], values="slope", aggfunc="first"
    )
    wide.columns = [f"{MEASURE_NAMES[m]} vs {VARIABLE_NAMES[v]}" for m, v in wide.columns]
    return wide.reset_index()


def _cost_table(cost: pd.DataFrame) -> pd.DataFrame:
    keys = ["domain", "family", "model", "num_windows", "input_dim"]
    summary = cost.groupby(keys, sort=True).agg(
        fit_time_s=("fit_time_s", "median"),
        peak_memory_mb=("peak_memory_mb", "median"),
        latency_single_ms=("latency_single_ms", "median"),
        latency_batch_ms=("latency_batch_ms", "median"),
        solver_used=("solver_used", "first"),
        trials=("seed_index", "size"),
    )
    return summary.reset_index()


def sections(run: RunResult) -> Sequence[Section]:
    accuracy, cost = _table(run, "accuracy"), _table(run, "cost")
    claim, slopes = _table(run, "gp_vs_bnn"), _table(run, "slopes")
    notes = []
    if claim.empty or slopes.empty:
        notes.append(
            "The gp_vs_bnn and slopes tables are computed once every trial has finished; this "
            "run is not complete, so the claim and the slopes are missing."
        )
    figures: list[Figure] = []
    if not accuracy.empty:
        for domain in run.manifest["config"]["domains"]:
            made = _fig2(run, domain, accuracy)
            if made is not None:
                figures.append(made)
        made = _error_by_dim(run, accuracy)
        if made is not None:
            figures.append(made)
    accuracy_section = Section(
        "GP against BNN as the window grows",
        prose=(*_asked(run), *_claim_prose(run)),
        statistics=tuple(headline(run)),
        tables=(
            (
                Table(
                    "GP minus BNN, every cell",
                    _claim_table(claim),
                    "Mean log10 MSE over contexts and seeds with 95% bootstrap intervals over "
                    "seeds; 'change' rows: from the smallest to the largest k.",
                    max_rows=80,
                ),
            )
            if not claim.empty
            else ()
        ),
        figures=tuple(figures),
        notes=tuple(notes),
    )
    cost_figures = []
    if not cost.empty:
        for variable in ("num_windows", "input_dim"):
            made = _cost_figure(run, cost, variable)
            if made is not None:
                cost_figures.append(made)
    cost_tables = []
    if not slopes.empty:
        cost_tables.append(
            Table(
                "Log-log slopes",
                _slopes_table(slopes),
                "d log(cost) / d log(variable) per family, within levels of the other variable; "
                "95% bootstrap intervals over seeds.",
            )
        )
    if not cost.empty:
        cost_tables.append(
            Table(
                "Cost per family and size",
                _cost_table(cost),
                "Medians over seeds of the chosen fit and of the controller step.",
                max_rows=120,
            )
        )
    cost_section = Section(
        "Cost as n and the input dimension grow",
        prose=tuple(_cost_prose(run)),
        statistics=tuple(_slope_statistics(run)),
        tables=tuple(cost_tables),
        figures=tuple(cost_figures),
    )
    fairness = Section("How the comparison was kept fair", prose=tuple(_fairness(run)))
    out = [accuracy_section, cost_section, fairness]
    config = run.manifest["config"]
    training = training_section(
        _table(run, "tuning"),
        _table(run, "loss_curves"),
        budget_text=budget_text(config, DOMAIN_SECTIONS),
        keys=["domain", "family", "num_windows"],
        domains=list(config["domains"]),
    )
    if training is not None:
        out.append(training)
    return out


_ORIGINAL_DIFFERENCES = (
    "the original evaluated its GP on test inputs shifted by one slot against its training "
    "windows (and on the sliding block let BBB, not the GP, start from expert steps) and gave "
    "the two models different budgets; unsure gives both the same windows, data, normalisation "
    "and tuning budget, so a gap the original's figure owes to those differences cannot show here"
)


def claim_verdict(sides: Mapping[str, str | None]) -> tuple[str, str]:
    """The Fig. 2 claim's verdict and its ``why`` from each domain's interval side.

    ``sides`` maps a domain to ``"above"`` (the change's interval lies above 0: the GP falls
    behind), ``"below"``, ``"0"`` (the interval holds 0) or ``None`` (no interval). The ``why``
    names the domains where the GP did not fall behind and the known differences from the
    original that may explain it; it is empty where the claim holds or nothing was measured.
    """
    measured = {domain: side for domain, side in sides.items() if side is not None}
    if not measured:
        return "not measured", ""
    behind = [domain for domain, side in measured.items() if side == "above"]
    if len(behind) == len(measured):
        return "holds", ""
    others = [domain for domain in measured if domain not in behind]
    verdict = "partly holds" if behind else "does not hold"
    where = (
        f"the GP falls behind with confidence on {', '.join(behind)} but not on {', '.join(others)}"
        if behind
        else f"the GP does not fall behind with confidence on {', '.join(others)}"
    )
    return verdict, f"{where}; {_ORIGINAL_DIFFERENCES}"


def claims(run: RunResult):
    """The paper's Fig. 2 claim, judged per domain at the largest n the exact GP handles: the
    change of the GP's minus the BNN's log10 visited-state MSE from the smallest to the largest
    window (above 0: the GP falls behind as the input grows)."""
    from studies.reports.claims import Claim

    rows = _claim_rows(run)
    parts, sides = [], []
    for row in rows:
        value, low, high = _interval(row, "difference")
        windows = _windows_of(run, row["domain"])
        parts.append(
            f"{row['domain']} (n = {int(row['num_windows'])}, k = {min(windows)} to "
            f"{max(windows)}, {row['gp_family']} as {row['gp_model']} against "
            f"{row['bnn_family']}): {_fmt(value, low, high)} decades"
        )
        sides.append(None if low is None else "above" if low > 0 else "below" if high < 0 else "0")
    verdict, why = claim_verdict(
        {row["domain"]: side for row, side in zip(rows, sides, strict=True)}
    )
    per_k = _table(run, "gp_vs_bnn")
    cells = ""
    if not per_k.empty:
        per_k = per_k[(per_k["window"] > 0) & (per_k["evaluation"] == "visited")]
        cells = (
            f". Cell by cell (domain x n x k), the GP is worse than the BNN with confidence in "
            f"{int((per_k['difference_low'] > 0).sum())} of {len(per_k)} and better in "
            f"{int((per_k['difference_high'] < 0).sum())}"
        )
    return [
        Claim(
            claim="The GP falls behind the BNN as the temporal window, and so the input "
            "dimension, grows (Fig. 2)",
            paper="on the sliding block the GP's error grows with the window size k while BBB's "
            "stays low; on Swimmer (k = 1) the GP's rewards are near random",
            measured=("; ".join(parts) or "no gp_vs_bnn rows in this run")
            + " (change of the GP's minus the BNN's mean log10 MSE at visited states from the "
            "smallest to the largest k; 95% bootstrap over seeds; above 0: the GP falls behind)"
            + cells
            + ".",
            verdict=verdict,
            why=why,
        )
    ]
