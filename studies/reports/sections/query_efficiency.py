"""The query-efficiency study's report: the paper's Fig. 4 (summed reward after two requests,
active against naive) and Fig. 5 (requests against summed reward per gate setting), the probes'
uncertainty traces with their thresholds, the conformal gate's false-alarm rate against alpha,
and the paper's numbers beside this run's.

Every number shown comes from the run's tables (``runs``, ``traces``, ``paired``, ``detection``,
``proof_of_concept``); the prose counts from them, so a run that contradicts the paper says so.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from studies.query_efficiency.analysis import t_interval
from studies.reports.figures import new_figure
from studies.reports.model import Figure, Section, Statistic, Table
from studies.reports.sections.common import finite_number as _finite
from studies.reports.sections.common import table as _table
from studies.reports.sections.training import budget_text, training_section
from studies.store import RunResult

PAPER_NUMBERS = pd.DataFrame(
    [
        ("HalfCheetah", "summed reward after two requests, active (BBB)", "≈46,700"),
        ("HalfCheetah", "summed reward after two requests, naive", "≈32,000"),
        ("Swimmer", "summed reward after two requests, active (BBB)", "≈3,050"),
        ("Swimmer", "summed reward after two requests, naive", "≈1,130"),
        ("HalfCheetah", "mean requests of 10, random orders, per (c, m)", "2.0 to 4.6"),
        ("Swimmer", "mean requests of 10, random orders, per (c, m)", "5.2 to 6.0"),
    ],
    columns=["domain", "quantity", "paper (Thakur et al. 2019, Figs. 4 and 5, read from plots)"],
)
"""The paper's proof-of-concept and randomised-order numbers (the original's notebook outputs;
``original-code-facts.md`` section 7.4 and 7.5)."""

LEVEL_TEXT = "95 % t interval over seeds"


def _paired_row(run: RunResult, domain: str, gate: str, metric: str) -> pd.Series | None:
    paired = _table(run, "paired")
    if paired.empty:
        return None
    rows = paired[
        (paired["domain"] == domain)
        & (paired["gate"] == gate)
        & (paired["protocol"] == "paper")
        & (paired["ordering_kind"] == "poc")
        & (paired["metric"] == metric)
    ]
    return None if rows.empty else rows.iloc[0]


def headline(run: RunResult) -> list[Statistic]:
    """Per domain: the detector's advantage over naive after two requests on the PoC sequence."""
    out = []
    for domain in run.manifest["config"]["domains"]:
        row = _paired_row(run, domain, "detector", "reward_after_2")
        if row is None or _finite(row["difference"]) is None:
            continue
        low, high = _finite(row["difference_low"]), _finite(row["difference_high"])
        out.append(
            Statistic(
                f"{domain}: detector - naive, summed reward after two requests",
                float(row["difference"]),
                low if high is not None else None,
                high if low is not None else None,
                "reward",
                f"{LEVEL_TEXT} ({int(row['num_pairs'])} paired seeds; exact sign-flip p = "
                f"{float(row['sign_flip_p']):.3g})",
            )
        )
    return out


def _conformal_statistics(run: RunResult) -> list[Statistic]:
    detection = _table(run, "detection")
    if detection.empty:
        return []
    rows = detection[(detection["gate"] == "conformal") & (detection["ordering_kind"] == "poc")]
    out = []
    for row in rows.itertuples():
        value = _finite(row.false_alarm_rate)
        if value is None:
            continue
        low, high = _finite(row.false_alarm_rate_low), _finite(row.false_alarm_rate_high)
        out.append(
            Statistic(
                f"{row.domain} ({row.protocol}): conformal false-alarm rate at alpha = "
                f"{row.alpha:g}",
                value,
                low if high is not None else None,
                high if low is not None else None,
                "",
                f"fresh episodes of trained contexts, final threshold; {LEVEL_TEXT} "
                f"({int(row.num_runs)} runs)",
            )
        )
    return out


