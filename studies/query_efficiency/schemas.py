"""The tables of the query-efficiency study (``python -m studies schemas`` prints them)."""

from __future__ import annotations

from studies.schemas import LATE_IMPROVEMENT, Column, TableSchema

NAME = "query_efficiency"

_KEYS = (
    Column("domain", "str", "domain name"),
    Column(
        "protocol",
        "str",
        "paper (restart after a request, BBB) or thakur2019-code (one probe "
        "per context, Omega = max, the original's ensemble)",
    ),
    Column(
        "gate",
        "str",
        "detector, conformal, quantile, naive, oracle, random_actions or random_requests",
    ),
    Column(
        "setting",
        "str",
        "the gate's setting (c=3,m=5; alpha=0.1; rate=0.05; '-' for none; "
        "random requests: the matched run's gate:setting:schedule=j)",
    ),
    Column(
        "ordering",
        "str",
        "poc (the proof-of-concept sequence) or random-j (this seed's j-th random ordering)",
    ),
    Column(
        "seed_index",
        "int",
        "seed number (the ordering, demonstrations, fit seeds and "
        "evaluation starts, shared by every gate)",
    ),
)
_KEY_NAMES = tuple(c.name for c in _KEYS)


def _ci(name: str, what: str, unit: str = "") -> tuple[Column, ...]:
    return (
        Column(name, "float", what, unit, nullable=True),
        Column(f"{name}_low", "float", f"lower end of the interval of {name}", unit, nullable=True),
        Column(
            f"{name}_high", "float", f"upper end of the interval of {name}", unit, nullable=True
        ),
    )


RUNS = TableSchema(
    NAME,
    "runs",
    "One learner run: a gate with its setting on one sequence and seed.",
    (
        *_KEYS,
        Column("sequence", "str", "the contexts met, by label, ';'-separated"),
        Column("num_positions", "int", "length of the sequence (naive's number of requests)"),
        Column("c", "float", "detector threshold scale", nullable=True),
        Column("m", "int", "moving-average window of the probes (-1: no probe)", "steps"),
        Column("t_start", "int", "first probe step with a decision (-1: no probe)", "steps"),
        Column("omega_rule", "str", "detector Omega rule (empty for other gates)"),
        Column("alpha", "float", "conformal gate's false-alarm rate", nullable=True),
        Column("target_rate", "float", "quantile gate's target rate", nullable=True),
        Column("matched_setting", "str", "random requests: the active run matched (gate:setting)"),
        Column("schedule_seed", "int", "random requests: schedule number (-1 otherwise)"),
        Column("num_requests", "int", "demonstration requests made"),
        Column("requested_positions", "str", "sequence positions of the requests, ';'-separated"),
        Column("num_contexts_trained", "int", "distinct contexts trained on"),
        Column("labels_used", "int", "expert-labelled windows requested", "windows"),
        Column(
            "naive_labels", "int", "windows the naive learner requests on this sequence", "windows"
        ),
        Column("labels_fraction_of_naive", "float", "labels_used / naive_labels"),
        Column(
            "reward_after_1",
            "float",
            "summed mean reward over the evaluation contexts after the first request",
            "reward",
            nullable=True,
        ),
        Column(
            "reward_after_2",
            "float",
            "the same after two requests (Fig. 4; missing with fewer)",
            "reward",
            nullable=True,
        ),
        Column("reward_final", "float", "the same at the end of the sequence (Fig. 5)", "reward"),
        Column(
            "reward_auc",
            "float",
            "mean of the summed reward after k = 1..num_positions "
            "requests (the policy after its last request stands for k beyond it)",
            "reward",
        ),
        Column(
            "score_after_2",
            "float",
            "expert-normalised score after two requests: mean over "
            "contexts of (r - r_random) / (r_expert - r_random) clipped to [0, 1]",
            nullable=True,
        ),
        Column("score_final", "float", "expert-normalised score at the end"),
        Column("score_auc", "float", "mean expert-normalised score over k = 1..num_positions"),
        Column(
            "expert_reward", "float", "the experts' summed mean reward on the same starts", "reward"
        ),
        Column("random_reward", "float", "uniform random actions' summed mean reward", "reward"),
        Column(
            "num_contexts_at_expert",
            "int",
            "evaluation contexts at the expert's level at the end (not below the needed bar)",
        ),
        Column(
            "num_capped_contexts",
            "int",
            "contexts that hit the cap on requests with the policy still below the expert's level",
        ),
        Column("capped_contexts", "str", "their labels, ';'-separated"),
        Column("final_omega", "float", "Omega after the last fit", nullable=True),
        Column(
            "final_threshold",
            "float",
            "a probing gate's threshold after the last fit "
            "(inf: a conformal gate that never fires)",
            nullable=True,
        ),
        Column(
            "false_alarm_rate",
            "float",
            "fraction of fresh trained-context episodes the final threshold flags (probing gates)",
            nullable=True,
        ),
        Column("num_false_alarm_episodes", "int", "those episodes"),
        Column(
            "fit_time_s",
            "float",
            "fitting time (cache loads count as their load time)",
            "s",
            timing=True,
        ),
        Column("wall_time_s", "float", "the trial's wall time", "s", timing=True),
    ),
    keys=_KEY_NAMES,
)

