"""One trial of the study: one learner (a gate with its setting) on one sequence and seed.

Seeds. A learner's seed derives from the run seed, the domain, the ordering and the seed index
alone, so every gate and protocol of a seed meets the same sequence, gets the same
demonstrations of a context and the same fit seeds, and is evaluated on the same starts: the
comparisons between gates are paired. The fits are served from the content cache, so two
learners whose data and fit seed agree (every learner's first fit; naive and active after the
same requests; a random schedule that picked the active run's positions) fit once.

"Needed". After every request the learner evaluates its policy on every evaluation context
(seeded episodes); the context's expert runs the same starts. A visit *needed* a request when
the policy in force there fell below the oracle's bar on that context (mean reward below the
expert's minus ``1 - needed_fraction`` of its size): the same rule as :class:`lfd.gates.
OracleGate`, read from the evaluations rather than from extra episodes.

Normalised reward. The paper's metric sums raw rewards over contexts, which the contexts with
the largest rewards or costs dominate. The normalised *score* of a context is
``(r - r_random) / (r_expert - r_random)`` clipped to ``[0, 1]`` (0: no better than uniform
random actions, 1: the expert's level), averaged over the evaluation contexts.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from lfd.seeds import derive_seed
from studies.query_efficiency.config import DomainSettings, QueryEfficiencyConfig
from studies.study import TrialContext, TrialOutput

__all__ = [
    "PROBING_GATES",
    "learner_keys",
    "make_domain",
    "random_request_keys",
    "run_learner_trial",
    "run_random_requests_trial",
    "sequence_of",
]

PROBING_GATES = ("detector", "conformal", "quantile")
"""Gates whose runs get matched random-request baselines, false-alarm and trace rows."""

NO_SETTING = "-"


def _format(value: float) -> str:
    return f"{value:g}"


def gate_settings(section: DomainSettings, gate: str, ordering: str) -> list[str]:
    """The setting strings of a gate on an ordering kind (``c=3,m=5``, ``alpha=0.1``, ...)."""
    if gate == "detector":
        pairs = (
            [(section.poc_c, section.poc_m)]
            if ordering == "poc"
            else list(zip(section.grid_c, section.grid_m, strict=True))
        )
        return [f"c={_format(c)},m={m}" for c, m in pairs]
    if gate == "conformal":
        return [f"alpha={_format(a)}" for a in section.alphas]
    if gate == "quantile":
        return [f"rate={_format(r)}" for r in section.quantile_rates]
    return [NO_SETTING]


def parse_setting(setting: str) -> dict[str, float]:
    """``"c=3,m=5"`` as ``{"c": 3.0, "m": 5.0}`` (``"-"``: empty)."""
    if setting == NO_SETTING:
        return {}
    return {k: float(v) for k, v in (part.split("=") for part in setting.split(","))}


def orderings_of(section: DomainSettings) -> list[str]:
    return ["poc"] + [f"random-{j}" for j in range(section.num_orderings)]


def learner_keys(config: QueryEfficiencyConfig, upstream: Any) -> list[dict]:
    """Domain x protocol x gate x setting x ordering x seed (random requests: the next stage)."""
    keys = []
    for domain in config.domains:
        section = config.section(domain)
        for protocol in config.protocols:
            for gate in config.gates:
                if gate == "random_requests":
                    continue
                for ordering in orderings_of(section):
                    if ordering != "poc" and not (
                        gate in (config.ordering_gates or config.gates)
                        and protocol in (config.ordering_protocols or config.protocols)
                    ):
                        continue
                    for setting in gate_settings(section, gate, ordering):
                        for index in range(config.num_seeds):
                            keys.append(
                                {
                                    "domain": domain,
                                    "protocol": protocol,
                                    "gate": gate,
                                    "setting": setting,
                                    "ordering": ordering,
                                    "seed_index": index,
                                }
                            )
    return keys


def random_request_keys(config: QueryEfficiencyConfig, upstream: Any) -> list[dict]:
    """One or several random schedules per active run, with that run's budget."""
    if "random_requests" not in config.gates:
        return []
    runs = upstream["runs"]
    active = runs[runs["gate"].isin(PROBING_GATES)]
    keys = []
    for row in active.itertuples(index=False):
        if config.random_request_gates and row.gate not in config.random_request_gates:
            continue
        short = row.num_positions <= 3
        count = config.random_schedules_short if short else config.random_schedules_long
        for j in range(count):
            keys.append(
                {
                    "domain": row.domain,
                    "protocol": row.protocol,
                    "gate": "random_requests",
                    "setting": f"{row.gate}:{row.setting}:schedule={j}",
                    "ordering": row.ordering,
                    "seed_index": int(row.seed_index),
                }
            )
    return keys