def _poc_prose(run: RunResult) -> list[str]:
    poc = _table(run, "proof_of_concept")
    if poc.empty:
        return ["The proof_of_concept table is missing: the run is incomplete."]
    lines = []
    for row in poc[poc["gate"].isin(["detector", "conformal"])].itertuples():
        lines.append(
            f"{row.domain}, {row.protocol}, {row.gate} {row.setting}: first and third context "
            f"requested first in {row.num_first_and_third} of {row.num_seeds} seeds, more summed "
            f"reward than naive after two requests in {row.num_beats_naive}, both in "
            f"{row.num_both} (the issue's check asks for both in at least 4 of 5: "
            f"{'holds' if row.num_both >= 0.8 * row.num_seeds else 'does not hold'})."
        )
    return lines


def _fig4(run: RunResult, runs: pd.DataFrame) -> Figure | None:
    poc = runs[(runs["ordering"] == "poc") & (runs["protocol"] == "paper")]
    domains = list(dict.fromkeys(poc["domain"]))
    gates = [
        g for g in ("detector", "conformal", "quantile", "naive", "oracle") if g in set(poc["gate"])
    ]
    if not domains or not gates:
        return None
    figure, axes = new_figure(4.6 * len(domains), 4.2, ncols=len(domains), squeeze=False)
    for ax, domain in zip(axes[0], domains, strict=True):
        frame = poc[(poc["domain"] == domain) & poc["gate"].isin(gates)].dropna(
            subset=["reward_after_2"]
        )
        labels, means, errors = [], [], []
        for (gate, setting), group in frame.groupby(["gate", "setting"], sort=False):
            values = group["reward_after_2"].to_numpy(float)
            mean, low, high = t_interval(values, 0.95)
            labels.append(gate if setting == "-" else f"{gate} {setting}")
            means.append(mean)
            errors.append([mean - low, high - mean] if np.isfinite(low) else [0.0, 0.0])
            ax.scatter([len(labels) - 1] * len(values), values, s=8, color="k", zorder=3)
        positions = np.arange(len(labels))
        ax.bar(positions, means, yerr=np.array(errors).T, capsize=3, color="#9ecae1")
        ax.set_xticks(positions, labels, fontsize=7, rotation=40, ha="right")
        ax.set_title(domain)
        ax.set_ylabel("summed reward after two requests")
    return Figure(
        "fig4-after-two-requests",
        figure,
        "The paper's Fig. 4 on the proof-of-concept sequences: the summed mean reward over the "
        "evaluation contexts of the policy right after its second request, per gate (bars: mean "
        "over seeds with a 95 % t interval; dots: seeds). Runs that made fewer than two requests "
        "have no value and are left out.",
    )


def _fig5(run: RunResult, runs: pd.DataFrame) -> Figure | None:
    frame = runs[runs["protocol"].isin(["paper", "-"]) | (runs["gate"] == "random_actions")]
    domains = list(dict.fromkeys(frame["domain"]))
    if not domains:
        return None
    figure, axes = new_figure(4.2 * len(domains), 6.4, nrows=2, ncols=len(domains), squeeze=False)
    colours = {
        "detector": "#1f77b4",
        "conformal": "#2ca02c",
        "quantile": "#9467bd",
        "naive": "#d62728",
        "oracle": "#8c564b",
        "random_actions": "#7f7f7f",
        "random_requests": "#ff7f0e",
    }
    metrics = (("reward_final", "final summed reward"), ("score_final", "final normalised score"))
    for row, (metric, label) in enumerate(metrics):
        for ax, domain in zip(axes[row], domains, strict=True):
            d = frame[frame["domain"] == domain]
            means = d.groupby(["gate", "setting"], sort=True)[["num_requests", metric]].mean()
            learned = means.loc[means.index.get_level_values("gate") != "random_actions", metric]
            low, high = float(learned.min()), float(learned.max())
            pad = 0.15 * (high - low) or 0.05 * abs(high) or 1.0
            for (gate, _), point in means.iterrows():
                y, name = float(point[metric]), gate
                if gate == "random_actions" and y < low - 10 * pad:
                    # Random actions can be orders of magnitude worse (the sliding block's
                    # lightest masses): pinned to the bottom edge so the learners stay readable.
                    name, y = f"random_actions ({y:.3g}, off scale)", low - pad
                ax.scatter(
                    point["num_requests"],
                    y,
                    color=colours.get(gate, "k"),
                    s=30 if gate != "random_requests" else 12,
                    label=name,
                    marker="v" if name != gate else "o",
                )
            handles, names = ax.get_legend_handles_labels()
            unique = dict(zip(names, handles, strict=True))
            ax.legend(unique.values(), unique.keys(), fontsize=7)
            ax.set_title(domain)
            ax.set_xlabel("requests (mean over seeds and orderings)")
            ax.set_ylabel(label)
    return Figure(
        "fig5-requests-against-reward",
        figure,
        "The paper's Fig. 5: for every gate setting the mean number of requests against the "
        "mean final summed reward (top) and expert-normalised score (bottom: per context "
        "(r - r_random) / (r_expert - r_random) clipped to [0, 1], averaged; the raw sum is "
        "dominated by the contexts with the largest costs), over all orderings and seeds of the "
        "paper protocol; random actions sit at zero requests (a triangle pinned to the bottom "
        "edge, its value in the legend, where it is far off scale), naive at one per position, "
        "each random-request schedule beside the active run whose budget it matched.",
    )