REWARDS = TableSchema(
    NAME,
    "rewards",
    "A run's policy right after its k-th request, on every evaluation context.",
    (
        *_KEYS,
        Column("num_requests", "int", "k"),
        Column("position", "int", "sequence position of the k-th request"),
        Column("context_id", "str", "context of the k-th request"),
        Column(
            "summed_reward", "float", "summed mean reward over the evaluation contexts", "reward"
        ),
        Column("score", "float", "expert-normalised score (see runs.score_final)"),
    ),
    keys=(*_KEY_NAMES, "num_requests"),
)

REQUESTS = TableSchema(
    NAME,
    "requests",
    "One demonstration request (the ledger) with whether it was needed and what it gained.",
    (
        *_KEYS,
        Column("request_index", "int", "0-based request number in the run"),
        Column("position", "int", "sequence position"),
        Column("context_id", "str", "context id"),
        Column("context_label", "str", "context label", nullable=True),
        Column("reason", "str", "first, detector, naive, random or oracle"),
        Column("step", "int", "probe step at which the gate fired (-1: no probe)", "steps"),
        Column("smoothed_uncertainty", "float", "smoothed sigma_t there", "action", nullable=True),
        Column("threshold", "float", "the threshold it crossed", "action", nullable=True),
        Column("omega", "float", "Omega in force"),
        Column(
            "needed",
            "bool",
            "the policy in force was below the needed bar on this context "
            "(the oracle's rule, from the evaluation; the first request always)",
        ),
        Column(
            "summed_reward_before",
            "float",
            "summed reward before the request (random actions for the first)",
            "reward",
        ),
        Column("summed_reward_after", "float", "summed reward after it", "reward"),
        Column("reward_gained", "float", "after - before", "reward"),
        Column(
            "context_reward_before",
            "float",
            "mean reward on the requested context before",
            "reward",
        ),
        Column("context_reward_after", "float", "the same after", "reward"),
        Column("context_expert_reward", "float", "the expert's there", "reward"),
        Column("num_windows_added", "int", "labelled windows added", "windows"),
        Column("num_windows", "int", "the fit's training windows (all requests so far)", "windows"),
        Column("model", "str", "the family fitted: bbb (paper protocol) or thakur2019"),
        Column("fit_method", "str", "the fitting routine (its loss's kind)"),
        Column("fit_steps", "int", "optimiser steps the fit took", "steps"),
        LATE_IMPROVEMENT,
        Column("fit_time_s", "float", "fit time", "s", timing=True),
        Column(
            "cache_hit",
            "bool",
            "the fit came from the cache (another gate's run fitted the same data and seed)",
            timing=True,
        ),
    ),
    keys=(*_KEY_NAMES, "request_index"),
)

