"""The uncertainty-versus-reward study's report: sigma_d against r_d (the paper's Fig. 3b), sigma_d
as a failure detector beside distance from training, and the posterior predictive's calibration.

Every number shown comes from the run's tables (``correlation``, ``detection``, ``episodes``,
``calibration``, ``calibration_states``); the prose that compares them with the paper's claims is
worded from those numbers, so a run that contradicts the paper says so.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from studies.reports.figures import new_figure
from studies.reports.filmstrips import draw_filmstrip, find_filmstrips, pick_filmstrip
from studies.reports.model import Figure, Section, Statistic, Table
from studies.reports.sections.common import finite_number as _number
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
"""Each domain's config section (as :data:`studies.uncertainty_reward.config.DOMAIN_SECTIONS`;
copied so that the report does not import the study's trial code)."""

NOMINAL_LEVELS = (50, 80, 90, 95)
"""The central intervals whose coverage the calibration table holds (``coverage_NN``)."""

FAMILY_COLOURS = dict(
    zip(
        ("bbb", "thakur2019", "mc_dropout", "exact_gp", "sparse_gp", "deep_ensemble"),
        ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"),
        strict=True,
    )
)
"""One colour per family in every calibration figure."""
SPACINGS = {"log": "log-spaced", "linear": "evenly spaced"}
SETTING_STYLES = {"single": "-", "set": "--"}
HEADLINE_FAMILY = "bbb"
"""The paper's own family, whose numbers the index page and the CLI show first."""


def _domain_rule(run: RunResult, domain: str) -> str:
    return run.manifest["config"][DOMAIN_SECTIONS[domain]]["failure"]


def _cells(run: RunResult) -> list[tuple[str, str, str]]:
    """Every (domain, family, setting) of the correlation table, in the config's order."""
    correlation = _table(run, "correlation")
    if correlation.empty:
        return []
    config = run.manifest["config"]
    present = set(map(tuple, correlation[["domain", "family", "setting"]].to_numpy()))
    cells = []
    for domain in config["domains"]:
        for family in config[DOMAIN_SECTIONS[domain]]["families"]:
            for setting in config["settings"]:
                if (domain, family, setting) in present:
                    cells.append((domain, family, setting))
    return cells


def _correlation_row(run: RunResult, cell: tuple[str, str, str], target: str) -> pd.Series | None:
    frame = _table(run, "correlation")
    if frame.empty:
        return None
    domain, family, setting = cell
    rows = frame[
        (frame["domain"] == domain)
        & (frame["family"] == family)
        & (frame["setting"] == setting)
        & (frame["target"] == target)
    ]
    return None if rows.empty else rows.iloc[0]


def _detection_row(run: RunResult, cell: tuple[str, str, str], score: str) -> pd.Series | None:
    frame = _table(run, "detection")
    if frame.empty:
        return None
    domain, family, setting = cell
    rows = frame[
        (frame["domain"] == domain)
        & (frame["family"] == family)
        & (frame["setting"] == setting)
        & (frame["failure_rule"] == _domain_rule(run, domain))
        & (frame["score"] == score)
    ]
    return None if rows.empty else rows.iloc[0]


def _cell_name(cell: tuple[str, str, str]) -> str:
    return f"{cell[0]}, {cell[1]}, {cell[2]}"


def _statistics(run: RunResult, cell: tuple[str, str, str]) -> list[Statistic]:
    """Spearman of sigma_d with r_d and with r_d minus the expert's, and the failure ROC-AUC of
    sigma_d (the distance baseline's in the detail), each as the tables hold it."""
    name = _cell_name(cell)
    out = []
    for target, what in (
        ("reward", "Spearman of sigma_d with r_d"),
        ("regret_reward", "Spearman of sigma_d with r_d minus the expert's r_d (minus the regret)"),
    ):
        row = _correlation_row(run, cell, target)
        if row is None:
            continue
        value, low, high = _interval(row, "spearman")
        if value is not None:
            out.append(
                Statistic(
                    f"{what} ({name})",
                    value,
                    low,
                    high,
                    detail=(
                        f"{int(row['num_episodes'])} episodes of {int(row['num_seeds'])} seeds; "
                        f"{row['confidence_level']:.0%} cluster bootstrap over "
                        f"{int(row['num_contexts'])} contexts"
                    ),
                )
            )
    sigma, distance = _detection_row(run, cell, "sigma_d"), _detection_row(run, cell, "distance")
    if sigma is not None:
        value, low, high = _interval(sigma, "roc_auc")
        if value is not None:
            baseline = "n/a" if distance is None else _fmt(*_interval(distance, "roc_auc"))
            out.append(
                Statistic(
                    f"failure ROC-AUC of sigma_d ({name}; distance from training: {baseline})",
                    value,
                    low,
                    high,
                    detail=(
                        f"failure: {sigma['failure_rule']}, {int(sigma['num_failures'])} of "
                        f"{int(sigma['num_episodes'])} episodes; distance from training: "
                        f"{baseline}; 0.5 is chance"
                    ),
                )
            )
    return out