# -- the learner's pieces --------------------------------------------------------------------------


def make_domain(name: str, section: DomainSettings) -> Any:
    import envs  # noqa: F401  (registers the domains)
    from envs.domains import get_domain

    return get_domain(name, horizon=section.horizon) if section.horizon else get_domain(name)


def learner_seed(config: QueryEfficiencyConfig, domain: str, ordering: str, index: int) -> int:
    return derive_seed(config.seed, "learner", domain, ordering, index)


def sequence_of(
    config: QueryEfficiencyConfig, domain: Any, section: DomainSettings, ordering: str, index: int
) -> list[Any]:
    """The contexts met: the proof-of-concept sequence, or this seed's permutation."""
    family = domain.family
    if ordering == "poc":
        labels = list(section.poc_sequence)
    else:
        j = int(ordering.removeprefix("random-"))
        rng = np.random.default_rng(derive_seed(config.seed, "ordering", domain.name, j, index))
        labels = [
            section.ordering_contexts[i] for i in rng.permutation(len(section.ordering_contexts))
        ]
    return [family.resolve(label) for label in labels]


def eval_contexts_of(domain: Any, section: DomainSettings) -> list[Any]:
    family = domain.family
    if section.eval_labels:
        return [family.resolve(label) for label in section.eval_labels]
    return list(family.contexts())


def learner_config(section: DomainSettings) -> Any:
    from envs.windows import WindowConfig
    from lfd.config import ActiveLearnerConfig

    return ActiveLearnerConfig(
        window=WindowConfig(size=section.window),
        num_demos_per_request=section.num_demos_per_request,
        demo_initial_states=section.demo_initial_states or None,
        demo_action_noise=section.demo_action_noise,
        num_eval_episodes=section.num_eval_episodes,
        omega_num_episodes=section.omega_num_episodes,
        num_samples=section.num_samples,
        horizon=section.horizon or None,
    )


def policy_factory(section: DomainSettings, protocol: str) -> tuple[Any, Any]:
    """``(make_policy, fit_config)``: BBB for the paper protocol, the original's ensemble for
    its own."""
    from models import BBBConfig, BBBPolicy, Thakur2019Config, Thakur2019Policy
    from studies.uncertainty_reward.trial import svi_budget, thakur2019_budget

    if protocol == "thakur2019-code":

        def make_thakur(input_dim: int, action_dim: int) -> Any:
            return Thakur2019Policy(
                input_dim=input_dim, action_dim=action_dim, config=Thakur2019Config()
            )

        return make_thakur, thakur2019_budget(section)
    bbb = BBBConfig(hidden_sizes=tuple(section.hidden_sizes), init_scale=1e-3, noise_scale=0.01)

    def make_bbb(input_dim: int, action_dim: int) -> Any:
        return BBBPolicy(input_dim=input_dim, action_dim=action_dim, config=bbb)

    return make_bbb, svi_budget(section)


class RecordingFit:
    """A :data:`lfd.learner.FitPolicy` that fits through the content cache (the fit the
    uncertainty_reward study makes: a fit of the same policy class, settings, data and seed is
    served from the cache, reloaded so that it predicts bit-identically) and keeps each fit's
    record in call order, one per request: its steps, loss curve and late improvement."""

    def __init__(self, cache: Any) -> None:
        self.cache = cache
        self.records: list[dict[str, Any]] = []

    def __call__(
        self, policy: Any, inputs: np.ndarray, targets: np.ndarray, *, config: Any, seed: int
    ) -> Any:
        from studies.uncertainty_reward.trial import fit_policy

        fitted, record = fit_policy(policy, config, inputs, targets, seed=seed, cache=self.cache)
        name = type(policy).__name__
        self.records.append({**record, "model": _MODELS.get(name, name)})
        return fitted