LOSS_CURVES = TableSchema(
    NAME,
    "loss_curves",
    "The training loss of each request's fit in at most 50 points: each the mean loss of a run "
    "of consecutive steps (inference.fit.loss_curve), the evidence that the step budget "
    "sufficed at every data size a run reaches.",
    (
        *_KEYS,
        Column("request_index", "int", "0-based request number in the run"),
        Column("model", "str", "the family fitted"),
        Column("fit_method", "str", "the fitting routine (its loss's kind)"),
        Column("num_windows", "int", "the fit's training windows", "windows"),
        Column("point", "int", "point number along the curve"),
        Column("step", "int", "the last optimiser step of the point's run of steps", "steps"),
        Column("loss", "float", "mean training loss over the point's steps (the routine's own)"),
    ),
    keys=(*_KEY_NAMES, "request_index", "point"),
)

VISITS = TableSchema(
    NAME,
    "visits",
    "One visit of a sequence position: what the gate saw and decided.",
    (
        *_KEYS,
        Column("visit_index", "int", "0-based visit number in the run"),
        Column("position", "int", "sequence position"),
        Column("attempt", "int", "0 for the first visit; >0 for restarts after a request"),
        Column("context_id", "str", "context id"),
        Column("context_label", "str", "context label", nullable=True),
        Column("visit_gate", "str", "the gate that decided (first: the unconditional first)"),
        Column("trained_before", "bool", "the context was already trained when visited"),
        Column("probed", "bool", "a probe episode ran"),
        Column("requested", "bool", "a request followed"),
        Column("fired", "bool", "the probe's gate fired"),
        Column("fire_step", "int", "0-based step at which it fired (-1: did not)", "steps"),
        Column("num_steps", "int", "probe steps executed", "steps"),
        Column(
            "smoothed_at_fire", "float", "smoothed sigma_t at the firing", "action", nullable=True
        ),
        Column("threshold", "float", "threshold in force", "action", nullable=True),
        Column("omega", "float", "Omega in force"),
        Column("num_requests_before", "int", "requests before the visit"),
        Column("needed", "bool", "the policy in force was below the needed bar here"),
    ),
    keys=(*_KEY_NAMES, "visit_index"),
)

TRACES = TableSchema(
    NAME,
    "traces",
    "One step of a probe on a proof-of-concept sequence: sigma_t, smoothed, the threshold.",
    (
        *_KEYS,
        Column("visit_index", "int", "the visit"),
        Column("step", "int", "0-based step", "steps"),
        Column("position", "int", "sequence position"),
        Column("attempt", "int", "visit attempt"),
        Column("context_id", "str", "context id"),
        Column("sigma", "float", "sigma_t", "action"),
        Column("smoothed", "float", "the probe's smoothed sigma_t", "action"),
        Column("threshold", "float", "threshold in force", "action", nullable=True),
        Column("fired_here", "bool", "the gate fired at this step"),
    ),
    keys=(*_KEY_NAMES, "visit_index", "step"),
)

REPLAY = TableSchema(
    NAME,
    "replay",
    "REPLAY, not live runs: one detector setting of the dense grid replayed offline on a detector "
    "run's recorded probes (exact up to the first divergent decision, approximate after).",
    (
        *_KEYS,
        Column("replay_c", "float", "replayed c"),
        Column("replay_m", "int", "replayed m", "steps"),
        Column("replay_t_start", "int", "replayed t_start", "steps"),
        Column("replay_omega_rule", "str", "replayed Omega rule"),
        Column("is_replay", "bool", "always true: these rows are offline replays"),
        Column("is_own_setting", "bool", "the grid point is the run's own setting"),
        Column("num_probes", "int", "probes recorded in the run"),
        Column("num_probes_exact", "int", "probes whose replayed decision is exact"),
        Column("exact", "bool", "no divergence: the replay is what a live run would do"),
        Column(
            "censored",
            "bool",
            "the divergence is a recorded probe that stopped before the replayed setting decided",
        ),
        Column("divergence_position", "int", "sequence position of the first divergence (-1)"),
        Column("replay_num_requests", "int", "requests (exact while exact, approximate after)"),
        Column("replay_requested_positions", "str", "their positions, ';'-separated"),
    ),
    keys=(*_KEY_NAMES, "replay_c", "replay_m", "replay_t_start", "replay_omega_rule"),
)

