"""The tables of the uncertainty-versus-reward study (``python -m studies schemas`` prints them)."""

from __future__ import annotations

from studies.schemas import LATE_IMPROVEMENT, Column, TableSchema

NAME = "uncertainty_reward"

_TRIAL_KEYS = (
    Column("domain", "str", "domain name"),
    Column("family", "str", "policy family (the config's name)"),
    Column("setting", "str", "training setting: single (one context) or set (several)"),
)
_SEED = Column("seed_index", "int", "seed number within the domain, family and setting")
_GROUP_KEYS = ("domain", "family", "setting")


def _ci(name: str, what: str, unit: str = "") -> tuple[Column, ...]:
    return (
        Column(name, "float", what, unit, nullable=True),
        Column(f"{name}_low", "float", f"lower end of the interval of {name}", unit, nullable=True),
        Column(
            f"{name}_high", "float", f"upper end of the interval of {name}", unit, nullable=True
        ),
    )


_COUNTS = (
    Column("num_seeds", "int", "seeds pooled"),
    Column("num_contexts", "int", "evaluation contexts (the bootstrap's clusters)"),
    Column("num_episodes", "int", "episodes pooled"),
)

EPISODES = TableSchema(
    NAME,
    "episodes",
    "One evaluation episode of a fitted policy, beside the context's expert on the same start.",
    (
        *_TRIAL_KEYS,
        _SEED,
        Column("context_id", "str", "evaluation context id"),
        Column("episode", "int", "episode number within the context (same start in every context)"),
        Column("context_label", "str", "the listed label of the context", nullable=True),
        Column("listed", "bool", "the context is one of the domain's listed contexts"),
        Column("in_continuum", "bool", "the context is on the dense continuum"),
        Column("context_value", "float", "the continuum parameter's value", "SI", nullable=True),
        Column("distance", "float", "distance from the nearest training context (the family's)"),
        Column("is_training_context", "bool", "the context is a training context"),
        Column("training_contexts", "str", "the training contexts' ids, ';'-separated"),
        Column("model", "str", "the policy class fitted (exact_gp may have become sparse_gp)"),
        Column("start_seed", "int", "the episode's reset seed"),
        Column("num_steps", "int", "steps executed", "steps"),
        Column("reward", "float", "r_d: the policy's summed reward", "reward"),
        Column("expert_reward", "float", "the context's expert's r_d on the same start", "reward"),
        Column(
            "optimal_reward",
            "float",
            "the optimum's r_d on the same start (sliding block: finite-horizon LQR)",
            "reward",
            nullable=True,
        ),
        Column("regret", "float", "expert_reward - reward", "reward"),
        Column(
            "reward_ratio",
            "float",
            "reward / |expert_reward| (1 at the expert for rewards, -1 for costs)",
            nullable=True,
        ),
        Column("success", "bool", "Furuta: balanced upright at the end", nullable=True),
        Column("expert_success", "bool", "Furuta: the expert balanced", nullable=True),
        Column("failed", "bool", "failure by the domain's rule (detection table: failure_rule)"),
        Column("failed_vs_expert", "bool", "reward short of the expert's by the failure fraction"),
        Column("sigma_sum_epistemic", "float", "sigma_d: sum of the epistemic sigma_t", "action"),
        Column("sigma_sum_total", "float", "sum of the total sigma_t", "action"),
        Column("sigma_mean_epistemic", "float", "mean epistemic sigma_t", "action"),
        Column("sigma_mean_total", "float", "mean total sigma_t", "action"),
        Column(
            "smoothed_mean_epistemic",
            "float",
            "mean of the detector's smoothed epistemic sigma_t",
            "action",
        ),
        Column(
            "smoothed_max_epistemic",
            "float",
            "max of the smoothed epistemic sigma_t from t_start on",
            "action",
        ),
        Column("smoothed_mean_total", "float", "mean of the smoothed total sigma_t", "action"),
        Column(
            "smoothed_max_total",
            "float",
            "max of the smoothed total sigma_t from t_start on",
            "action",
        ),
        Column(
            "omega",
            "float",
            "Omega: the training contexts' mean epistemic sigma_t, combined",
            "action",
        ),
        Column("threshold", "float", "c * Omega", "action"),
        Column(
            "detector_fired", "bool", "the detector's smoothed epistemic sigma_t reached c * Omega"
        ),
        Column("detector_step", "int", "0-based step of the first firing; -1 if never", "steps"),
        Column(
            "fit_time_s",
            "float",
            "time the fit took (as recorded when it was fitted)",
            "s",
            timing=True,
        ),
    ),
    keys=(*_GROUP_KEYS, "seed_index", "context_id", "episode"),
)