def _traces_figure(run: RunResult) -> Figure | None:
    traces = _table(run, "traces")
    if traces.empty:
        return None
    traces = traces[(traces["seed_index"] == 0) & (traces["protocol"] == "paper")]
    gates = [g for g in ("detector", "conformal") if g in set(traces["gate"])]
    domains = list(dict.fromkeys(traces["domain"]))
    if not gates or not domains:
        return None
    figure, axes = new_figure(
        4.2 * len(domains), 2.8 * len(gates), nrows=len(gates), ncols=len(domains), squeeze=False
    )
    for i, gate in enumerate(gates):
        for j, domain in enumerate(domains):
            ax = axes[i][j]
            frame = traces[(traces["gate"] == gate) & (traces["domain"] == domain)]
            setting = sorted(set(frame["setting"]))[0] if len(frame) else ""
            frame = frame[frame["setting"] == setting]
            for _, v in frame.groupby("visit_index"):
                line = ax.plot(
                    v["step"], v["smoothed"], lw=1, label=f"pos {v['position'].iloc[0]}"
                )[0]
                ax.hlines(
                    v["threshold"].iloc[0],
                    0,
                    v["step"].max(),
                    colors=line.get_color(),
                    lw=0.8,
                    linestyles="--",
                )
                fired = v[v["fired_here"]]
                ax.scatter(fired["step"], fired["smoothed"], marker="x", color="red", zorder=3)
            ax.set_title(f"{domain}: {gate} {setting}, seed 0", fontsize=9)
            ax.set_xlabel("probe step")
            ax.set_ylabel("smoothed sigma_t")
            if len(frame):
                ax.legend(fontsize=6)
    return Figure(
        "uncertainty-traces",
        figure,
        "The probes of seed 0 on the proof-of-concept sequences: the smoothed sigma_t of every "
        "probe (one line per visit, by position), its threshold in force (dashed, same colour: "
        "c * Omega for the detector, the conformal quantile for the conformal gate) and the step "
        "where the gate fired and requested (red cross).",
    )


