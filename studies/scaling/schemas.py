"""The tables of the scaling study (``python -m studies schemas`` prints them)."""

from __future__ import annotations

from studies.schemas import Column, TableSchema

NAME = "scaling"

_TRIAL_KEYS = (
    Column("domain", "str", "domain name"),
    Column("window", "int", "window size k (states per window)", "steps"),
    Column("num_windows", "int", "n: training windows"),
    Column("family", "str", "policy family (the config's name)"),
    Column("seed_index", "int", "seed number within the domain, k, n and family"),
)
_KEYS = ("domain", "window", "num_windows", "family", "seed_index")


def _ci(name: str, what: str, unit: str = "") -> tuple[Column, ...]:
    return (
        Column(name, "float", what, unit, nullable=True),
        Column(f"{name}_low", "float", f"lower end of the interval of {name}", unit, nullable=True),
        Column(
            f"{name}_high", "float", f"upper end of the interval of {name}", unit, nullable=True
        ),
    )


ACCURACY = TableSchema(
    NAME,
    "accuracy",
    "A fitted policy scored in one evaluation context: on held-out expert episodes (window by "
    "window) and at the states it visited itself acting with its predictive mean (labelled by "
    "the context's expert afterwards), and its episode reward beside the expert's on the same "
    "starts.",
    (
        *_TRIAL_KEYS,
        Column("context_id", "str", "evaluation context id"),
        Column("context_label", "str", "the listed label of the context"),
        Column(
            "context_value",
            "float",
            "the section's context_parameter (mass, tip mass)",
            "SI",
            nullable=True,
        ),
        Column("is_training_context", "bool", "the demonstrations' context"),
        Column("model", "str", "the policy class fitted (exact_gp may have become sparse_gp)"),
        Column("input_dim", "int", "window dimension D"),
        Column("heldout_num_windows", "int", "held-out expert windows scored"),
        Column(
            "heldout_mse",
            "float",
            "mean squared error of the predictive mean against the expert's action",
            "action^2",
        ),
        Column("heldout_nll", "float", "Gaussian NLL per window (summed over action dims)"),
        Column("heldout_crps", "float", "CRPS of the predictive draws (mean over action dims)"),
        Column("visited_num_states", "int", "visited states scored"),
        Column(
            "visited_mse",
            "float",
            "squared error of the action applied against the expert's there (the paper's Fig. 2)",
            "action^2",
        ),
        Column(
            "visited_predictive_mse",
            "float",
            "squared error of the posterior-predictive mean at the same windows",
            "action^2",
        ),
        Column("visited_nll", "float", "Gaussian NLL per visited state"),
        Column("visited_crps", "float", "CRPS per visited state"),
        Column("num_episodes", "int", "episodes the policy and the expert ran"),
        Column("reward", "float", "mean r_d of the policy", "reward"),
        Column("expert_reward", "float", "mean r_d of the context's expert, same starts", "reward"),
        Column(
            "reward_ratio",
            "float",
            "mean of r_d / |expert r_d| (1 at the expert for rewards, -1 for costs)",
            nullable=True,
        ),
        Column(
            "relative_regret",
            "float",
            "mean of (expert r_d - r_d) / |expert r_d| (0 at the expert, > 0 worse)",
            nullable=True,
        ),
    ),
    keys=(*_KEYS, "context_id"),
)

COST = TableSchema(
    NAME,
    "cost",
    "What a trial's chosen fit and its controller cost (timings on the machine that ran them; "
    "the manifest names it).",
    (
        *_TRIAL_KEYS,
        Column("model", "str", "the policy class fitted"),
        Column("input_dim", "int", "window dimension D"),
        Column("action_dim", "int", "action dimension A"),
        Column("selected_candidate", "int", "the tuning candidate chosen (tuning table)"),
        Column("selected_setting", "str", "its setting"),
        Column("fit_method", "str", "the fitting routine"),
        Column("fit_steps", "int", "optimiser steps taken"),
        Column("fit_time_s", "float", "wall time of the chosen fit", "s", timing=True),
        Column("tuning_time_s", "float", "wall time of every candidate's fit", "s", timing=True),
        Column(
            "peak_memory_mb",
            "float",
            "growth of the resident set during the fit (see memory_method)",
            "MiB",
            timing=True,
        ),
        Column(
            "memory_method",
            "str",
            "vmhwm_reset (peak RSS, the kernel's high-water mark reset before the fit) or "
            "ru_maxrss_delta (growth of the process's lifetime peak; a lower bound)",
        ),
        Column("num_samples", "int", "posterior draws S frozen in the controller"),
        Column(
            "latency_single_ms",
            "float",
            "median controller step, one observation, S draws",
            "ms",
            timing=True,
        ),
        Column(
            "latency_batch_ms",
            "float",
            "median controller step, latency_batch_size observations, S draws",
            "ms",
            timing=True,
        ),
        Column("latency_batch_size", "int", "rows of the batched step"),
        Column("solver", "str", "the GP solver pinned (cholesky or cg; none for networks)"),
        Column(
            "solver_used",
            "str",
            "the routine GPyTorch ran while fitting, as recorded (cholesky, cg, none)",
        ),
        Column("num_inducing", "int", "the sparse GP's inducing points", nullable=True),
        Column("cache_hit", "bool", "the fit came from the cache", timing=True),
        Column("torch_threads", "int", "torch's intra-op threads while timing"),
    ),
    keys=_KEYS,
)

