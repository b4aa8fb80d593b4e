"""The active learner of the paper's Algorithm 1 and its baselines, behind one loop.

A learner walks through a sequence of contexts. At each position a gate (:mod:`lfd.gates`)
decides whether to request demonstrations of the current context from its expert; a request adds
the demonstrations to the aggregate data set, retrains the policy and recomputes Omega (and a
probing gate's threshold: ``c * Omega``, the quantile gate's training-window quantile, or the
conformal gate's quantile of fresh calibration episodes).

The first context is always trained (there is no policy before it; with Omega = 0 the detector
would fire anyway); under the paper protocol the episode then restarts there, as after any
request. After every request and after every position the current policy can be evaluated on all
evaluation contexts with seeded, batched episodes (the paper's r_d and sigma_d): per request for
"the controller after k requests" (Fig. 4), per position for the course of a run (Fig. 5).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import fields, is_dataclass, replace
from typing import Any

import numpy as np

from checks import check_seed
from envs.contexts import Context
from envs.demonstrations import collect_demonstrations
from envs.domains import Domain
from envs.episodes import Episode
from envs.rollouts import RolloutResult, rollout
from envs.windows import build_window_dataset
from inference.fit import fit
from lfd.config import ActiveLearnerConfig
from lfd.conformal import conformal_threshold, episode_scores, quantile_threshold
from lfd.detector import UncertaintyDetector, compute_omega
from lfd.evaluation import make_policy_fn
from lfd.gates import (
    AlwaysGate,
    ConformalGate,
    DetectorGate,
    Gate,
    OracleGate,
    QuantileGate,
    ScheduleGate,
)
from lfd.ledger import Ledger, RequestRecord, VisitRecord
from lfd.results import LearnerResult
from lfd.seeds import derive_seed
from models.protocol import PredictivePolicy

__all__ = ["FitPolicy", "fit_in_place", "run_learner"]

_PROBING = (DetectorGate, QuantileGate, ConformalGate)

FitPolicy = Callable[..., PredictivePolicy]
"""``fit_policy(policy, inputs, targets, *, config, seed) -> fitted policy``: how the learner
fits (it may return another object that predicts as the fitted ``policy`` would, e.g. one loaded
from a cache)."""


def fit_in_place(
    policy: PredictivePolicy, inputs: np.ndarray, targets: np.ndarray, *, config: Any, seed: int
) -> PredictivePolicy:
    """The default :data:`FitPolicy`: :func:`inference.fit.fit` on ``policy`` itself."""
    fit(policy, inputs, targets, config=config, seed=seed, progress=False)
    return policy


def _strictly_above(threshold: float) -> float:
    """The detector fires at ``smoothed >= threshold``; the quantile and conformal thresholds
    are exceeded only strictly (a calibration score equal to the threshold must not count as a
    firing), so the detector gets the next float above them."""
    return float(np.nextafter(threshold, np.inf)) if np.isfinite(threshold) else threshold


def _check_contexts(owner: str, name: str, contexts: Any, domain: Domain) -> list[Context]:
    """A non-empty list of the domain's contexts, each given in any form the domain's resolver
    accepts (a Context, an index, a label, a parameter mapping), or a clear error naming it."""
    if isinstance(contexts, str | bytes | Context | Mapping) or not isinstance(contexts, Iterable):
        raise TypeError(
            f"{owner}: {name} must be a sequence of contexts, got {type(contexts).__name__}"
        )
    contexts = list(contexts)
    if not contexts:
        raise ValueError(f"{owner}: {name} is empty")
    resolved = []
    for i, context in enumerate(contexts):
        try:
            resolved.append(domain.family.resolve(context))
        except (TypeError, ValueError) as err:
            raise type(err)(f"{owner}: {name} item {i}: {err}") from None
    return resolved


def run_learner(
    domain: Domain,
    sequence: Sequence[Context],
    gate: Gate,
    *,
    make_policy: Callable[[int, int], PredictivePolicy],
    fit_config: Any,
    config: ActiveLearnerConfig,
    seed: int,
    eval_contexts: Sequence[Context] | None = None,
    fit_policy: FitPolicy = fit_in_place,
) -> LearnerResult:
    """Walk through ``sequence`` requesting demonstrations where ``gate`` says so.

    Args:
        domain: the task family.
        sequence: the contexts in the order they are met.
        gate: when to request (detector, always, schedule, oracle).
        make_policy: ``make_policy(input_dim, action_dim)`` returns a fresh unfitted policy.
        fit_config: the config passed to :func:`inference.fit.fit` at every retraining.
        config: the shared learner settings.
        seed: the run's seed; every demonstration, fit, probe and evaluation seed derives from it.
        eval_contexts: contexts evaluated after every request and position (default: all
            listed contexts of the domain, ``domain.family.contexts()``, so that the paper's
            summed reward covers every context the domain lists). Those are 100 masses for the
            sliding block (1..100, 20-step episodes: cheap), 7 tip weights for the Furuta
            pendulum (400 steps), and 20 contexts each for HalfCheetah and Swimmer (1000 steps:
            there the evaluations, 20 x ``num_eval_episodes`` episodes once per position and per
            request, dominate a run; ``python -m benchmarks.bench_rollouts`` measures the episode
            rate with a BBB in the loop, and fewer contexts or ``num_eval_episodes`` cut it). The
            original code validated on the MuJoCo contexts 0..9 only
            (``domain.family.contexts()[:10]``).
        fit_policy: how each retraining fits the fresh policy (default :func:`fit_in_place`; a
            study passes one that loads the same fit from its cache, so that learners sharing a
            data set and fit seed fit it once). Only with ``retrain="scratch"``: a warm start
            continues from state that a cache key of the data would not see.

    Returns:
        A :class:`LearnerResult` with the ledger, Omegas, evaluations and the final policy.
    """
    # Every demonstration, fit, probe and evaluation seed derives from this one.
    check_seed(seed, "run_learner")
    if not isinstance(config, ActiveLearnerConfig):
        raise TypeError(
            f"run_learner: config must be an ActiveLearnerConfig, got {type(config).__name__}"
        )
    sequence = _check_contexts("run_learner", "sequence", sequence, domain)
    eval_contexts = _check_contexts(
        "run_learner",
        "eval_contexts",
        domain.family.contexts() if eval_contexts is None else eval_contexts,
        domain,
    )
    if isinstance(gate, ScheduleGate) and any(not 0 <= p < len(sequence) for p in gate.positions):
        raise ValueError(f"run_learner: schedule positions must lie in [0, {len(sequence)})")
    if not isinstance(gate, (*_PROBING, AlwaysGate, ScheduleGate, OracleGate)):
        raise TypeError(f"run_learner: unknown gate {type(gate).__name__}")
    if not callable(fit_policy):
        raise TypeError(f"run_learner: fit_policy must be callable, got {fit_policy!r}")
    if fit_policy is not fit_in_place and config.retrain != "scratch":
        raise ValueError("run_learner: a custom fit_policy needs retrain='scratch'")
    if config.retrain == "warm" and not (
        is_dataclass(fit_config) and "warm_start" in {f.name for f in fields(fit_config)}
    ):
        raise ValueError(
            "run_learner: retrain='warm' needs a fit config with a warm_start field (e.g. "
            f"inference.svi.SVIConfig), got {type(fit_config).__name__}"
        )
    run = _LearnerRun(
        domain, gate, make_policy, fit_config, config, seed, eval_contexts, fit_policy
    )
    for position, context in enumerate(sequence):
        run.visit(position, context)
        run.evaluate(position)
    return LearnerResult(
        gate=gate.name,
        sequence=[c.id for c in sequence],
        ledger=run.ledger,
        omegas=run.omegas,
        evaluations=run.evaluations,
        policy=run.policy,
        trained_contexts=[c.id for c in run.trained],
        thresholds=run.thresholds,
        probe=gate.probe if isinstance(gate, _PROBING) else None,
        seed=seed,
        trained=tuple(run.trained),
    )


class _LearnerRun:
    """The mutable state of one learner run and the steps of the loop."""

    def __init__(
        self, domain, gate, make_policy, fit_config, config, seed, eval_contexts, fit_policy
    ) -> None:
        self.domain: Domain = domain
        self.gate: Gate = gate
        self.make_policy = make_policy
        self.fit_config = fit_config
        self.config: ActiveLearnerConfig = config
        self.seed: int = seed
        self.detector_config = gate.detector if isinstance(gate, DetectorGate) else None
        self.fit_policy: FitPolicy = fit_policy
        self.threshold = float("nan")  # a probing gate's threshold in force (see thresholds)
        self.thresholds: list[float] = []
        self.ledger = Ledger()
        self.episodes: list[Episode] = []
        self.trained: list[Context] = []
        self.policy: PredictivePolicy | None = None
        self.omega = 0.0
        self.omega_inputs = np.zeros(0)  # the per-context mean sigma that self.omega combines
        self.omegas: list[float] = []
        self.requests_per_context: dict[str, int] = {}
        self.eval_contexts: list[Context] = eval_contexts
        self._acting: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None
        self.evaluations: list[tuple[int, int, RolloutResult]] = []

    def rollout(self, policy, contexts, num_episodes: int, seed: int, monitor=None):
        """Seeded batched episodes with the run's window, horizon and env options."""
        return rollout(
            self.domain,
            list(contexts),
            policy,
            num_episodes=num_episodes,
            seed=seed,
            window=self.config.window,
            horizon=self.config.horizon,
            monitor=monitor,
            env_options=self.config.env_options,
        )

    def evaluate(self, position: int) -> None:
        """Evaluate the current policy on the evaluation contexts (see LearnerResult)."""
        if self.config.num_eval_episodes == 0:
            return
        num_requests = self.ledger.num_requests
        if self.evaluations:
            last_position, last_requests, last = self.evaluations[-1]
            if last_requests == num_requests:  # same policy since the last evaluation
                if last_position != position:
                    self.evaluations.append((position, num_requests, last))
                return
        evaluation = self.rollout(
            self.act(),
            self.eval_contexts,
            self.config.num_eval_episodes,
            derive_seed(self.seed, "evaluation"),
        )
        self.evaluations.append((position, num_requests, evaluation))

    def act(self) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """The current policy as an env callable (predictive mean, sigma of the chosen kind).

        Built once per fit and reused by Omega, the probes and the evaluations until the next
        one: controllers are frozen and draw nothing per call, so rebuilding them (weight
        draws; an exact GP's Cholesky factor) would only repeat the same work.
        """
        assert self.policy is not None
        if self._acting is None:
            controller = self.policy.controller(
                num_samples=self.config.num_samples, seed=derive_seed(self.seed, "controller")
            )
            self._acting = make_policy_fn(controller, self.config.uncertainty)
        return self._acting

    def visit(self, position: int, context: Context) -> None:
        gate = self.gate
        if self.policy is None:
            self.record_visit(position, context, gate="first", requested=True)
            self.request(position, context, "first")
            if isinstance(gate, _PROBING) and gate.protocol == "paper":
                # Omega = 0 stands for a detector firing here, and Algorithm 1 restarts the
                # episode in the same context after every retraining, the first one included.
                self.probe_with_detector(position, context, attempt=1)
            elif isinstance(gate, ScheduleGate):
                # The first request is one of the schedule's requests at position 0.
                self.visit_with_schedule(position, context, attempt=1)
        elif isinstance(gate, _PROBING):
            self.probe_with_detector(position, context)
        elif isinstance(gate, AlwaysGate):
            self.record_visit(position, context, gate=gate.name, requested=True)
            self.request(position, context, "naive")
        elif isinstance(gate, ScheduleGate):
            self.visit_with_schedule(position, context)
        else:
            self.visit_with_oracle(position, context)

    def record_visit(
        self,
        position: int,
        context: Context,
        *,
        gate: str,
        requested: bool,
        attempt: int = 0,
        **probe: Any,
    ) -> None:
        """Append a :class:`VisitRecord` (probe fields default to "no probe")."""
        fields = dict(
            fired=False,
            fire_step=-1,
            smoothed_at_fire=float("nan"),
            num_steps=0,
            episode_reward=float("nan"),
            reference_reward=float("nan"),
            episode_seed=-1,
            trace=np.zeros(0),
            threshold=float("nan"),
        )
        fields.update(probe)
        self.ledger.visits.append(
            VisitRecord(
                visit_index=len(self.ledger.visits),
                position=position,
                attempt=attempt,
                context_id=context.id,
                context_label=context.label,
                gate=gate,
                requested=requested,
                omega=self.omega,
                omega_inputs=self.omega_inputs.copy(),
                num_requests_before=self.ledger.num_requests,
                **fields,
            )
        )

    def probe_with_detector(self, position: int, context: Context, attempt: int = 0) -> None:
        """Probe with the detector; request (and, paper protocol, restart) when it fires.

        ``attempt`` numbers the first probe made here (1 for the restart after the unconditional
        first training).
        """
        gate = self.gate
        assert isinstance(gate, _PROBING)
        while True:
            if isinstance(gate, DetectorGate):
                detector = UncertaintyDetector(gate.detector, omega=self.omega)
            else:
                # c = 1: the threshold is absolute. A conformal gate with too few calibration
                # episodes has an infinite threshold; the largest float stands in for it, as no
                # finite sigma_t reaches it.
                finite = min(self.threshold, float(np.finfo(np.float64).max))
                detector = UncertaintyDetector(gate.probe, omega=finite)
            result = self.rollout(
                self.act(),
                [context],
                1,
                derive_seed(self.seed, "probe", position, attempt),
                # Rows that stopped report NaN; the offline replay feeds 0 there too.
                monitor=lambda step, sigma, d=detector: d.update(np.nan_to_num(sigma, nan=0.0)),
            )
            # A monitor stop happens before acting at step num_steps: that step's sigma_t is
            # the one that fired, and it is part of the trace.
            num_steps = int(result.num_steps[0])
            fired = bool(result.stopped_by_monitor[0])
            trace_length = num_steps + 1 if fired else num_steps
            smoothed = float(detector.smoothed[0]) if fired else float("nan")
            capped = self.requests_per_context.get(context.id, 0) >= gate.max_requests_per_context
            request = fired and not (gate.protocol == "paper" and capped)
            self.record_visit(
                position,
                context,
                gate=gate.name,
                requested=request,
                attempt=attempt,
                fired=fired,
                fire_step=num_steps if fired else -1,
                smoothed_at_fire=smoothed,
                num_steps=num_steps,
                episode_reward=float(result.total_rewards[0]),
                episode_seed=int(result.episode_seeds[0]),
                trace=result.uncertainty[0, :trace_length].copy(),
                threshold=self.threshold,
            )
            if not request:
                return
            self.request(position, context, "detector", step=num_steps, smoothed=smoothed)
            if gate.protocol == "thakur2019-code":
                return
            attempt += 1

    def visit_with_schedule(self, position: int, context: Context, attempt: int = 0) -> None:
        """Make the schedule's requests at ``position`` (one visit record per request).

        ``attempt`` counts the requests already made here (1 after the unconditional first
        training). A position the schedule does not list gets one visit without a request.
        """
        gate = self.gate
        assert isinstance(gate, ScheduleGate)
        planned = gate.positions.count(position)
        if attempt == 0 and planned == 0:
            self.record_visit(position, context, gate=gate.name, requested=False)
        for a in range(attempt, planned):
            self.record_visit(position, context, gate=gate.name, requested=True, attempt=a)
            self.request(position, context, "random")

    def visit_with_oracle(self, position: int, context: Context) -> None:
        """Request iff the policy's mean reward is below the bar set by the expert's."""
        gate = self.gate
        assert isinstance(gate, OracleGate)
        eval_seed = derive_seed(self.seed, "oracle", position)
        expert = self.domain.make_expert(context, **self.config.env_options)
        learner = self.rollout(self.act(), [context], gate.num_episodes, eval_seed)
        reference = self.rollout(expert, [context], gate.num_episodes, eval_seed)
        r_policy = float(learner.total_rewards.mean())
        r_expert = float(reference.total_rewards.mean())
        requested = r_policy < r_expert - (1.0 - gate.fraction) * abs(r_expert)
        self.record_visit(
            position,
            context,
            gate=gate.name,
            requested=requested,
            episode_reward=r_policy,
            reference_reward=r_expert,
        )
        if requested:
            self.request(position, context, "oracle")

    def request(
        self,
        position: int,
        context: Context,
        reason: str,
        *,
        step: int = -1,
        smoothed: float = float("nan"),
    ) -> None:
        """Ask the expert for demonstrations of ``context``, add them, retrain, update Omega."""
        config = self.config
        k = self.requests_per_context.get(context.id, 0)
        self.requests_per_context[context.id] = k + 1
        # Demonstrations depend on (run seed, context, k), not on the learner: two learners that
        # request the same context get the same demonstrations.
        demo_seed = derive_seed(self.seed, "demos", context.id, k)
        new = collect_demonstrations(
            self.domain,
            context,
            None,  # the domain builds the context's expert with the same env options
            None if config.demo_initial_states else config.num_demos_per_request,
            demo_seed,
            initial_states=config.demo_initial_states,
            horizon=config.horizon,
            action_noise=config.demo_action_noise,
            **config.env_options,
        )
        self.episodes.extend(new)
        if context not in self.trained:
            self.trained.append(context)
        dataset = build_window_dataset(self.episodes, config.window)
        inputs, targets = dataset.inputs, dataset.targets
        fit_seed = derive_seed(self.seed, "fit", self.ledger.num_requests)
        fit_config = self.fit_config
        # The first fit has no policy to continue from: it starts from scratch whatever the option.
        from_scratch = self.policy is None or config.retrain == "scratch"
        if from_scratch:
            self.policy = self.make_policy(inputs.shape[1], targets.shape[1])
        else:
            fit_config = replace(fit_config, warm_start=True)
        self._acting = None  # the policy changes: the next act() freezes the new one
        start = time.perf_counter()
        if from_scratch:
            self.policy = self.fit_policy(
                self.policy, inputs, targets, config=fit_config, seed=fit_seed
            )
        else:
            fit(self.policy, inputs, targets, config=fit_config, seed=fit_seed, progress=False)
        fit_time = time.perf_counter() - start
        omega_before = self.omega
        threshold_before = self.threshold
        self.omega = self.recompute_omega()
        self.omegas.append(self.omega)
        if isinstance(self.gate, _PROBING):
            self.threshold = self.recompute_threshold(inputs)
            self.thresholds.append(self.threshold)
        detector = self.detector_config
        self.ledger.requests.append(
            RequestRecord(
                request_index=self.ledger.num_requests,
                position=position,
                context_id=context.id,
                context_label=context.label,
                reason=reason,
                step=step,
                smoothed_uncertainty=smoothed,
                omega=omega_before,
                c=detector.c if detector else float("nan"),
                m=detector.m if detector else 0,
                num_episodes_added=len(new),
                num_windows_added=sum(ep.num_steps for ep in new),
                dataset_size_after=int(inputs.shape[0]),
                fit_time_s=fit_time,
                fit_seed=fit_seed,
                demo_seed=demo_seed,
                retrain="scratch" if from_scratch else "warm",
                omega_after=self.omega,
                threshold=threshold_before,
                threshold_after=self.threshold,
            )
        )
        self.evaluate(position)

    def recompute_omega(self) -> float:
        """Mean sigma_t of the new policy on each trained context, combined by the Omega rule."""
        rule = self.detector_config.omega_rule if self.detector_config else "mean"
        evaluation = self.rollout(
            self.act(),
            self.trained,
            self.config.omega_num_episodes,
            derive_seed(self.seed, "omega", self.ledger.num_requests),
        )
        means = evaluation.uncertainty_means
        per_context = [float(means[evaluation.context_ids == c.id].mean()) for c in self.trained]
        self.omega_inputs = np.array(per_context)
        return compute_omega(self.omega_inputs, rule)

    def recompute_threshold(self, inputs: np.ndarray) -> float:
        """The probing gate's threshold for the new policy (the detector compares at ``>=``).

        Detector: ``c * Omega``. Quantile: the ``1 - target_rate`` quantile of sigma_t on all
        training windows ``inputs``. Conformal: the conformal quantile of the episode scores of
        fresh episodes of every trained context (seeds from the run seed, ``"calibration"`` and
        the number of requests so far, so no probe or evaluation shares them).
        """
        gate = self.gate
        if isinstance(gate, DetectorGate):
            return gate.detector.c * self.omega
        if isinstance(gate, QuantileGate):
            _, std = self.act()(inputs)
            return _strictly_above(quantile_threshold(std.mean(axis=1), gate.target_rate))
        assert isinstance(gate, ConformalGate)
        calibration = self.rollout(
            self.act(),
            self.trained,
            gate.num_calibration_episodes,
            derive_seed(self.seed, "calibration", self.ledger.num_requests),
        )
        scores = episode_scores(
            np.nan_to_num(calibration.uncertainty),
            m=gate.m,
            t_start=gate.t_start,
            lengths=calibration.num_steps,
        )
        return _strictly_above(conformal_threshold(scores, gate.alpha))
