"""The study's aggregates: pure functions of an ``episodes`` table (and the settings they need).

Each groups the episodes by domain, family and setting, pools the seeds, and takes confidence
intervals from a cluster bootstrap that resamples evaluation contexts with all their episodes
(:func:`studies.statistics.cluster_bootstrap`). They can be called on any table with the
``episodes`` schema's columns, for example one built by hand with a known answer (the tests do).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
from sklearn.metrics import average_precision_score, roc_auc_score

from lfd.seeds import derive_seed
from studies.statistics import (
    average_precision,
    cluster_bootstrap,
    partial_pearson,
    pearson,
    rank,
    roc_auc,
)

__all__ = [
    "CORRELATION_TARGETS",
    "DETECTION_SCORES",
    "SIGNALS",
    "DetectionSettings",
    "correlation_table",
    "detection_table",
    "signals_table",
]

GROUP = ["domain", "family", "setting"]

CORRELATION_TARGETS = ("reward", "regret_reward", "reward_ratio", "reward_given_expert")
"""What sigma_d is correlated with (the correlation table's ``target`` column)."""

DETECTION_SCORES = ("sigma_d", "distance", "expert_cost")
"""Scores ranked against failure: the policy's sigma_d, the context's distance from training and
the expert's own cost there."""

SIGNALS = (
    "sigma_sum_epistemic",
    "sigma_sum_total",
    "smoothed_mean_epistemic",
    "smoothed_max_epistemic",
    "smoothed_mean_total",
    "smoothed_max_total",
)
"""The uncertainty summaries the signals table compares (``episodes`` columns)."""


@dataclass(frozen=True)
class DetectionSettings:
    """A domain's failure rule and detector, as the detection table records them."""

    failure_rule: str
    failure_fraction: float
    c: float
    m: int
    t_start: int
    omega_rule: str


def _groups(episodes: pd.DataFrame):
    for key, frame in episodes.groupby(GROUP, sort=True):
        yield dict(zip(GROUP, key, strict=True)), frame.reset_index(drop=True)


def _counts(frame: pd.DataFrame) -> dict[str, int]:
    return {
        "num_seeds": int(frame["seed_index"].nunique()),
        "num_contexts": int(frame["context_id"].nunique()),
        "num_episodes": len(frame),
    }


def _with_ci(name: str, result, k: int) -> dict[str, float]:
    return {
        name: float(result.estimate[k]),
        f"{name}_low": float(result.low[k]),
        f"{name}_high": float(result.high[k]),
    }


def correlation_table(
    episodes: pd.DataFrame, *, num_resamples: int, confidence_level: float, seed: int
) -> pd.DataFrame:
    """Pearson and Spearman of sigma_d (``sigma_sum_epistemic``) against each of
    :data:`CORRELATION_TARGETS`, per domain, family and setting."""
    rows = []
    for key, frame in _groups(episodes):
        columns = {
            "sigma": frame["sigma_sum_epistemic"].to_numpy(float),
            "reward": frame["reward"].to_numpy(float),
            "regret_reward": (frame["reward"] - frame["expert_reward"]).to_numpy(float),
            "reward_ratio": frame["reward_ratio"].to_numpy(float),
            "expert": frame["expert_reward"].to_numpy(float),
        }

        def statistic(w: np.ndarray, c: Mapping[str, np.ndarray] = columns) -> np.ndarray:
            # Each variable is ranked once per batch of resamples; Spearman's is Pearson's on them.
            r = {name: rank(values, w) for name, values in c.items()}
            out = []
            for target in ("reward", "regret_reward", "reward_ratio"):
                out += [pearson(c["sigma"], c[target], w), pearson(r["sigma"], r[target], w)]
            out += [
                partial_pearson(c["sigma"], c["reward"], c["expert"], w),
                partial_pearson(r["sigma"], r["reward"], r["expert"], w),
            ]
            return np.stack(out)

        result = cluster_bootstrap(
            statistic,
            frame["context_id"].to_numpy(),
            num_resamples=num_resamples,
            confidence_level=confidence_level,
            seed=derive_seed(seed, "correlation", *key.values()),
        )
        seeds = frame["seed_index"].to_numpy()
        per_seed = np.array([statistic((seeds == s).astype(float)) for s in np.unique(seeds)])
        for t, target in enumerate(CORRELATION_TARGETS):
            spearmans = per_seed[:, 2 * t + 1]
            rows.append(
                {
                    **key,
                    "target": target,
                    **_with_ci("pearson", result, 2 * t),
                    **_with_ci("spearman", result, 2 * t + 1),
                    "spearman_seed_min": float(np.nanmin(spearmans))
                    if np.isfinite(spearmans).any()
                    else np.nan,
                    "spearman_seed_max": float(np.nanmax(spearmans))
                    if np.isfinite(spearmans).any()
                    else np.nan,
                    **_counts(frame),
                    "confidence_level": float(confidence_level),
                }
            )
    return pd.DataFrame(rows)


def _sklearn_or_nan(metric, labels: np.ndarray, scores: np.ndarray) -> float:
    if labels.all() or not labels.any():
        return np.nan
    return float(metric(labels, scores))


def _scores(frame: pd.DataFrame) -> dict[str, np.ndarray]:
    return {
        "sigma_d": frame["sigma_sum_epistemic"].to_numpy(float),
        "distance": frame["distance"].to_numpy(float),
        "expert_cost": -frame["expert_reward"].to_numpy(float),
    }


def detection_table(
    episodes: pd.DataFrame,
    *,
    settings: Mapping[str, DetectionSettings],
    num_resamples: int,
    confidence_level: float,
    seed: int,
) -> pd.DataFrame:
    """ROC-AUC and PR-AUC of each of :data:`DETECTION_SCORES` for failure by the domain's rule
    (``failed``) and by shortfall against the expert (``failed_vs_expert``), and the detector's
    own rates at c * Omega (``detector_fired``), per domain, family and setting.

    Args:
        episodes: a table with the ``episodes`` columns.
        settings: each domain's :class:`DetectionSettings`.
        num_resamples, confidence_level, seed: the bootstrap's.
    """
    rows = []
    for key, frame in _groups(episodes):
        domain = settings[key["domain"]]
        rules = {domain.failure_rule: "failed"}
        rules.setdefault("expert_shortfall", "failed_vs_expert")
        scores = _scores(frame)
        for rule, column in rules.items():
            labels = frame[column].to_numpy(bool)

            def statistic(
                w: np.ndarray, labels: np.ndarray = labels, scores: dict = scores
            ) -> np.ndarray:
                out = []
                for name in DETECTION_SCORES:
                    out += [
                        roc_auc(scores[name], labels, w, ranks=rank(scores[name], w)),
                        average_precision(scores[name], labels, w),
                    ]
                return np.stack(out)

            result = cluster_bootstrap(
                statistic,
                frame["context_id"].to_numpy(),
                num_resamples=num_resamples,
                confidence_level=confidence_level,
                seed=derive_seed(seed, "detection", rule, *key.values()),
            )
            fired = frame["detector_fired"].to_numpy(bool)
            caught = fired & labels
            steps = frame["detector_step"].to_numpy()[caught]
            tpr = float(fired[labels].mean()) if labels.any() else np.nan
            fpr = float(fired[~labels].mean()) if (~labels).any() else np.nan
            for s, name in enumerate(DETECTION_SCORES):
                row = {
                    **key,
                    "failure_rule": rule,
                    "failure_fraction": float(domain.failure_fraction),
                    "score": name,
                    "failure_rate": float(labels.mean()),
                    "num_failures": int(labels.sum()),
                    **_with_ci("roc_auc", result, 2 * s),
                    **_with_ci("pr_auc", result, 2 * s + 1),
                }
                # The point estimates are scikit-learn's (the bootstrap's vectorised forms equal
                # them; tests/studies/test_statistics.py).
                row["roc_auc"] = _sklearn_or_nan(roc_auc_score, labels, scores[name])
                row["pr_auc"] = (
                    float(average_precision_score(labels, scores[name])) if labels.any() else np.nan
                )
                detector = name == "sigma_d"
                row.update(
                    {
                        "detector_c": float(domain.c) if detector else np.nan,
                        "detector_m": domain.m if detector else None,
                        "detector_t_start": domain.t_start if detector else None,
                        "omega_rule": domain.omega_rule if detector else None,
                        "tpr": tpr if detector else np.nan,
                        "fpr": fpr if detector else np.nan,
                        "balanced_accuracy": (tpr + 1 - fpr) / 2 if detector else np.nan,
                        "detection_step_median": float(np.median(steps))
                        if detector and steps.size
                        else np.nan,
                        "detection_step_mean": float(steps.mean())
                        if detector and steps.size
                        else np.nan,
                    }
                )
                rows.append({**row, **_counts(frame), "confidence_level": float(confidence_level)})
    table = pd.DataFrame(rows)
    for name in ("detector_m", "detector_t_start"):
        table[name] = table[name].astype("Int64")
    return table


def signals_table(
    episodes: pd.DataFrame, *, num_resamples: int, confidence_level: float, seed: int
) -> pd.DataFrame:
    """Each of :data:`SIGNALS` as a predictor: ROC-AUC for the domain's failure (``failed``),
    Spearman against r_d and against r_d minus the expert's, per domain, family and setting."""
    rows = []
    for key, frame in _groups(episodes):
        columns = {name: frame[name].to_numpy(float) for name in SIGNALS}
        columns["labels"] = frame["failed"].to_numpy(bool)
        columns["reward"] = frame["reward"].to_numpy(float)
        columns["regret_reward"] = (frame["reward"] - frame["expert_reward"]).to_numpy(float)

        def statistic(w: np.ndarray, c: Mapping[str, np.ndarray] = columns) -> np.ndarray:
            r = {name: rank(c[name], w) for name in (*SIGNALS, "reward", "regret_reward")}
            out = []
            for name in SIGNALS:
                out += [
                    roc_auc(c[name], c["labels"], w, ranks=r[name]),
                    pearson(r[name], r["reward"], w),
                    pearson(r[name], r["regret_reward"], w),
                ]
            return np.stack(out)

        result = cluster_bootstrap(
            statistic,
            frame["context_id"].to_numpy(),
            num_resamples=num_resamples,
            confidence_level=confidence_level,
            seed=derive_seed(seed, "signals", *key.values()),
        )
        aucs = result.estimate[0::3]
        best = np.nanmax(aucs) if np.isfinite(aucs).any() else np.nan
        for s, name in enumerate(SIGNALS):
            rows.append(
                {
                    **key,
                    "signal": name,
                    **_with_ci("roc_auc", result, 3 * s),
                    **_with_ci("spearman_reward", result, 3 * s + 1),
                    **_with_ci("spearman_regret_reward", result, 3 * s + 2),
                    "best_roc_auc": bool(np.isfinite(aucs[s]) and aucs[s] == best),
                    **_counts(frame),
                    "confidence_level": float(confidence_level),
                }
            )
    return pd.DataFrame(rows)