def _far_figure(run: RunResult) -> Figure | None:
    detection = _table(run, "detection")
    if detection.empty:
        return None
    rows = detection[(detection["gate"] == "conformal") & detection["false_alarm_rate"].notna()]
    if rows.empty:
        return None
    figure, ax = new_figure(4.5, 3.6)
    for (domain, protocol, kind), group in rows.groupby(["domain", "protocol", "ordering_kind"]):
        group = group.sort_values("alpha")
        err = np.vstack(
            [
                group["false_alarm_rate"]
                - group["false_alarm_rate_low"].fillna(group["false_alarm_rate"]),
                group["false_alarm_rate_high"].fillna(group["false_alarm_rate"])
                - group["false_alarm_rate"],
            ]
        )
        ax.errorbar(
            group["alpha"],
            group["false_alarm_rate"],
            yerr=err,
            marker="o",
            capsize=3,
            label=f"{domain} ({protocol}, {kind})",
        )
    top = float(rows["alpha"].max()) * 1.3
    ax.plot([0, top], [0, top], color="k", lw=0.8, ls="--", label="rate = alpha")
    ax.set_xlabel("alpha")
    ax.set_ylabel("false-alarm rate on trained contexts")
    ax.legend(fontsize=7)
    return Figure(
        "conformal-false-alarms",
        figure,
        "The conformal gate's measured false-alarm rate: the fraction of fresh episodes of the "
        "trained contexts that its final threshold flags, mean over runs with a 95 % t interval, "
        "against alpha. The guarantee is that it lies at or below the diagonal (within the "
        "interval).",
    )


def _after_two_text(rewards: pd.Series) -> str:
    """The mean summed reward after two requests over the runs that made two; a run that
    stopped at one request has none, and the count says how many did."""
    if rewards.empty:
        return "not run"
    made = rewards.dropna()
    if made.empty:
        return f"none: fewer than two requests in all {len(rewards)} runs"
    if len(made) < len(rewards):
        return f"{made.mean():,.0f} ({len(made)} of {len(rewards)} runs made two requests)"
    return f"{made.mean():,.0f}"


def _comparison_table(run: RunResult, runs: pd.DataFrame) -> pd.DataFrame:
    ours = []
    for row in PAPER_NUMBERS.itertuples(index=False):
        domain, quantity = row[0], row[1]
        d = runs[(runs["domain"] == domain) & (runs["protocol"] == "paper")]
        value = "not run"
        if len(d):
            if "active" in quantity or "naive" in quantity:
                gate = "detector" if "active" in quantity else "naive"
                value = _after_two_text(
                    d[(d["gate"] == gate) & (d["ordering"] == "poc")]["reward_after_2"]
                )
            else:
                sel = d[(d["gate"] == "detector") & (d["ordering"] != "poc")]
                if len(sel):
                    means = sel.groupby("setting")["num_requests"].mean()
                    value = f"{means.min():.1f} to {means.max():.1f}"
        ours.append(value)
    table = PAPER_NUMBERS.copy()
    table["this run"] = ours
    return table


def sections(run: RunResult) -> list[Section]:
    runs = _table(run, "runs")
    notes = []
    if not {"paired", "detection", "proof_of_concept"} <= set(run.tables):
        notes.append("The aggregate tables are missing: the run is incomplete or has failures.")
    if runs.empty:
        return [Section("Query efficiency", notes=("The runs table is missing.", *notes))]
    config = run.manifest["config"]
    asked = (
        f"Domains {', '.join(config['domains'])}; protocols {', '.join(config['protocols'])}; "
        f"gates {', '.join(config['gates'])}; {config['num_seeds']} seeds, each with its own "
        "orderings, demonstrations, fit seeds and evaluation starts, shared by every gate (so "
        "the comparisons are paired). A request is 'needed' when the policy in force was below "
        "the oracle's bar on that context; the expert-normalised score clips (r - r_random) / "
        "(r_expert - r_random) to [0, 1] per context and averages over contexts."
    )
    learning = runs[~runs["gate"].isin(["random_actions"])]
    for domain, frame in learning.groupby("domain"):
        lowest = frame["score_final"].min()
        if lowest > 0.98:
            notes.append(
                f"{domain}: every learner's final expert-normalised score is above {lowest:.3f} "
                "(uniform random actions are so much worse than any learned policy there that the "
                "score saturates near 1); compare the raw sums and the contexts at the expert's "
                "level instead."
            )
    figures = [
        f
        for f in (
            _fig4(run, runs),
            _fig5(run, runs),
            _traces_figure(run),
            _far_figure(run),
        )
        if f is not None
    ]
    tables = [
        Table(
            "Against the paper",
            _comparison_table(run, runs),
            "The paper's numbers (MuJoCo, the original's BBB and seeds) beside this run's "
            "means. Differences where known: the original's demonstrators, its 10001 training "
            "epochs, unseeded validation and the one-probe protocol; a domain this run did not "
            "include says 'not run'.",
        )
    ]
    for name, caption in (
        ("proof_of_concept", "The proof-of-concept outcome counted over seeds."),
        ("detection", "Requests against 'needed', false alarms on trained contexts."),
    ):
        frame = _table(run, name)
        if not frame.empty:
            tables.append(Table(name, frame, caption))
    paired = _table(run, "paired")
    if not paired.empty:
        tables.append(
            Table(
                "paired (summed reward after two requests and at the end)",
                paired[
                    paired["metric"].isin(
                        ["reward_after_2", "reward_final", "labels_fraction_of_naive"]
                    )
                ],
                "Each gate against naive, paired by seed and ordering: mean difference with a 95 % "
                "t interval and the exact sign-flip p-value.",
            )
        )
    out = [
        Section(
            "Query efficiency",
            prose=(asked, *_poc_prose(run)),
            statistics=tuple(headline(run) + _conformal_statistics(run)),
            tables=tuple(tables),
            figures=tuple(figures),
            notes=tuple(notes),
        )
    ]
    training = _training(run, config)
    if training is not None:
        out.append(training)
    return out