def _headline_cell(run: RunResult) -> tuple[str, str, str] | None:
    cells = _cells(run)
    if not cells:
        return None
    for cell in cells:
        if cell[1] == HEADLINE_FAMILY and cell[2] == "single":
            return cell
    return cells[0]


def headline(run: RunResult) -> list[Statistic]:
    """The three numbers of the paper's own family (BBB) trained on one context in the first
    domain: sigma_d's Spearman with r_d and with r_d minus the expert's, its failure ROC-AUC."""
    cell = _headline_cell(run)
    return [] if cell is None else _statistics(run, cell)


def _summary_table(run: RunResult) -> pd.DataFrame:
    rows = []
    for cell in _cells(run):
        row = {"domain": cell[0], "family": cell[1], "setting": cell[2]}
        for target, column in (
            ("reward", "Spearman(sigma_d, r_d)"),
            ("regret_reward", "Spearman(sigma_d, r_d - expert)"),
        ):
            found = _correlation_row(run, cell, target)
            row[column] = "n/a" if found is None else _fmt(*_interval(found, "spearman"))
        for score, column in (
            ("sigma_d", "ROC-AUC sigma_d"),
            ("distance", "ROC-AUC distance"),
            ("expert_cost", "ROC-AUC expert cost"),
        ):
            found = _detection_row(run, cell, score)
            row[column] = "n/a" if found is None else _fmt(*_interval(found, "roc_auc"))
        detector = _detection_row(run, cell, "sigma_d")
        if detector is not None:
            row["failure rate"] = _number(detector["failure_rate"])
            row["detector TPR"] = _number(detector["tpr"])
            row["detector FPR"] = _number(detector["fpr"])
        rows.append(row)
    return pd.DataFrame(rows)


def _list(cells: Sequence[tuple[str, str, str]]) -> str:
    return "; ".join(_cell_name(c) for c in cells)


def _comparison(run: RunResult) -> list[str]:
    """Where the tables agree with the paper (sigma_d falls as r_d rises; sigma_d flags
    failures) and where they contradict it, in words."""
    cells = _cells(run)
    below, above, spans = [], [], []
    for cell in cells:
        row = _correlation_row(run, cell, "reward")
        _, low, high = (None, None, None) if row is None else _interval(row, "spearman")
        if low is None:
            continue
        (below if high < 0 else above if low > 0 else spans).append(cell)
    paragraphs = []
    counted = len(below) + len(above) + len(spans)
    if counted:
        text = (
            f"The paper reports that more epistemic uncertainty comes with less reward (a "
            f"negative correlation of sigma_d with r_d). Here the Spearman's 95% interval lies "
            f"below 0 in {len(below)} of {counted} domain x family x setting cells"
        )
        if above:
            text += f"; it lies above 0, contradicting the paper, in {len(above)} ({_list(above)})"
        if spans:
            text += f"; it includes 0, so this run cannot tell, in {len(spans)} ({_list(spans)})"
        paragraphs.append(text + ".")
    better, clearly, chance = [], [], []
    for cell in cells:
        sigma, distance = (
            _detection_row(run, cell, "sigma_d"),
            _detection_row(run, cell, "distance"),
        )
        if sigma is None or distance is None:
            continue
        s, s_low, s_high = _interval(sigma, "roc_auc")
        d, d_low, _ = _interval(distance, "roc_auc")
        if s is None or d is None:
            continue
        if d > s:
            better.append(cell)
            if s_high is not None and d_low is not None and d_low > s_high:
                clearly.append(cell)
        if s_low is not None and s_low <= 0.5:
            chance.append(cell)
    compared = sum(
        1
        for cell in cells
        if (row := _detection_row(run, cell, "sigma_d")) is not None
        and _number(row["roc_auc"]) is not None
    )
    if compared:
        text = (
            "The paper uses sigma_d to detect that a policy is failing in a new context. The "
            "distance of the context from training, which needs no policy at all, detects the "
            f"failures better than sigma_d (a higher ROC-AUC) in {len(better)} of {compared} cells"
        )
        if better:
            text += f" ({_list(better)})"
        if clearly:
            text += f", with disjoint intervals in {len(clearly)} ({_list(clearly)})"
        text += f"; sigma_d's interval reaches down to chance (0.5) in {len(chance)} of {compared}."
        if better:
            text += " Where the distance wins, this run contradicts the paper's case for sigma_d."
        paragraphs.append(text)
    undefined = [
        cell
        for cell in cells
        if (row := _detection_row(run, cell, "sigma_d")) is not None
        and _number(row["roc_auc"]) is None
    ]
    if undefined:
        paragraphs.append(
            "No ROC-AUC where every episode failed or none did (one class only): "
            f"{_list(undefined)}."
        )
    return paragraphs