TUNING = TableSchema(
    NAME,
    "tuning",
    "One tuning candidate of a trial: every family tries the same number of settings, fitted on "
    "the training windows and compared on validation expert episodes of the training context "
    "(never the test episodes).",
    (
        *_TRIAL_KEYS,
        Column("candidate", "int", "candidate number"),
        Column("setting", "str", "what the candidate changes (kernel, learning-rate factor)"),
        Column("model", "str", "the policy class fitted"),
        Column("fit_failed", "bool", "the fit's loss stopped being finite"),
        Column("validation_mse", "float", "validation MSE of the predictive mean", nullable=True),
        Column("validation_nll", "float", "validation Gaussian NLL per window", nullable=True),
        Column("fit_steps", "int", "optimiser steps the fit took (-1: the fit failed)"),
        Column(
            "late_improvement",
            "float",
            "the training loss's fall over the fit's last fifth of steps, as a share of its fall "
            "from the first fifth to the last (near 0: converged; missing: no fall, or no fit)",
            nullable=True,
        ),
        Column("fit_time_s", "float", "wall time of the fit", "s", nullable=True, timing=True),
        Column("selected", "bool", "the candidate the trial kept"),
        Column("selection_metric", "str", "what chose it: mse or nll"),
    ),
    keys=(*_KEYS, "candidate"),
)

LOSS_CURVES = TableSchema(
    NAME,
    "loss_curves",
    "A tuning candidate's training loss in at most 50 points: each the mean loss of a run of "
    "consecutive steps (inference.fit.loss_curve), the evidence that a step budget sufficed.",
    (
        *_TRIAL_KEYS,
        Column("candidate", "int", "candidate number"),
        Column("model", "str", "the policy class fitted"),
        Column("point", "int", "point number along the curve"),
        Column("step", "int", "the last optimiser step of the point's run of steps", "steps"),
        Column("loss", "float", "mean training loss over the point's steps (the routine's own)"),
    ),
    keys=(*_KEYS, "candidate", "point"),
)

SLOPES = TableSchema(
    NAME,
    "slopes",
    "How a family's cost grows (an aggregate): the least-squares slope of log(cost) against "
    "log(n) or log(input dimension), within levels of the other variable (fixed effects), with a "
    "bootstrap interval resampling seeds. Only the family's own model's trials count (the "
    "exact GP's sparse fallback is left out of the exact GP's slope).",
    (
        Column("domain", "str", "domain name"),
        Column("family", "str", "policy family"),
        Column("measure", "str", "fit_time_s, latency_single_ms or latency_batch_ms"),
        Column("variable", "str", "num_windows or input_dim"),
        *_ci("slope", "d log(measure) / d log(variable)"),
        Column("num_levels", "int", "distinct values of the variable"),
        Column("num_trials", "int", "trials in the fit"),
        Column("num_seeds", "int", "seeds (the bootstrap's clusters)"),
        Column("confidence_level", "float", "nominal coverage of the interval"),
    ),
    keys=("domain", "family", "measure", "variable"),
)

GP_VS_BNN = TableSchema(
    NAME,
    "gp_vs_bnn",
    "The paper's Fig. 2 claim (an aggregate): the GP's and the BNN's log10 predictive MSE, "
    "averaged over evaluation contexts, and the GP minus the BNN (> 0: the GP is worse), with "
    "bootstrap intervals resampling seeds (the two are paired by seed). Rows with window 0 hold "
    "the change of that difference from the smallest to the largest k (> 0: the GP falls "
    "behind as k grows, the paper's claim).",
    (
        Column("domain", "str", "domain name"),
        Column("num_windows", "int", "n: training windows"),
        Column("evaluation", "str", "visited (the paper's) or heldout"),
        Column("window", "int", "k; 0 for the change from the smallest to the largest k"),
        Column("input_dim", "int", "window dimension D (0 for the change)"),
        Column("gp_family", "str", "the GP family"),
        Column("gp_model", "str", "what it fitted (sparse_gp above exact_gp_max_points)"),
        Column("bnn_family", "str", "the BNN family"),
        *_ci("gp_log10_mse", "GP: mean over contexts of log10 MSE (window 0: its change)"),
        *_ci("bnn_log10_mse", "BNN: the same"),
        *_ci("difference", "GP minus BNN (window 0: its change from smallest to largest k)"),
        Column("num_seeds", "int", "seeds paired (the bootstrap's clusters)"),
        Column("num_contexts", "int", "evaluation contexts averaged"),
        Column("confidence_level", "float", "nominal coverage of the intervals"),
    ),
    keys=("domain", "num_windows", "evaluation", "window"),
)

SCHEMAS = (ACCURACY, COST, TUNING, LOSS_CURVES, SLOPES, GP_VS_BNN)