FITS = TableSchema(
    NAME,
    "fits",
    "One fitted policy per trial: its data, model and detector threshold.",
    (
        *_TRIAL_KEYS,
        _SEED,
        Column("model", "str", "the policy class fitted"),
        Column("training_contexts", "str", "the training contexts' ids, ';'-separated"),
        Column("num_windows", "int", "training windows"),
        Column("input_dim", "int", "window dimension"),
        Column("omega", "float", "the detector's Omega", "action"),
        Column("omega_rule", "str", "how Omega combines the training contexts: mean or max"),
        Column("fit_method", "str", "the fitting routine"),
        Column("fit_steps", "int", "optimiser steps taken"),
        Column("final_loss", "float", "the fit's last loss", nullable=True),
        LATE_IMPROVEMENT,
        Column("fit_time_s", "float", "time the fit took", "s", timing=True),
        Column("cache_hit", "bool", "the fit came from the cache", timing=True),
    ),
    keys=(*_GROUP_KEYS, "seed_index"),
)

LOSS_CURVES = TableSchema(
    NAME,
    "loss_curves",
    "A fit's training loss in at most 50 points: each the mean loss of a run of consecutive "
    "steps (inference.fit.loss_curve), the evidence that a step budget sufficed.",
    (
        *_TRIAL_KEYS,
        _SEED,
        Column("model", "str", "the policy class fitted"),
        Column("fit_method", "str", "the fitting routine (its loss's kind)"),
        Column("point", "int", "point number along the curve"),
        Column("step", "int", "the last optimiser step of the point's run of steps", "steps"),
        Column("loss", "float", "mean training loss over the point's steps (the routine's own)"),
    ),
    keys=(*_GROUP_KEYS, "seed_index", "point"),
)

CALIBRATION = TableSchema(
    NAME,
    "calibration",
    "Calibration of a policy's posterior predictive at states it visited in one context, against "
    "the context's expert's action there (scores averaged over states and action dimensions).",
    (
        *_TRIAL_KEYS,
        _SEED,
        Column("context_id", "str", "evaluation context id"),
        Column("distance", "float", "distance from the nearest training context"),
        Column("model", "str", "the policy class fitted"),
        Column("num_states", "int", "visited states scored"),
        Column(
            "nll", "float", "Gaussian negative log likelihood per state (summed over action dims)"
        ),
        Column(
            "crps", "float", "CRPS of the predictive draws (scoringrules.crps_ensemble)", "action"
        ),
        Column("coverage_50", "float", "share of expert actions in the central 50% interval"),
        Column("coverage_80", "float", "share in the central 80% interval"),
        Column("coverage_90", "float", "share in the central 90% interval"),
        Column("coverage_95", "float", "share in the central 95% interval"),
        Column("pit_mean", "float", "mean PIT value (0.5 if calibrated)"),
        Column("pit_ks", "float", "Kolmogorov-Smirnov distance of the PIT values from uniform"),
        Column("rmse", "float", "RMSE of the predictive mean against the expert", "action"),
        Column("sharpness", "float", "mean total predictive std", "action"),
        Column("mean_epistemic_std", "float", "mean epistemic std", "action"),
    ),
    keys=(*_GROUP_KEYS, "seed_index", "context_id"),
)

CALIBRATION_STATES = TableSchema(
    NAME,
    "calibration_states",
    "One scored state and action dimension: the expert's action, the predictive mean and std, "
    "the PIT value (for reliability diagrams and PIT histograms).",
    (
        *_TRIAL_KEYS,
        _SEED,
        Column("context_id", "str", "evaluation context id"),
        Column("state", "int", "state number within the context"),
        Column("action_index", "int", "action dimension"),
        Column("episode", "int", "the episode the state was visited in"),
        Column("step", "int", "its step", "steps"),
        Column("expert_action", "float", "the expert's action (the truth)", "action"),
        Column("mean", "float", "predictive mean", "action"),
        Column("std", "float", "total predictive std", "action"),
        Column("epistemic_std", "float", "epistemic std", "action"),
        Column("pit", "float", "PIT value of the expert's action under the draws"),
    ),
    keys=(*_GROUP_KEYS, "seed_index", "context_id", "state", "action_index"),
)