_MODELS = {"BBBPolicy": "bbb", "Thakur2019Policy": "thakur2019"}
"""The family of each policy class the protocols fit."""


def fit_columns(records: Sequence[dict[str, Any]], num_requests: int) -> pd.DataFrame:
    """The requests table's fit columns, one row per request, from :class:`RecordingFit`'s
    records (a record missing a field, as a cache entry of an earlier version: its default)."""
    if len(records) != num_requests:
        raise RuntimeError(
            f"query_efficiency: {len(records)} fits recorded for {num_requests} requests"
        )
    return pd.DataFrame(
        {
            "model": [r["model"] for r in records],
            "fit_method": [str(r.get("method", "")) for r in records],
            "fit_steps": np.asarray([r.get("num_steps", 0) for r in records], dtype=np.int64),
            "late_improvement": [
                np.nan if r.get("late_improvement") is None else float(r["late_improvement"])
                for r in records
            ],
            "cache_hit": [bool(r["cache_hit"]) for r in records],
        }
    )


def loss_curve_rows(records: Sequence[dict[str, Any]], num_windows: Sequence[int]) -> pd.DataFrame:
    """The ``loss_curves`` rows of a run's fits (without the key columns)."""
    frames = [
        pd.DataFrame(
            {
                "request_index": np.int64(k),
                "model": r["model"],
                "fit_method": str(r.get("method", "")),
                "num_windows": np.int64(n),
                "point": np.arange(len(r.get("loss_curve", ())), dtype=np.int64),
                "step": np.asarray(r.get("loss_curve_steps", ()), dtype=np.int64),
                "loss": np.asarray(r.get("loss_curve", ()), dtype=float),
            }
        )
        for k, (r, n) in enumerate(zip(records, num_windows, strict=True))
    ]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def make_gate(gate: str, setting: str, section: DomainSettings, protocol: str, ordering: str):
    from lfd.detector import DetectorConfig
    from lfd.gates import (
        AlwaysGate,
        ConformalGate,
        DetectorGate,
        OracleGate,
        QuantileGate,
    )

    values = parse_setting(setting)
    m = section.poc_m if ordering == "poc" else int(section.grid_m[0])
    common = {
        "t_start": section.t_start,
        "protocol": protocol,
        "max_requests_per_context": section.max_requests_per_context,
    }
    if gate == "detector":
        rule = "max" if protocol == "thakur2019-code" else "mean"
        detector = DetectorConfig(
            c=values["c"], m=int(values["m"]), t_start=section.t_start, omega_rule=rule
        )
        return DetectorGate(
            detector=detector,
            protocol=protocol,
            max_requests_per_context=section.max_requests_per_context,
        )
    if gate == "conformal":
        return ConformalGate(
            alpha=values["alpha"],
            num_calibration_episodes=section.num_calibration_episodes,
            m=m,
            **common,
        )
    if gate == "quantile":
        return QuantileGate(target_rate=values["rate"], m=m, **common)
    if gate == "naive":
        return AlwaysGate()
    if gate == "oracle":
        return OracleGate(fraction=section.needed_fraction, num_episodes=section.num_eval_episodes)
    raise ValueError(f"unknown gate {gate!r}")