_FAMILY_OF_PROTOCOL = {"paper": "bbb", "thakur2019-code": "thakur2019"}


def _training(run: RunResult, config: dict) -> Section | None:
    """The "Training budgets" section over the run's distinct fits: a fit served from the
    cache (another gate's run fitted the same data with the same seed) repeats one already
    shown, so it is left out of the curves and the counts."""
    from studies.query_efficiency.config import DOMAIN_SECTIONS
    from studies.query_efficiency.schemas import _KEY_NAMES

    requests = _table(run, "requests")
    curves = _table(run, "loss_curves")
    if curves.empty or "late_improvement" not in requests:
        return None
    keys = [*_KEY_NAMES, "request_index"]
    fresh = requests[~requests["cache_hit"].astype(bool)]
    curves = curves.merge(fresh[keys], on=keys, how="inner")
    families = [_FAMILY_OF_PROTOCOL[p] for p in config["protocols"]]
    return training_section(
        fresh.rename(columns={"model": "family"}),
        curves.rename(columns={"model": "family"}),
        budget_text=budget_text(config, DOMAIN_SECTIONS, families=families)
        + " A run refits after every request from scratch, so the same budget meets every "
        "data size from one context's demonstrations to all of them; colours are the request.",
        keys=["domain", "family"],
        domains=list(config["domains"]),
        curve_ids=("request_index", "protocol", "gate", "ordering", "setting", "seed_index"),
    )


def _paired_text(row: pd.Series | None) -> str:
    if row is None or _finite(row["difference"]) is None:
        return "n/a"
    low, high = _finite(row["difference_low"]), _finite(row["difference_high"])
    interval = "" if low is None or high is None else f" [{low:.4g}, {high:.4g}]"
    return f"{float(row['difference']):.4g}{interval} ({int(row['num_pairs'])} paired seeds)"


def _paired_of(
    run: RunResult, domain: str, kind: str, metric: str, setting: str | None = None
) -> pd.Series | None:
    """The detector's paired row (paper protocol); the first setting unless one is named."""
    paired = _table(run, "paired")
    if paired.empty:
        return None
    rows = paired[
        (paired["domain"] == domain)
        & (paired["gate"] == "detector")
        & (paired["protocol"] == "paper")
        & (paired["ordering_kind"] == kind)
        & (paired["metric"] == metric)
    ]
    if setting is not None:
        rows = rows[rows["setting"] == setting]
    return None if rows.empty else rows.iloc[0]


def _detector_settings(run: RunResult, domain: str, kind: str) -> list[str]:
    paired = _table(run, "paired")
    if paired.empty:
        return []
    rows = paired[
        (paired["domain"] == domain)
        & (paired["gate"] == "detector")
        & (paired["protocol"] == "paper")
        & (paired["ordering_kind"] == kind)
    ]
    return sorted(rows["setting"].unique())