def _asked(run: RunResult) -> list[str]:
    config = run.manifest["config"]
    paragraphs = [
        "Does a policy's epistemic uncertainty while it acts, summed over an episode (sigma_d), "
        "fall as the episode's summed reward r_d rises, across contexts it was and was not "
        "trained on, and does it flag the episodes in which the policy fails better than the "
        "context's distance from training?",
        f"{config['num_seeds']} seed(s) per domain, family and training setting "
        f"({', '.join(config['settings'])}: one training context, or a set); run seed "
        f"{config['seed']}; intervals are {config['confidence_level']:.0%} cluster bootstraps "
        f"over evaluation contexts ({config['bootstrap_resamples']:,} resamples); calibration "
        f"at {config['calibration_states']} visited states per context with "
        f"{config['calibration_draws']} posterior draws each.",
    ]
    for domain in config["domains"]:
        section = config[DOMAIN_SECTIONS[domain]]
        continuum = (
            f", and {section['continuum_num']} {SPACINGS[section['continuum_spacing']]} values of "
            f"{section['continuum_parameter']} from {section['continuum_start']:g} to "
            f"{section['continuum_stop']:g}"
            if section["continuum_num"]
            else ""
        )
        evaluated = (
            f"listed contexts {', '.join(section['eval_labels'])}"
            if section["eval_labels"]
            else "every listed context"
        )
        demos = (
            f"one demonstration per start state of {section['demo_initial_states']}"
            if section["demo_initial_states"]
            else f"{section['demos_per_context']} demonstrations per context"
        )
        noise = (
            f" with DART noise {section['demo_action_noise']:g}"
            if section["demo_action_noise"]
            else ""
        )
        rule = section["failure"]
        if rule != "no_swing_up":
            rule += f" (fraction {section['failure_fraction']:g})"
        paragraphs.append(
            f"{domain}: families {', '.join(section['families'])}; trained on context "
            f"{section['train_single']} (single) or {', '.join(section['train_set'])} (set), "
            f"{demos}{noise}, window k = {section['window']}; evaluated on "
            f"{evaluated}{continuum}, {section['num_eval_episodes']} episodes each; failure: "
            f"{rule}; detector c = {section['detector_c']:g}, m = {section['detector_m']}, "
            f"t_start = {section['detector_t_start']}, Omega = {section['detector_omega_rule']}."
        )
    return paragraphs


def _colour_norm(values: np.ndarray, log: bool):
    from matplotlib.colors import LogNorm, Normalize

    finite = values[np.isfinite(values)]
    if log and finite.size and finite.min() > 0:
        return LogNorm(finite.min(), finite.max())
    if finite.size:
        return Normalize(finite.min(), finite.max())
    return Normalize(0, 1)


def _scale(ax, axis: str, values: np.ndarray) -> None:
    """A log axis for positive values spanning orders of magnitude, symlog for signed ones."""
    finite = np.abs(values[np.isfinite(values)])
    if finite.size == 0 or finite.max() == 0:
        return
    nonzero = finite[finite > 0]
    if nonzero.size and finite.max() / nonzero.min() > 100:
        setter = ax.set_xscale if axis == "x" else ax.set_yscale
        signed = values[np.isfinite(values)]
        if (signed > 0).all():
            setter("log")
        else:
            setter("symlog", linthresh=float(np.quantile(nonzero, 0.05)))
            if (signed < 0).all():
                # Costs as negative rewards: keep the axis on the negative side it needs.
                limits = (2 * signed.min(), 0.5 * signed.max())
                (ax.set_xlim if axis == "x" else ax.set_ylim)(*limits)