def reference_rewards(
    domain: Any, section: DomainSettings, contexts: Sequence[Any], *, seed: int, cache: Any
) -> dict[str, np.ndarray]:
    """Per evaluation context: the expert's and uniform random actions' mean reward on the
    learner's evaluation starts."""
    from envs.rollouts import ExpertPolicy, rollout
    from envs.windows import WindowConfig
    from lfd.evaluation import evaluate_random_actions, mean_reward_by_context

    def compute() -> dict[str, np.ndarray]:
        horizon = section.horizon or None
        experts = ExpertPolicy({c: domain.make_expert(c) for c in contexts})
        expert = rollout(
            domain,
            list(contexts),
            experts,
            num_episodes=section.num_eval_episodes,
            seed=seed,
            window=1,
            horizon=horizon,
        )
        random = evaluate_random_actions(
            domain,
            list(contexts),
            num_episodes=section.num_eval_episodes,
            seed=seed,
            window=WindowConfig(size=section.window),
            horizon=horizon,
        )
        e, r = mean_reward_by_context(expert), mean_reward_by_context(random)
        return {
            "expert": np.array([e[c.id] for c in contexts]),
            "random": np.array([r[c.id] for c in contexts]),
        }

    parts = (domain.name, domain.config, [c.id for c in contexts], section.num_eval_episodes, seed)
    if cache is None:
        return compute()
    return cache.arrays("qe_reference_rewards", parts, compute)


class Scorer:
    """Per-context rewards of an evaluation against the expert's bar and the normalised score."""

    def __init__(self, contexts, reference, fraction: float) -> None:
        self.ids = [c.id for c in contexts]
        self.expert = reference["expert"]
        self.random = reference["random"]
        self.bar = self.expert - (1.0 - fraction) * np.abs(self.expert)

    def rewards(self, evaluation: Any) -> np.ndarray:
        from lfd.evaluation import mean_reward_by_context

        by_context = mean_reward_by_context(evaluation)
        return np.array([by_context[c] for c in self.ids])

    def score(self, rewards: np.ndarray) -> float:
        span = self.expert - self.random
        with np.errstate(divide="ignore", invalid="ignore"):
            normalised = np.where(np.abs(span) > 0, (rewards - self.random) / span, 1.0)
        return float(np.clip(normalised, 0.0, 1.0).mean())

    def failing(self, rewards: np.ndarray) -> np.ndarray:
        return rewards < self.bar

    def index(self, context_id: str) -> int:
        return self.ids.index(context_id)


# -- tables ---------------------------------------------------------------------------------------


def _setting_columns(gate_obj: Any) -> dict[str, Any]:
    from lfd.gates import ConformalGate, DetectorGate, QuantileGate

    out = {"c": np.nan, "m": -1, "t_start": -1, "omega_rule": "", "alpha": np.nan}
    out["target_rate"] = np.nan
    if isinstance(gate_obj, DetectorGate):
        d = gate_obj.detector
        out.update(c=d.c, m=d.m, t_start=d.t_start, omega_rule=d.omega_rule)
    elif isinstance(gate_obj, ConformalGate | QuantileGate):
        out.update(m=gate_obj.m, t_start=gate_obj.t_start)
        if isinstance(gate_obj, ConformalGate):
            out["alpha"] = gate_obj.alpha
        else:
            out["target_rate"] = gate_obj.target_rate
    return out


