"""The study's aggregates: pure functions of the runs, visits and requests tables.

Intervals. Paired differences against naive are over (ordering, seed) pairs, 5 in the default
profile: the t interval (Student's t with n - 1 degrees of freedom, valid at small n when the
differences are roughly normal) is given, beside the exact two-sided sign-flip permutation
p-value of the mean difference (all 2^n sign patterns; valid under symmetry of the differences
alone). Proportions pooled over runs (precision, recall, the PoC count) take the exact
Clopper-Pearson interval. The false-alarm rate, whose guarantee holds over the draw of the
calibration episodes (one draw per run), is averaged over runs with a t interval clipped to
[0, 1].
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import scipy.stats

__all__ = [
    "clopper_pearson",
    "detection_table",
    "paired_table",
    "proof_of_concept_table",
    "sign_flip_p",
    "t_interval",
]

GROUP = ["domain", "protocol", "gate", "setting", "ordering_kind"]
PAIRED_METRICS = (
    "reward_after_2",
    "reward_final",
    "reward_auc",
    "score_final",
    "score_auc",
    "labels_fraction_of_naive",
    "num_requests",
)


def t_interval(values: np.ndarray, level: float) -> tuple[float, float, float]:
    """Mean and Student-t interval (NaN ends below two values or without spread)."""
    values = np.asarray(values, dtype=float)
    mean = float(values.mean()) if len(values) else np.nan
    if len(values) < 2:
        return mean, np.nan, np.nan
    sem = scipy.stats.sem(values)
    if sem == 0:
        return mean, mean, mean
    low, high = scipy.stats.t.interval(level, len(values) - 1, loc=mean, scale=sem)
    return mean, float(low), float(high)


def sign_flip_p(differences: np.ndarray) -> float:
    """Exact two-sided sign-flip p-value of the mean difference (NaN without pairs)."""
    d = np.asarray(differences, dtype=float)
    if not len(d) or len(d) > 16:
        return np.nan if not len(d) else _sign_flip_scipy(d)
    observed = abs(d.mean())
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=len(d))))
    means = np.abs((signs * d).mean(axis=1))
    return float((means >= observed - 1e-12 * max(1.0, observed)).mean())


def _sign_flip_scipy(d: np.ndarray) -> float:
    result = scipy.stats.permutation_test(
        (d,), np.mean, permutation_type="samples", n_resamples=9999, random_state=0
    )
    return float(result.pvalue)


def _rate_interval(rates: np.ndarray, level: float) -> tuple[float, float, float]:
    """The t interval of per-run rates, clipped to [0, 1] (a rate cannot leave it; the t
    interval of a few small rates reaches below 0)."""
    if not len(rates):
        return np.nan, np.nan, np.nan
    mean, low, high = t_interval(rates, level)
    return mean, max(low, 0.0), min(high, 1.0)


def clopper_pearson(successes: int, trials: int, level: float) -> tuple[float, float, float]:
    """Proportion and its exact interval (NaN without trials)."""
    if trials == 0:
        return np.nan, np.nan, np.nan
    ci = scipy.stats.binomtest(successes, trials).proportion_ci(level, method="exact")
    return successes / trials, float(ci.low), float(ci.high)


def _with_kind(frame: pd.DataFrame) -> pd.DataFrame:
    frame = frame.copy()
    frame["ordering_kind"] = np.where(frame["ordering"] == "poc", "poc", "random")
    return frame


def _ci(name: str, values: tuple[float, float, float]) -> dict[str, float]:
    return {name: values[0], f"{name}_low": values[1], f"{name}_high": values[2]}


def paired_table(runs: pd.DataFrame, *, level: float) -> pd.DataFrame:
    """Every learning gate against naive, paired by (protocol, ordering, seed)."""
    runs = _with_kind(runs)
    pair = ["domain", "protocol", "ordering", "seed_index"]
    naive = runs[runs["gate"] == "naive"][[*pair, *PAIRED_METRICS]]
    rows = []
    others = runs[~runs["gate"].isin(["naive", "random_actions"])]
    for key, frame in others.groupby(GROUP, sort=True):
        joined = frame.merge(naive, on=pair, suffixes=("", "_naive"), how="inner")
        for metric in PAIRED_METRICS:
            pairs = joined[[metric, f"{metric}_naive"]].astype(float).dropna()
            d = (pairs[metric] - pairs[f"{metric}_naive"]).to_numpy()
            rows.append(
                {
                    **dict(zip(GROUP, key, strict=True)),
                    "metric": metric,
                    "num_pairs": len(d),
                    "gate_mean": float(pairs[metric].mean()) if len(d) else np.nan,
                    "naive_mean": float(pairs[f"{metric}_naive"].mean()) if len(d) else np.nan,
                    **_ci("difference", t_interval(d, level)),
                    "num_gate_better": int((d > 0).sum()),
                    "sign_flip_p": sign_flip_p(d),
                    "interval_method": f"t interval ({level:g}), exact sign-flip p",
                }
            )
    return pd.DataFrame(rows, columns=[c for c in _paired_columns()])


def _paired_columns() -> list[str]:
    from studies.query_efficiency.schemas import PAIRED

    return list(PAIRED.column_names)


def detection_table(runs: pd.DataFrame, visits: pd.DataFrame, *, level: float) -> pd.DataFrame:
    """Per gate and setting: its decisions against "needed" (the unconditional first excluded)."""
    runs, visits = _with_kind(runs), _with_kind(visits)
    decided = visits[visits["visit_gate"] != "first"]
    rows = []
    learning = runs[runs["gate"] != "random_actions"]
    for key, frame in learning.groupby(GROUP, sort=True):
        group = dict(zip(GROUP, key, strict=True))
        mask = np.ones(len(decided), dtype=bool)
        for name, value in group.items():
            mask &= (decided[name] == value).to_numpy()
        v = decided[mask]
        requested, needed = v["requested"].to_numpy(bool), v["needed"].to_numpy(bool)
        restarts = v[v["trained_before"] & v["probed"]]
        far = frame["false_alarm_rate"].dropna().to_numpy(float)
        pooled = np.nan
        if len(far):
            episodes = frame.loc[frame["false_alarm_rate"].notna(), "num_false_alarm_episodes"]
            pooled = float((far * episodes).sum() / episodes.sum())
        fired = v[v["requested"] & (v["fire_step"] >= 0)]
        horizon = v.loc[v["probed"], "num_steps"].max() if v["probed"].any() else np.nan
        rows.append(
            {
                **group,
                "num_runs": len(frame),
                "num_requests": int(requested.sum()),
                "num_needed": int(needed.sum()),
                **_ci(
                    "precision",
                    clopper_pearson(int((requested & needed).sum()), int(requested.sum()), level),
                ),
                **_ci(
                    "recall",
                    clopper_pearson(int((requested & needed).sum()), int(needed.sum()), level),
                ),
                **_ci("false_alarm_rate", _rate_interval(far, level)),
                "false_alarm_pooled": pooled,
                "alpha": float(frame["alpha"].iloc[0]),
                **_ci(
                    "restart_fire_rate",
                    clopper_pearson(int(restarts["fired"].sum()), len(restarts), level),
                ),
                "detection_step": float(fired["fire_step"].mean()) if len(fired) else np.nan,
                "detection_fraction": float(fired["fire_step"].mean() / horizon)
                if len(fired) and horizon
                else np.nan,
            }
        )
    return pd.DataFrame(rows)


def proof_of_concept_table(runs: pd.DataFrame, *, level: float) -> pd.DataFrame:
    """Per gate on the proof-of-concept sequence: the PoC outcome counted over seeds."""
    poc = runs[runs["ordering"] == "poc"]
    naive = poc[poc["gate"] == "naive"].set_index(["domain", "protocol", "seed_index"])[
        "reward_after_2"
    ]
    rows = []
    keys = ["domain", "protocol", "gate", "setting"]
    for key, frame in poc[~poc["gate"].isin(["naive", "random_actions"])].groupby(keys):
        first_third = frame["requested_positions"].map(
            lambda text: text.split(";")[:2] == ["0", "2"]
        )
        base = naive.reindex(
            pd.MultiIndex.from_frame(frame[["domain", "protocol", "seed_index"]])
        ).to_numpy(float)
        beats = frame["reward_after_2"].to_numpy(float) > base
        both = first_third.to_numpy(bool) & beats
        rows.append(
            {
                **dict(zip(keys, key, strict=True)),
                "num_seeds": len(frame),
                "num_first_and_third": int(first_third.sum()),
                "num_beats_naive": int(beats.sum()),
                "num_both": int(both.sum()),
                **_ci("fraction_both", clopper_pearson(int(both.sum()), len(frame), level)),
            }
        )
    return pd.DataFrame(rows)