def _scatter_figure(run: RunResult, domain: str, episodes: pd.DataFrame) -> Figure | None:
    config = run.manifest["config"]
    section = config[DOMAIN_SECTIONS[domain]]
    frame = episodes[episodes["domain"] == domain]
    families = [f for f in section["families"] if (frame["family"] == f).any()]
    settings = [s for s in config["settings"] if (frame["setting"] == s).any()]
    if not families or not settings:
        return None
    colour = frame["context_value"].to_numpy(float)
    colour_name = section["continuum_parameter"] or "context value"
    if not np.isfinite(colour).any():
        colour, colour_name = frame["distance"].to_numpy(float), "distance from training"
    norm = _colour_norm(colour, section["continuum_spacing"] == "log")
    figure, axes = new_figure(
        3.0 * len(families) + 1.0,
        2.7 * len(settings),
        nrows=len(settings),
        ncols=len(families),
        squeeze=False,
    )
    mappable = None
    for i, setting in enumerate(settings):
        for j, family in enumerate(families):
            ax = axes[i][j]
            rows = frame[(frame["family"] == family) & (frame["setting"] == setting)]
            values = rows["context_value"].to_numpy(float)
            if colour_name == "distance from training":
                values = rows["distance"].to_numpy(float)
            x = rows["sigma_sum_epistemic"].to_numpy(float)
            y = rows["reward"].to_numpy(float)
            mappable = ax.scatter(
                x, y, c=values, norm=norm, cmap="viridis", s=14, alpha=0.8, rasterized=True
            )
            training = rows["is_training_context"].to_numpy(bool)
            ax.scatter(
                x[training], y[training], facecolors="none", edgecolors="#d62728", s=40, lw=0.8
            )
            _scale(ax, "x", x)
            _scale(ax, "y", y)
            row = _correlation_row(run, (domain, family, setting), "reward")
            rho = "n/a" if row is None else _fmt(*_interval(row, "spearman"))
            ax.set_title(f"{family}, {setting}\nSpearman {rho}", fontsize="small")
            ax.tick_params(labelsize="x-small")
            if i == len(settings) - 1:
                ax.set_xlabel("sigma_d (summed epistemic sigma_t)", fontsize="small")
            if j == 0:
                ax.set_ylabel("r_d (summed reward)", fontsize="small")
    if mappable is not None:
        bar = figure.colorbar(mappable, ax=axes, shrink=0.8)
        bar.set_label(colour_name)
    return Figure(
        f"sigma-vs-reward-{domain.lower()}",
        figure,
        f"{domain}: sigma_d against r_d for every evaluation episode, one panel per family "
        "(columns) and training setting (rows), coloured by the evaluation context"
        f" ({colour_name}{', log scale' if section['continuum_spacing'] == 'log' else ''}); red "
        "rings mark training contexts. Each title gives the Spearman correlation with its 95% "
        "cluster-bootstrap interval from the correlation table.",
    )


def _roc_figure(run: RunResult, domain: str, episodes: pd.DataFrame) -> Figure | None:
    from sklearn.metrics import roc_curve

    config = run.manifest["config"]
    section = config[DOMAIN_SECTIONS[domain]]
    frame = episodes[episodes["domain"] == domain]
    families = [f for f in section["families"] if (frame["family"] == f).any()]
    if not families:
        return None
    figure, axes = new_figure(
        2.9 * len(families) + 0.5, 3.2, ncols=len(families), squeeze=False, sharey=True
    )
    drawn = False
    for j, family in enumerate(families):
        ax = axes[0][j]
        ax.plot([0, 1], [0, 1], color="0.6", lw=0.8, ls=":")
        for setting in config["settings"]:
            rows = frame[(frame["family"] == family) & (frame["setting"] == setting)]
            failed = rows["failed"].to_numpy(bool)
            if failed.all() or not failed.any():
                continue
            for score, column, colour in (
                ("sigma_d", "sigma_sum_epistemic", "#1f77b4"),
                ("distance", "distance", "#ff7f0e"),
            ):
                fpr, tpr, _ = roc_curve(failed, rows[column].to_numpy(float))
                row = _detection_row(run, (domain, family, setting), score)
                auc = "" if row is None else f" {_number(row['roc_auc']):.2f}"
                ax.plot(
                    fpr,
                    tpr,
                    color=colour,
                    ls=SETTING_STYLES.get(setting, "-"),
                    lw=1.4,
                    label=f"{score}, {setting}{auc}",
                )
                drawn = True
        ax.set_title(family, fontsize="small")
        ax.set_xlabel("false-positive rate", fontsize="small")
        if j == 0:
            ax.set_ylabel("true-positive rate", fontsize="small")
        ax.tick_params(labelsize="x-small")
        if ax.lines[1:]:
            ax.legend(fontsize="xx-small", loc="lower right")
    if not drawn:
        return None
    return Figure(
        f"roc-{domain.lower()}",
        figure,
        f"{domain}: ROC curves of sigma_d (blue) and of the distance from training (orange) as "
        f"detectors of failure ({section['failure']}), per family; solid: single training "
        "context, dashed: a set; legends give the detection table's ROC-AUC. A setting in which "
        "every episode failed or none did has no curve.",
    )