def build_tables(
    result: Any,
    *,
    gate_obj: Any,
    scorer: Scorer,
    sequence: Sequence[Any],
    section: DomainSettings,
    far: Any,
    wall_time_s: float,
    random_reward: float,
    matched: str = "",
    schedule_seed: int = -1,
    keep_traces: bool = False,
) -> dict[str, pd.DataFrame]:
    """The runs, rewards, requests, visits and traces rows of one learner run."""
    ledger = result.ledger
    num_requests = ledger.num_requests
    after = {
        k: scorer.rewards(result.evaluation_after_requests(k)) for k in range(1, num_requests + 1)
    }
    summed = {k: float(v.sum()) for k, v in after.items()}
    scores = {k: scorer.score(v) for k, v in after.items()}
    budget = len(sequence)
    # The policy after min(k, K) requests stands at k: a run that stopped asking keeps its policy.
    curve = [summed[min(k, num_requests)] for k in range(1, budget + 1)]
    score_curve = [scores[min(k, num_requests)] for k in range(1, budget + 1)]
    final = scorer.rewards(result.evaluations[-1][2])
    windows_first = ledger.requests[0].num_windows_added
    labels = int(sum(r.num_windows_added for r in ledger.requests))
    naive_labels = int(windows_first * budget)
    counts: dict[str, int] = {}
    capped = []
    probing = bool(result.thresholds)
    for r in ledger.requests:
        counts[r.context_id] = counts.get(r.context_id, 0) + 1
        # Only the paper protocol's probing gates ask again at a position, up to the cap.
        at_cap = probing and counts[r.context_id] == section.max_requests_per_context
        if at_cap and scorer.failing(after[r.request_index + 1])[scorer.index(r.context_id)]:
            capped.append(r.context_label or r.context_id)
    run_row = {
        "sequence": ";".join(c.label or c.id for c in sequence),
        "num_positions": budget,
        **_setting_columns(gate_obj),
        "matched_setting": matched,
        "schedule_seed": schedule_seed,
        "num_requests": num_requests,
        "requested_positions": ";".join(str(p) for p in ledger.requested_positions()),
        "num_contexts_trained": len(result.trained_contexts),
        "labels_used": labels,
        "naive_labels": naive_labels,
        "labels_fraction_of_naive": labels / naive_labels,
        "reward_after_1": summed[1],
        "reward_after_2": summed.get(2, np.nan),
        "reward_final": float(final.sum()),
        "reward_auc": float(np.mean(curve)),
        "score_after_2": scores.get(2, np.nan),
        "score_final": scorer.score(final),
        "score_auc": float(np.mean(score_curve)),
        "expert_reward": float(scorer.expert.sum()),
        "random_reward": random_reward,
        "num_contexts_at_expert": int((~scorer.failing(final)).sum()),
        "num_capped_contexts": len(capped),
        "capped_contexts": ";".join(capped),
        "final_omega": float(result.omegas[-1]),
        "final_threshold": float(result.thresholds[-1]) if probing else np.nan,
        "false_alarm_rate": far.rate if far is not None else np.nan,
        "num_false_alarm_episodes": len(far.fired) if far is not None else 0,
        "fit_time_s": float(sum(r.fit_time_s for r in ledger.requests)),
        "wall_time_s": wall_time_s,
    }
    reward_rows = [
        {
            "num_requests": k,
            "position": ledger.requests[k - 1].position,
            "context_id": ledger.requests[k - 1].context_id,
            "summed_reward": summed[k],
            "score": scores[k],
        }
        for k in range(1, num_requests + 1)
    ]
    visits = ledger.visits
    needed_of_visit = []
    for v in visits:
        before = v.num_requests_before
        if before == 0:
            needed_of_visit.append(True)  # no policy yet: the first context needs its request
        else:
            rewards = after[before]
            needed_of_visit.append(bool(scorer.failing(rewards)[scorer.index(v.context_id)]))
    visit_rows = []
    trained: set[str] = set()
    for v, needed in zip(visits, needed_of_visit, strict=True):
        visit_rows.append(
            {
                "visit_index": v.visit_index,
                "position": v.position,
                "attempt": v.attempt,
                "context_id": v.context_id,
                "context_label": v.context_label,
                "visit_gate": v.gate,
                "trained_before": v.context_id in trained,
                "probed": bool(v.trace.size),
                "requested": v.requested,
                "fired": v.fired,
                "fire_step": v.fire_step,
                "num_steps": v.num_steps,
                "smoothed_at_fire": v.smoothed_at_fire,
                "threshold": v.threshold,
                "omega": v.omega,
                "num_requests_before": v.num_requests_before,
                "needed": needed,
            }
        )
        if v.requested:
            trained.add(v.context_id)
    request_visits = [i for i, v in enumerate(visits) if v.requested]
    request_rows = []
    for r, i in zip(ledger.requests, request_visits, strict=True):
        k = r.request_index
        j = scorer.index(r.context_id)
        before = after[k] if k > 0 else None
        request_rows.append(
            {
                "request_index": k,
                "position": r.position,
                "context_id": r.context_id,
                "context_label": r.context_label,
                "reason": r.reason,
                "step": r.step,
                "smoothed_uncertainty": r.smoothed_uncertainty,
                "threshold": r.threshold,
                "omega": r.omega,
                "needed": needed_of_visit[i],
                "summed_reward_before": summed[k] if k > 0 else random_reward,
                "summed_reward_after": summed[k + 1],
                "reward_gained": summed[k + 1] - (summed[k] if k > 0 else random_reward),
                "context_reward_before": float(
                    before[j] if before is not None else scorer.random[j]
                ),
                "context_reward_after": float(after[k + 1][j]),
                "context_expert_reward": float(scorer.expert[j]),
                "num_windows_added": r.num_windows_added,
                "fit_time_s": r.fit_time_s,
            }
        )
    trace_rows = []
    if keep_traces and result.probe is not None:
        from lfd.detector import replay_detector

        for v in visits:
            if not v.trace.size:
                continue
            smoothed = replay_detector(v.trace, result.probe, omega=0.0).smoothed[0]
            for t, (sigma, smooth) in enumerate(zip(v.trace, smoothed, strict=True)):
                trace_rows.append(
                    {
                        "visit_index": v.visit_index,
                        "step": t,
                        "position": v.position,
                        "attempt": v.attempt,
                        "context_id": v.context_id,
                        "sigma": float(sigma),
                        "smoothed": float(smooth),
                        "threshold": v.threshold,
                        "fired_here": bool(v.fired and t == v.fire_step),
                    }
                )
    tables = {
        "runs": pd.DataFrame([run_row]),
        "rewards": pd.DataFrame(reward_rows),
        "requests": pd.DataFrame(request_rows),
        "visits": pd.DataFrame(visit_rows),
    }
    tables["visits"]["context_label"] = tables["visits"]["context_label"].astype(object)
    tables["requests"]["context_label"] = tables["requests"]["context_label"].astype(object)
    if trace_rows:
        tables["traces"] = pd.DataFrame(trace_rows)
    return tables