def _detector_poc_rows(frame: pd.DataFrame, domain: str, setting: str) -> pd.DataFrame:
    """``frame``'s rows of the detector's proof-of-concept runs (paper protocol) at ``setting``."""
    if frame.empty:
        return frame
    return frame[
        (frame["domain"] == domain)
        & (frame["gate"] == "detector")
        & (frame["protocol"] == "paper")
        & (frame["ordering"] == "poc")
        & (frame["setting"] == setting)
    ]


def _runs_with_fewer_than_two_requests(run: RunResult, domain: str, setting: str) -> int:
    """How many of the detector's proof-of-concept runs (paper protocol) made under two
    requests, so have no reward after two."""
    rows = _detector_poc_rows(_table(run, "runs"), domain, setting)
    return int((rows["num_requests"] < 2).sum()) if len(rows) else 0


def _replayed_first_and_third_text(run: RunResult, domain: str, setting: str) -> str:
    """Where the live detector missed the first-and-third pattern: the largest c of the offline
    replay grid (the run's own m, t_start and Omega rule) at which it requests the first and
    third contexts first in at least 80 % of seeds, counting only replays whose first two
    decisions are exact (the divergence, if any, is the second request itself or later)."""
    rows = _detector_poc_rows(_table(run, "replay"), domain, setting)
    if rows.empty:
        return ""
    own = rows[rows["is_own_setting"]]
    if own.empty:
        return ""
    own = own.iloc[0]
    rows = rows[
        (rows["replay_m"] == own["replay_m"])
        & (rows["replay_t_start"] == own["replay_t_start"])
        & (rows["replay_omega_rule"] == own["replay_omega_rule"])
    ]
    divergence = rows["divergence_position"]
    decided = (divergence == -1) | (divergence > 2) | ((divergence == 2) & ~rows["censored"])
    pattern = rows["replay_requested_positions"].map(lambda text: text.split(";")[:2] == ["0", "2"])
    counts = (pattern & decided).groupby(rows["replay_c"]).sum()
    seeds = rows.groupby("replay_c")["seed_index"].nunique()
    enough = counts[counts >= 0.8 * seeds]
    where = f"m = {int(own['replay_m'])}, from the run's recorded sigma_t"
    if enough.empty:
        return (
            f"; replayed offline ({where}), no c of the grid {min(seeds.index):g} to "
            f"{max(seeds.index):g} requests the first and third in at least 80 % of seeds"
        )
    best = float(enough.index.max())
    return (
        f"; replayed offline ({where}), the largest c of the grid that requests the first and "
        f"third in at least 80 % of seeds is {best:g} ({int(counts[best])} of "
        f"{int(seeds[best])} seeds), against this run's c = {own['replay_c']:g}"
    )


def _overall(flags: list[bool]) -> str:
    if not flags:
        return "not measured"
    return "holds" if all(flags) else "partly holds" if any(flags) else "does not hold"