def _context_values(episodes: pd.DataFrame) -> pd.DataFrame:
    if episodes.empty:
        return pd.DataFrame(columns=["domain", "context_id", "context_value"])
    return episodes[["domain", "context_id", "context_value"]].drop_duplicates(
        ["domain", "context_id"]
    )


def _reliability_figure(calibration: pd.DataFrame, domains: Sequence[str]) -> Figure:
    figure, axes = new_figure(3.4 * len(domains) + 0.5, 3.4, ncols=len(domains), squeeze=False)
    nominal = np.array(NOMINAL_LEVELS) / 100
    columns = [f"coverage_{level}" for level in NOMINAL_LEVELS]
    for j, domain in enumerate(domains):
        ax = axes[0][j]
        ax.plot([0, 1], [0, 1], color="0.5", lw=0.8, ls=":")
        rows = calibration[calibration["domain"] == domain]
        for (family, trained), group in rows.groupby(["family", rows["distance"] == 0], sort=False):
            ax.plot(
                nominal,
                group[columns].mean().to_numpy(float),
                marker="o",
                ms=3,
                color=FAMILY_COLOURS.get(family),
                ls="-" if trained else "--",
                label=f"{family}{' (training)' if trained else ''}",
            )
        ax.set_title(domain, fontsize="small")
        ax.set_xlabel("nominal coverage", fontsize="small")
        ax.set_ylabel("empirical coverage", fontsize="small")
        ax.set_xlim(0, 1.02)
        ax.set_ylim(0, 1.02)
        ax.tick_params(labelsize="x-small")
        ax.legend(fontsize="xx-small", loc="upper left")
    return Figure(
        "reliability",
        figure,
        "Reliability diagram: the share of the expert's actions inside the policy's central "
        "50/80/90/95% predictive intervals at visited states, against the nominal level, per "
        "family, averaged over seeds and contexts (solid: training contexts, dashed: the "
        "others). On the dotted diagonal the intervals are calibrated; below it they are too "
        "narrow.",
    )


def _pit_figure(states: pd.DataFrame, domains: Sequence[str], families: dict) -> Figure | None:
    states = states[np.isfinite(states["pit"].to_numpy(float))]
    if states.empty:
        return None
    width = max(len(families[d]) for d in domains)
    figure, axes = new_figure(
        2.4 * width + 0.5, 2.3 * len(domains), nrows=len(domains), ncols=width, squeeze=False
    )
    bins = np.linspace(0, 1, 11)
    for i, domain in enumerate(domains):
        for j in range(width):
            ax = axes[i][j]
            if j >= len(families[domain]):
                ax.set_axis_off()
                continue
            family = families[domain][j]
            pit = states.loc[
                (states["domain"] == domain) & (states["family"] == family), "pit"
            ].to_numpy(float)
            if pit.size:
                ax.hist(pit, bins=bins, density=True, color="#4c72b0", alpha=0.8)
            ax.axhline(1.0, color="#d62728", lw=0.8, ls="--")
            ax.set_title(f"{domain}, {family}", fontsize="x-small")
            ax.tick_params(labelsize="xx-small")
    return Figure(
        "pit",
        figure,
        "PIT histograms: where the expert's action falls in the policy's predictive draws, over "
        "every scored state, context and seed. Flat (the dashed line) is calibrated; a U shape: "
        "intervals too narrow; a hump: too wide; a slope: biased.",
    )