def run_domain_learner(
    config: QueryEfficiencyConfig,
    key: dict,
    context: TrialContext,
    gate_obj: Any,
    *,
    matched: str = "",
    schedule_seed: int = -1,
) -> TrialOutput:
    from lfd.conformal import measure_false_alarms
    from lfd.learner import run_learner
    from studies.query_efficiency.replay import replay_table

    started = time.perf_counter()
    section = config.section(key["domain"])
    domain = make_domain(key["domain"], section)
    if section.t_start > domain.horizon:
        raise ValueError(
            f"{key['domain']}: t_start {section.t_start} exceeds the horizon {domain.horizon}"
        )
    sequence = sequence_of(config, domain, section, key["ordering"], key["seed_index"])
    contexts = eval_contexts_of(domain, section)
    seed = learner_seed(config, key["domain"], key["ordering"], key["seed_index"])
    learner = learner_config(section)
    reference = reference_rewards(
        domain, section, contexts, seed=derive_seed(seed, "evaluation"), cache=context.cache
    )
    scorer = Scorer(contexts, reference, section.needed_fraction)
    random_reward = float(reference["random"].sum())
    if key["gate"] == "random_actions":
        return TrialOutput(tables=random_actions_tables(sequence, scorer, started))
    make_policy, fit_config = policy_factory(section, key["protocol"])
    recorder = RecordingFit(context.cache)
    result = run_learner(
        domain,
        sequence,
        gate_obj,
        make_policy=make_policy,
        fit_config=fit_config,
        config=learner,
        seed=seed,
        eval_contexts=contexts,
        fit_policy=recorder,
    )
    far = None
    if result.thresholds:
        far = measure_false_alarms(
            domain,
            result,
            config=learner,
            num_episodes=section.num_false_alarm_episodes,
            seed=derive_seed(seed, "false_alarms", key["gate"], key["setting"]),
        )
    tables = build_tables(
        result,
        gate_obj=gate_obj,
        scorer=scorer,
        sequence=sequence,
        section=section,
        far=far,
        wall_time_s=time.perf_counter() - started,
        random_reward=random_reward,
        matched=matched,
        schedule_seed=schedule_seed,
        keep_traces=key["ordering"] == "poc",
    )
    requests = tables["requests"]
    sizes = [r.dataset_size_after for r in result.ledger.requests]
    requests["num_windows"] = np.asarray(sizes, dtype=np.int64)
    for name, column in fit_columns(recorder.records, len(requests)).items():
        requests[name] = column.to_numpy()
    curves = loss_curve_rows(recorder.records, sizes)
    if not curves.empty:
        tables["loss_curves"] = curves
    if key["gate"] == "detector":
        tables["replay"] = replay_table(
            result,
            config,
            horizon=domain.horizon,
            protocol=key["protocol"],
            max_requests_per_context=section.max_requests_per_context,
        )
    tables["runs"]["wall_time_s"] = time.perf_counter() - started
    return TrialOutput(tables=tables)