_GROUP = (
    Column("domain", "str", "domain"),
    Column("protocol", "str", "protocol"),
    Column("gate", "str", "gate"),
    Column("setting", "str", "gate setting"),
    Column("ordering_kind", "str", "poc or random"),
)
_GROUP_NAMES = tuple(c.name for c in _GROUP)

PAIRED = TableSchema(
    NAME,
    "paired",
    "A gate against naive: differences paired by seed and ordering, with a t interval (valid "
    "at 5 pairs for normal differences) and the exact sign-flip test.",
    (
        *_GROUP,
        Column(
            "metric",
            "str",
            "runs column compared (reward_after_2, reward_final, reward_auc, "
            "score_final, score_auc, labels_fraction_of_naive, num_requests)",
        ),
        Column("num_pairs", "int", "paired (ordering, seed) runs"),
        Column("gate_mean", "float", "the gate's mean", nullable=True),
        Column("naive_mean", "float", "naive's mean", nullable=True),
        *_ci("difference", "mean of gate - naive (t interval over pairs)"),
        Column("num_gate_better", "int", "pairs where the gate's value is larger"),
        Column(
            "sign_flip_p",
            "float",
            "two-sided exact sign-flip permutation p-value of the mean difference",
            nullable=True,
        ),
        Column("interval_method", "str", "how the interval was computed"),
    ),
    keys=(*_GROUP_NAMES, "metric"),
)

DETECTION = TableSchema(
    NAME,
    "detection",
    "A gate's requests against 'needed': precision, recall, false alarms, detection time.",
    (
        *_GROUP,
        Column("num_runs", "int", "runs pooled"),
        Column("num_requests", "int", "gate decisions that requested (the first excluded)"),
        Column("num_needed", "int", "visits that needed a request (the first excluded)"),
        *_ci("precision", "requests that were needed (Clopper-Pearson, pooled)"),
        *_ci("recall", "needed visits that got a request (Clopper-Pearson, pooled)"),
        *_ci(
            "false_alarm_rate",
            "fresh trained-context episodes flagged by the final threshold: "
            "mean over runs, t interval over runs clipped to [0, 1]",
        ),
        Column("false_alarm_pooled", "float", "the same pooled over episodes", nullable=True),
        Column("alpha", "float", "the conformal gate's alpha", nullable=True),
        *_ci(
            "restart_fire_rate",
            "probes of already-trained contexts that fired (Clopper-Pearson, pooled)",
        ),
        Column(
            "detection_step",
            "float",
            "mean probe step of the firings that requested",
            "steps",
            nullable=True,
        ),
        Column("detection_fraction", "float", "that step over the probe's horizon", nullable=True),
    ),
    keys=_GROUP_NAMES,
)

PROOF_OF_CONCEPT = TableSchema(
    NAME,
    "proof_of_concept",
    "The proof-of-concept outcome per gate: first and third requested first, and more summed "
    "reward than naive after two requests, counted over seeds.",
    (
        Column("domain", "str", "domain"),
        Column("protocol", "str", "protocol"),
        Column("gate", "str", "gate"),
        Column("setting", "str", "gate setting"),
        Column("num_seeds", "int", "seeds"),
        Column("num_first_and_third", "int", "seeds whose first two requests were positions 0, 2"),
        Column("num_beats_naive", "int", "seeds with reward_after_2 above naive's"),
        Column("num_both", "int", "seeds with both"),
        *_ci("fraction_both", "num_both / num_seeds (Clopper-Pearson)"),
    ),
    keys=("domain", "protocol", "gate", "setting"),
)

SCHEMAS = (
    RUNS,
    REWARDS,
    REQUESTS,
    LOSS_CURVES,
    VISITS,
    TRACES,
    REPLAY,
    PAIRED,
    DETECTION,
    PROOF_OF_CONCEPT,
)