def _scores_figure(calibration: pd.DataFrame, domains: Sequence[str]) -> Figure:
    figure, axes = new_figure(
        3.6 * len(domains) + 0.5, 5.4, nrows=2, ncols=len(domains), squeeze=False
    )
    for j, domain in enumerate(domains):
        rows = calibration[calibration["domain"] == domain]
        for i, (column, label) in enumerate((("nll", "NLL per state"), ("crps", "CRPS"))):
            ax = axes[i][j]
            for family, group in rows.groupby("family", sort=False):
                means = group.groupby("context_value")[column].mean()
                ax.plot(
                    means.index,
                    means.to_numpy(float),
                    marker="o",
                    ms=3,
                    color=FAMILY_COLOURS.get(family),
                    label=family,
                )
            values = rows["context_value"].to_numpy(float)
            if (
                np.isfinite(values).all()
                and (values > 0).all()
                and values.max() / values.min() > 20
            ):
                ax.set_xscale("log")
            _scale(ax, "y", rows[column].to_numpy(float))
            ax.set_ylabel(label, fontsize="small")
            ax.tick_params(labelsize="x-small")
            if i == 0:
                ax.set_title(domain, fontsize="small")
                ax.legend(fontsize="xx-small")
            else:
                ax.set_xlabel("context value", fontsize="small")
    return Figure(
        "nll-crps",
        figure,
        "Negative log likelihood and CRPS of the expert's actions under the policy's posterior "
        "predictive, per family and evaluation context (mean over seeds and settings); lower "
        "is better.",
    )


def _sharpness_figure(calibration: pd.DataFrame, domains: Sequence[str]) -> Figure:
    figure, axes = new_figure(3.4 * len(domains) + 0.5, 3.4, ncols=len(domains), squeeze=False)
    for j, domain in enumerate(domains):
        ax = axes[0][j]
        rows = calibration[calibration["domain"] == domain]
        for family, group in rows.groupby("family", sort=False):
            ax.scatter(
                group["rmse"],
                group["sharpness"],
                s=12,
                alpha=0.7,
                color=FAMILY_COLOURS.get(family),
                label=family,
                rasterized=True,
            )
        both = rows[["rmse", "sharpness"]].to_numpy(float).ravel()
        both = both[np.isfinite(both) & (both > 0)]
        if both.size:
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.plot([both.min(), both.max()], [both.min(), both.max()], color="0.5", lw=0.8, ls=":")
        ax.set_title(domain, fontsize="small")
        ax.set_xlabel("RMSE of the predictive mean", fontsize="small")
        ax.set_ylabel("sharpness (mean predictive std)", fontsize="small")
        ax.tick_params(labelsize="x-small")
        ax.legend(fontsize="xx-small")
    return Figure(
        "sharpness-vs-error",
        figure,
        "Sharpness against error: each point is one seed, setting and context; on the dotted "
        "diagonal the predictive std matches the error; below it the policy is overconfident.",
    )


def _calibration_section(run: RunResult, episodes: pd.DataFrame) -> Section | None:
    calibration = _table(run, "calibration")
    if calibration.empty:
        return None
    config = run.manifest["config"]
    domains = [d for d in config["domains"] if (calibration["domain"] == d).any()]
    calibration = calibration.merge(
        _context_values(episodes), on=["domain", "context_id"], how="left"
    )
    families = {
        d: [
            f
            for f in config[DOMAIN_SECTIONS[d]]["families"]
            if ((calibration["domain"] == d) & (calibration["family"] == f)).any()
        ]
        for d in domains
    }
    columns = [f"coverage_{level}" for level in NOMINAL_LEVELS]
    summary = (
        calibration.assign(trained=calibration["distance"] == 0)
        .groupby(["domain", "family", "trained"], sort=False)[
            [*columns, "nll", "crps", "rmse", "sharpness", "pit_ks"]
        ]
        .mean()
        .reset_index()
    )
    figures = [_reliability_figure(calibration, domains)]
    states = _table(run, "calibration_states")
    notes = []
    if not states.empty and "pit" in states:
        pit = _pit_figure(states, domains, families)
        if pit is not None:
            figures.append(pit)
    else:
        notes.append("No calibration_states table: no PIT histogram.")
    figures += [_scores_figure(calibration, domains), _sharpness_figure(calibration, domains)]
    over = summary[summary["coverage_90"] < 0.9]
    prose = [
        "How well the policy's posterior predictive covers the expert's action at states the "
        "policy visited, in training contexts and in the others.",
        f"The 90% interval holds fewer than 90% of the expert's actions in {len(over)} of "
        f"{len(summary)} domain x family x (training or not) groups, i.e. those predictives are "
        "overconfident there.",
    ]
    return Section(
        "Calibration",
        prose=tuple(prose),
        tables=(
            Table(
                "Calibration by domain, family and whether the context was trained on",
                summary,
                "Means over seeds, settings and contexts of the calibration table's columns.",
            ),
        ),
        figures=tuple(figures),
        notes=tuple(notes),
    )