def random_actions_tables(sequence, scorer: Scorer, started: float) -> dict[str, pd.DataFrame]:
    """The random-actions baseline's runs row: no requests, no learning."""
    random = scorer.random
    row = {
        "sequence": ";".join(c.label or c.id for c in sequence),
        "num_positions": len(sequence),
        "c": np.nan,
        "m": -1,
        "t_start": -1,
        "omega_rule": "",
        "alpha": np.nan,
        "target_rate": np.nan,
        "matched_setting": "",
        "schedule_seed": -1,
        "num_requests": 0,
        "requested_positions": "",
        "num_contexts_trained": 0,
        "labels_used": 0,
        "naive_labels": 0,
        "labels_fraction_of_naive": 0.0,
        "reward_after_1": np.nan,
        "reward_after_2": np.nan,
        "reward_final": float(random.sum()),
        "reward_auc": float(random.sum()),
        "score_after_2": np.nan,
        "score_final": scorer.score(random),
        "score_auc": scorer.score(random),
        "expert_reward": float(scorer.expert.sum()),
        "random_reward": float(random.sum()),
        "num_contexts_at_expert": int((~scorer.failing(random)).sum()),
        "num_capped_contexts": 0,
        "capped_contexts": "",
        "final_omega": np.nan,
        "final_threshold": np.nan,
        "false_alarm_rate": np.nan,
        "num_false_alarm_episodes": 0,
        "fit_time_s": 0.0,
        "wall_time_s": time.perf_counter() - started,
    }
    return {"runs": pd.DataFrame([row])}


def run_learner_trial(
    config: QueryEfficiencyConfig, key: dict, context: TrialContext
) -> TrialOutput:
    """One gate's learner on one sequence (or the random-actions baseline)."""
    section = config.section(key["domain"])
    gate_obj = None
    if key["gate"] != "random_actions":
        gate_obj = make_gate(key["gate"], key["setting"], section, key["protocol"], key["ordering"])
    return run_domain_learner(config, key, context, gate_obj)


def run_random_requests_trial(
    config: QueryEfficiencyConfig, key: dict, context: TrialContext
) -> TrialOutput:
    """Random requests with the budget of the active run named by the key's setting."""
    from lfd.gates import ScheduleGate, random_request_positions

    section = config.section(key["domain"])
    num_positions = (
        len(section.poc_sequence) if key["ordering"] == "poc" else len(section.ordering_contexts)
    )
    matched, _, schedule = key["setting"].rpartition(":schedule=")
    j = int(schedule)
    gate, _, setting = matched.partition(":")
    runs = context.upstream["runs"]
    active = runs[
        (runs["domain"] == key["domain"])
        & (runs["protocol"] == key["protocol"])
        & (runs["gate"] == gate)
        & (runs["setting"] == setting)
        & (runs["ordering"] == key["ordering"])
        & (runs["seed_index"] == key["seed_index"])
    ]
    if len(active) != 1:
        raise ValueError(f"random requests: no single active run {matched} for {key}")
    positions = random_request_positions(
        int(active["num_requests"].iloc[0]),
        num_positions,
        seed=derive_seed(
            config.seed,
            "schedule",
            key["domain"],
            key["setting"],
            key["seed_index"],
            key["ordering"],
        ),
    )
    gate_obj = ScheduleGate(positions=positions)
    return run_domain_learner(config, key, context, gate_obj, matched=matched, schedule_seed=j)