CORRELATION = TableSchema(
    NAME,
    "correlation",
    "sigma_d against a reward measure over all episodes of a domain, family and setting (seeds "
    "pooled), with cluster-bootstrap intervals resampling contexts (an aggregate). Targets: "
    "reward (r_d, the paper's Fig. 3b), regret_reward (r_d - the expert's r_d on the same start), "
    "reward_ratio (r_d / |the expert's r_d|), reward_given_expert (the partial correlation of "
    "sigma_d and r_d given the expert's r_d). Negative values: more uncertainty, less reward.",
    (
        *_TRIAL_KEYS,
        Column("target", "str", "reward, regret_reward, reward_ratio or reward_given_expert"),
        *_ci("pearson", "Pearson correlation (partial for reward_given_expert)"),
        *_ci("spearman", "Spearman correlation (partial on ranks for reward_given_expert)"),
        Column("spearman_seed_min", "float", "lowest per-seed Spearman", nullable=True),
        Column("spearman_seed_max", "float", "highest per-seed Spearman", nullable=True),
        *_COUNTS,
        Column("confidence_level", "float", "nominal coverage of the intervals"),
    ),
    keys=(*_GROUP_KEYS, "target"),
)

DETECTION = TableSchema(
    NAME,
    "detection",
    "A score as a detector of failed episodes (an aggregate; seeds pooled, intervals by the "
    "cluster bootstrap over contexts). Scores: sigma_d (the policy's), distance (of the context "
    "from training: a novelty baseline without a policy), expert_cost (minus the expert's r_d: "
    "how hard the context is for anyone). The threshold metrics are those of the detector at "
    "c * Omega (sigma_d rows only).",
    (
        *_TRIAL_KEYS,
        Column("failure_rule", "str", "failure definition (the domain's, or expert_shortfall)"),
        Column("failure_fraction", "float", "its shortfall fraction"),
        Column("score", "str", "sigma_d, distance or expert_cost"),
        Column("failure_rate", "float", "share of failed episodes"),
        Column("num_failures", "int", "failed episodes"),
        *_ci("roc_auc", "area under the ROC curve (0.5: chance)"),
        *_ci("pr_auc", "average precision (chance: failure_rate)"),
        Column("detector_c", "float", "detector c", nullable=True),
        Column("detector_m", "int", "detector m (steps)", nullable=True),
        Column("detector_t_start", "int", "detector t_start (steps)", nullable=True),
        Column("omega_rule", "str", "Omega rule", nullable=True),
        Column(
            "tpr", "float", "detector's true-positive rate (fired among failures)", nullable=True
        ),
        Column(
            "fpr", "float", "detector's false-positive rate (fired among successes)", nullable=True
        ),
        Column("balanced_accuracy", "float", "(TPR + 1 - FPR) / 2", nullable=True),
        Column(
            "detection_step_median",
            "float",
            "median step at which the detector fired on failures it caught",
            "steps",
            nullable=True,
        ),
        Column("detection_step_mean", "float", "mean of the same", "steps", nullable=True),
        *_COUNTS,
        Column("confidence_level", "float", "nominal coverage of the intervals"),
    ),
    keys=(*_GROUP_KEYS, "failure_rule", "score"),
)

SIGNALS = TableSchema(
    NAME,
    "signals",
    "Which uncertainty signal predicts failure best (an aggregate): epistemic or total std, summed "
    "or through the detector's smoothed sigma_t (its mean over the episode, or its max from "
    "t_start on), per family; failure by the domain's rule.",
    (
        *_TRIAL_KEYS,
        Column("signal", "str", "the episode's uncertainty summary"),
        *_ci("roc_auc", "ROC-AUC for the domain's failure"),
        *_ci("spearman_reward", "Spearman against r_d"),
        *_ci("spearman_regret_reward", "Spearman against r_d - the expert's r_d"),
        Column("best_roc_auc", "bool", "the highest ROC-AUC of the family's signals"),
        *_COUNTS,
        Column("confidence_level", "float", "nominal coverage of the intervals"),
    ),
    keys=(*_GROUP_KEYS, "signal"),
)

SCHEMAS = (
    EPISODES,
    FITS,
    LOSS_CURVES,
    CALIBRATION,
    CALIBRATION_STATES,
    CORRELATION,
    DETECTION,
    SIGNALS,
)