def _behaviour_section(run: RunResult) -> Section | None:
    """One filmstrip per domain, of the headline family where it has one."""
    artifacts, problems = find_filmstrips(run.path)
    if not artifacts and not problems:
        return None
    config = run.manifest["config"]
    figures = []
    for domain in config["domains"]:
        families = config[DOMAIN_SECTIONS[domain]]["families"]
        order = [HEADLINE_FAMILY, *(f for f in families if f != HEADLINE_FAMILY)]
        artifact = pick_filmstrip(artifacts, domain, order)
        if artifact is None:
            continue
        family = artifact.key["family"]
        section = config[DOMAIN_SECTIONS[domain]]
        figures.append(
            draw_filmstrip(
                f"filmstrip-{domain.lower()}",
                f"{domain}: {family} trained on context {section['train_single']}",
                artifact,
                f"{domain}, {family} (seed 0, trained on context {section['train_single']}): "
                "one episode in the training context (top) and one in the untrained context "
                f"{section['filmstrip_context']} (bottom), from the same start state as the "
                "evaluation's first episode, acting with the predictive mean. Under each row "
                "of frames: the epistemic sigma_t at every step, the smoothed sigma_t the "
                f"detector compares (m = {section['detector_m']}) and its threshold c * Omega "
                f"(c = {section['detector_c']:g}); a red cross marks where the detector would "
                "fire (after t_start), grey lines the steps the frames show.",
            )
        )
    if not figures and not problems:
        return None
    return Section(
        "Pictures of behaviour",
        prose=(
            "What the policy does where its uncertainty rises: frames of one episode in a "
            "trained and in an untrained context, each above its sigma_t trace. The frames are "
            "rendered with render_mode='rgb_array' by the domain's Gymnasium env, wrapped so "
            "that the policy sees the windows it was trained on.",
        ),
        figures=tuple(figures),
        notes=tuple(problems),
    )


def sections(run: RunResult) -> list[Section]:
    config = run.manifest["config"]
    episodes = _table(run, "episodes")
    notes = []
    if not {"correlation", "detection"} <= set(run.tables):
        notes.append(
            "The correlation and detection tables are computed once every trial has finished; "
            "this run is not complete, so the headline numbers and the comparison are missing."
        )
    statistics = []
    for domain in config["domains"]:
        for cell in _cells(run):
            if cell[0] == domain and cell[1] == HEADLINE_FAMILY:
                statistics += _statistics(run, cell)
    if not statistics:
        cell = _headline_cell(run)
        statistics = [] if cell is None else _statistics(run, cell)
    summary = _summary_table(run)
    tables = []
    if not summary.empty:
        tables.append(
            Table(
                "sigma_d against reward and as a failure detector, every cell",
                summary,
                "One row per domain, family and setting: Spearman correlations and ROC-AUCs "
                "(failure by the domain's rule) with their 95% cluster-bootstrap intervals, and "
                "the threshold detector's rates at c * Omega.",
            )
        )
    figures = []
    if not episodes.empty:
        for domain in config["domains"]:
            if (episodes["domain"] == domain).any():
                for draw in (_scatter_figure, _roc_figure):
                    made = draw(run, domain, episodes)
                    if made is not None:
                        figures.append(made)
    out = [
        Section(
            "Uncertainty against reward",
            prose=(*_asked(run), *_comparison(run)),
            statistics=tuple(statistics),
            tables=tuple(tables),
            figures=tuple(figures),
            notes=tuple(notes),
        )
    ]
    behaviour = _behaviour_section(run)
    if behaviour is not None:
        out.append(behaviour)
    calibration = _calibration_section(run, episodes)
    if calibration is not None:
        out.append(calibration)
    training = training_section(
        _table(run, "fits"),
        _table(run, "loss_curves"),
        budget_text=budget_text(config, DOMAIN_SECTIONS),
        keys=["domain", "family", "setting"],
        domains=list(config["domains"]),
    )
    if training is not None:
        out.append(training)
    return out


def _spearman_text(run: RunResult, cell: tuple[str, str, str], target: str) -> str | None:
    row = _correlation_row(run, cell, target)
    if row is None:
        return None
    value, low, high = _interval(row, "spearman")
    return None if value is None else _fmt(value, low, high)