def claims(run: RunResult):
    """The paper's Figs. 4 and 5 (the detector requests the first and third contexts of the
    proof-of-concept sequence and beats naive after two requests; on random orderings it nears
    naive's final reward with fewer requests) and the conformal gate's false-alarm rate."""
    from studies.reports.claims import Claim

    domains = run.manifest["config"]["domains"]
    out = []
    poc = _table(run, "proof_of_concept")
    parts, flags = [], []
    for domain in domains:
        rows = (
            poc[
                (poc["domain"] == domain)
                & (poc["gate"] == "detector")
                & (poc["protocol"] == "paper")
            ]
            if not poc.empty
            else poc
        )
        if rows.empty:
            continue
        row = rows.iloc[0]
        paired = _paired_of(run, domain, "poc", "reward_after_2", row["setting"])
        low = None if paired is None else _finite(paired["difference_low"])
        both = int(row["num_both"]) >= 0.8 * int(row["num_seeds"])
        flags.append(bool(both and low is not None and low > 0))
        text = (
            f"{domain}: first and third requested and more reward than naive after two requests "
            f"in {int(row['num_both'])} of {int(row['num_seeds'])} seeds; detector minus naive "
            f"after two requests {_paired_text(paired)}"
        )
        # A run that stops at one request has no reward after two: say so, and what it ended at.
        short = _runs_with_fewer_than_two_requests(run, domain, row["setting"])
        if short:
            final = _paired_of(run, domain, "poc", "reward_final", row["setting"])
            text += (
                f" (fewer than two requests in {short} of {int(row['num_seeds'])} seeds; final "
                f"reward minus naive's {_paired_text(final)})"
            )
        if int(row["num_first_and_third"]) < 0.8 * int(row["num_seeds"]):
            text += _replayed_first_and_third_text(run, domain, row["setting"])
        parts.append(text)
    out.append(
        Claim(
            claim="On the proof-of-concept sequence the gate requests the first and third "
            "contexts and beats naive after two requests (Fig. 4)",
            paper="HalfCheetah about 46.7k against naive's 32.0k, Swimmer about 3.05k against "
            "1.13k, summed over all ten contexts after two requests (read from the original "
            "code's plots)",
            measured=("; ".join(parts) or "no proof-of-concept rows in this run")
            + " (paper protocol, BBB; t interval over paired seeds).",
            verdict=_overall(flags),
            why=""
            if all(flags)
            else "the original's figure is one run per domain; over seeds, a gate that skips "
            "the second context can also skip a third that needed a request, and after two "
            "requests naive has trained on two contexts where the gate may have one",
        )
    )
    parts, flags = [], []
    for domain in domains:
        for setting in _detector_settings(run, domain, "random"):
            fraction = _paired_of(run, domain, "random", "labels_fraction_of_naive", setting)
            final = _paired_of(run, domain, "random", "score_final", setting)
            if fraction is None or final is None:
                continue
            f_high = _finite(fraction["difference_high"])
            s_low = _finite(final["difference_low"])
            fewer = f_high is not None and f_high < 0
            # "Approaches naive": the final expert-normalised score's shortfall is small.
            near = s_low is not None and s_low > -0.1
            flags.append(bool(fewer and near))
            parts.append(
                f"{domain} ({setting}): labels as a fraction of naive's, minus 1, "
                f"{_paired_text(fraction)}; final expert-normalised score minus naive's "
                f"{_paired_text(final)}"
            )
    out.append(
        Claim(
            claim="On randomised orderings the gate approaches naive's final reward with far "
            "fewer requests (Fig. 5)",
            paper="HalfCheetah 2.0 to 4.6 requests of 10, Swimmer 5.2 to 6.0, across the "
            "(c, m) settings, with final rewards near naive's",
            measured=("; ".join(parts) or "no random orderings in this run")
            + " (detector, paper protocol; t intervals over paired orderings and seeds; "
            "'approaches' read as a final score within 0.1 of naive's at the interval's low "
            "end).",
            verdict=_overall(flags),
        )
    )
    detection = _table(run, "detection")
    rows = detection[detection["gate"] == "conformal"] if not detection.empty else detection
    parts, flags = [], []
    for row in rows.itertuples():
        value, low = _finite(row.false_alarm_rate), _finite(row.false_alarm_rate_low)
        if value is None:
            continue
        high = _finite(row.false_alarm_rate_high)
        flags.append(low is not None and low <= row.alpha)
        interval = "" if low is None or high is None else f" [{low:.3g}, {min(high, 1.0):.3g}]"
        parts.append(
            f"{row.domain} {row.protocol} {row.ordering_kind}, alpha {row.alpha:g}: "
            f"{value:.3g}{interval}"
        )
    out.append(
        Claim(
            claim="Beyond the paper: the conformal gate fires on a trained context with "
            "probability at most alpha",
            paper="not in the paper (its threshold c * Omega has no stated false-alarm rate)",
            measured=("; ".join(parts) or "no conformal gate in this run")
            + " (false-alarm rate on fresh trained-context episodes at the final threshold; "
            "mean over runs, t interval).",
            verdict=_overall(flags),
        )
    )
    return out