def _interval_side(run: RunResult, cell: tuple[str, str, str], target: str) -> str | None:
    """``"below"`` / ``"above"`` / ``"spans"``: where the Spearman's interval lies against 0."""
    row = _correlation_row(run, cell, target)
    if row is None:
        return None
    _, low, high = _interval(row, "spearman")
    if low is None:
        return None
    return "below" if high < 0 else "above" if low > 0 else "spans"


def _verdict(sides: Sequence[str | None], want: str = "below") -> str:
    measured = [s for s in sides if s is not None]
    if not measured:
        return "not measured"
    hits = sum(s == want for s in measured)
    if hits == len(measured):
        return "holds"
    return "partly holds" if hits else "does not hold"


def claims(run: RunResult):
    """The paper's Fig. 3b claim (sigma_d falls as r_d rises, strongly, on the pendulum) and the
    use it makes of it (sigma_d stands in for the reward the learner cannot see, so it must
    track the policy's own shortfall, not only how hard the context is)."""
    from studies.reports.claims import Claim

    cells = _cells(run)
    furuta = [c for c in cells if c[0] == "Furuta"]
    out = []
    paper_family = [c for c in furuta if c[1] == HEADLINE_FAMILY]
    measured = "; ".join(
        f"{c[1]} trained on {'one tip' if c[2] == 'single' else 'a set of tips'}: Spearman "
        f"{_spearman_text(run, c, 'reward')}"
        for c in paper_family
        if _spearman_text(run, c, "reward") is not None
    )
    others = [c for c in furuta if c[1] != HEADLINE_FAMILY]
    other_sides = [_interval_side(run, c, "reward") for c in others]
    if others:
        below = sum(s == "below" for s in other_sides)
        measured += (
            f". Over the other families on the pendulum, the interval lies below 0 in {below} of "
            f"{sum(s is not None for s in other_sides)} family x setting cells"
        )
    pendulum = _verdict([_interval_side(run, c, "reward") for c in paper_family])
    out.append(
        Claim(
            claim="On the Furuta pendulum, more predictive uncertainty comes with less reward "
            "(sigma_d against r_d, Fig. 3b)",
            paper="a strong, close to linear inverse relation on the physical pendulum (BBB); "
            "shown as a scatter, never computed as a number",
            measured=(measured or "no Furuta cell in this run")
            + " (Spearman correlation of sigma_d with r_d over every evaluation episode, 95% "
            "cluster bootstrap over contexts; simulated pendulum).",
            verdict=pendulum,
            why=""
            if pendulum in ("holds", "not measured")
            else "unsure's pendulum is simulated (QUBE-Servo 2 mechanics) and evaluated on a "
            "continuum of tip masses, some far outside training, with the expert on the same "
            "starts; the paper's scatter is of the physical device",
        )
    )
    headline_cells = [c for c in cells if c[1] == HEADLINE_FAMILY]
    regret_sides = [_interval_side(run, c, "regret_reward") for c in headline_cells]
    partial_sides = [_interval_side(run, c, "reward_given_expert") for c in headline_cells]
    parts = []
    for cell in headline_cells:
        regret = _spearman_text(run, cell, "regret_reward")
        partial = _spearman_text(run, cell, "reward_given_expert")
        sigma, distance = (
            _detection_row(run, cell, "sigma_d"),
            _detection_row(run, cell, "distance"),
        )
        auc = "n/a" if sigma is None else _fmt(*_interval(sigma, "roc_auc"))
        baseline = "n/a" if distance is None else _fmt(*_interval(distance, "roc_auc"))
        parts.append(
            f"{_cell_name(cell)}: with r_d minus the expert's r_d {regret}, partial given the "
            f"expert's r_d {partial}; failure ROC-AUC {auc} against distance from training "
            f"{baseline}"
        )
    verdict = _verdict(regret_sides + partial_sides)
    out.append(
        Claim(
            claim="sigma_d tracks the policy's own failure, not only how hard a context is for "
            "anyone (what the gate needs of it)",
            paper="assumed: the active learner uses sigma_d in place of the unseen reward; the "
            "paper does not separate the two",
            measured=("; ".join(parts) or "no BBB cell in this run")
            + " (Spearman with 95% cluster-bootstrap intervals; the partial correlation removes "
            "what the expert's own reward on the same start explains).",
            verdict=verdict,
            why=""
            if verdict == "holds"
            else "a raw correlation can be strong only because some contexts are hard for any "
            "controller; where the regret or partial correlation's interval reaches 0, sigma_d "
            "says little about the policy's own shortfall",
        )
    )
    return out
