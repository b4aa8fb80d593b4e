"""The active learner of the paper's Algorithm 1 and its baselines, behind one loop.

A learner walks through a sequence of contexts. At each position a *gate* decides whether to
request demonstrations of the current context from its expert; a request adds the demonstrations
to the aggregate data set, retrains the policy and recomputes Omega. The gates:

* :class:`DetectorGate`: the paper's mechanism. The current policy acts with its predictive mean
  and the :class:`~lfd.detector.UncertaintyDetector` watches sigma_t; when it fires, the episode
  is abandoned and a request is made. Protocol ``"paper"`` (Algorithm 1) then restarts the episode
  in the same context and keeps probing (up to ``max_requests_per_context``); protocol
  ``"thakur2019-code"`` (what the original code did) gives each context one probe and moves on.
* :class:`AlwaysGate`: the naive learner, requesting on every context.
* :class:`ScheduleGate`: requests at given positions, a position repeated to request there several
  times (the random-request baseline with the budget of an active run:
  :func:`matching_random_schedule`, :func:`random_request_positions`).
* :class:`OracleGate`: requests exactly when the current policy's mean episode reward on the
  context falls below a stated fraction of the expert's on the same seeded episodes.

The first context is always trained (there is no policy before it; with Omega = 0 the detector
would fire anyway); under the paper protocol the episode then restarts there, as after any
request. After every request and after every position the current policy can be evaluated on all
evaluation contexts with seeded, batched episodes (the paper's r_d and sigma_d): per request for
"the controller after k requests" (Fig. 4), per position for the course of a run (Fig. 5).
Random *actions* (the paper's "random" baseline, which never requests) are
:func:`evaluate_random_actions`.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any, Literal

import numpy as np
import torch

from checks import check_int, check_number, check_seed
from envs.contexts import Context
from envs.demonstrations import collect_demonstrations
from envs.domains import Domain
from envs.episodes import Episode
from envs.rollouts import RolloutResult, rollout
from envs.windows import WindowConfig, build_window_dataset
from inference.fit import fit
from lfd.detector import DetectorConfig, UncertaintyDetector, compute_omega
from lfd.ledger import Ledger, RequestRecord, VisitRecord
from models.protocol import Controller, PredictivePolicy

__all__ = [
    "ActiveLearnerConfig",
    "AlwaysGate",
    "DetectorGate",
    "LearnerResult",
    "OracleGate",
    "ScheduleGate",
    "derive_seed",
    "evaluate_policy",
    "evaluate_random_actions",
    "make_policy_fn",
    "matching_random_schedule",
    "mean_reward_by_context",
    "random_request_positions",
    "run_learner",
    "summed_mean_reward",
]

UncertaintyKind = Literal["total", "epistemic"]


def _check_contexts(owner: str, name: str, contexts: Any, domain: Domain) -> list[Context]:
    """A non-empty list of the domain's :class:`Context` objects, or a clear error naming it."""
    if isinstance(contexts, str | bytes | Context) or not isinstance(contexts, Iterable):
        raise TypeError(
            f"{owner}: {name} must be a sequence of Context objects, got {type(contexts).__name__}"
        )
    contexts = list(contexts)
    if not contexts:
        raise ValueError(f"{owner}: {name} is empty")
    for i, c in enumerate(contexts):
        if not isinstance(c, Context):
            raise TypeError(
                f"{owner}: {name} must hold Context objects (e.g. domain.family.make_context(...) "
                f"or domain.family.contexts()); item {i} is {c!r} ({type(c).__name__})"
            )
    foreign = [c.id for c in contexts if c.domain != domain.family.domain]
    if foreign:
        raise ValueError(f"{owner}: contexts {foreign} do not belong to domain {domain.name}")
    return contexts


def derive_seed(*parts: int | str) -> int:
    """A 31-bit seed derived deterministically from integers and strings (stable across runs)."""
    words = []
    for p in parts:
        if isinstance(p, str):
            words.append(zlib.crc32(p.encode()))
            continue
        # No int() on anything else: it would silently turn 1.5 or True into seed 1.
        if isinstance(p, bool) or not isinstance(p, int | np.integer):
            raise TypeError(f"derive_seed: parts must be ints or strings, got {p!r}")
        if p < 0:
            raise ValueError(f"derive_seed: integer parts must be >= 0, got {p}")
        words.append(int(p))
    return int(np.random.SeedSequence(words).generate_state(1)[0] & 0x7FFFFFFF)


# --------------------------------------------------------------------------------------------
# Gates


@dataclass(frozen=True, kw_only=True)
class DetectorGate:
    """The paper's uncertainty gate."""

    detector: DetectorConfig
    protocol: Literal["paper", "thakur2019-code"] = "paper"
    """``"paper"``: restart the episode in the same context after a request (Algorithm 1);
    ``"thakur2019-code"``: one probe episode per context, no restart (the original code)."""
    max_requests_per_context: int = 3
    """Paper protocol only: cap on requests at one position, so a context the policy never
    becomes confident on cannot loop forever."""

    def __post_init__(self) -> None:
        if not isinstance(self.detector, DetectorConfig):
            raise TypeError(
                f"DetectorGate: detector must be a DetectorConfig, got "
                f"{type(self.detector).__name__}"
            )
        if not isinstance(self.protocol, str) or self.protocol not in ("paper", "thakur2019-code"):
            raise ValueError(
                f"DetectorGate: protocol must be 'paper' or 'thakur2019-code', got "
                f"{self.protocol!r}"
            )
        check_int(
            "DetectorGate", "max_requests_per_context", self.max_requests_per_context, minimum=1
        )
        if self.protocol == "thakur2019-code" and self.detector.omega_rule != "max":
            raise ValueError(
                "DetectorGate: protocol 'thakur2019-code' is the original code's protocol, whose "
                "Omega is the max over the trained contexts; pass DetectorConfig(omega_rule='max') "
                f"(got omega_rule={self.detector.omega_rule!r}), or build the gate with "
                "DetectorGate.thakur2019_code(c=..., m=..., t_start=...)"
            )

    @classmethod
    def thakur2019_code(cls, *, c: float = 1.5, m: int = 50, t_start: int = 1) -> DetectorGate:
        """The original code's gate: one probe per context, no restart, Omega = max.

        The defaults are :class:`~lfd.detector.DetectorConfig`'s (the original ``Detector``
        class's c = 1.5, m = 50). The original's MuJoCo runs used ``t_start = 200`` of 1000-step
        episodes and, for its proof of concept, c = 7 (HalfCheetah) or 20 (Swimmer) with m = 200.
        """
        return cls(
            detector=DetectorConfig(c=c, m=m, t_start=t_start, omega_rule="max"),
            protocol="thakur2019-code",
        )

    @property
    def name(self) -> str:
        return "active"


@dataclass(frozen=True, kw_only=True)
class AlwaysGate:
    """The naive learner: request demonstrations on every context of the sequence."""

    @property
    def name(self) -> str:
        return "naive"


@dataclass(frozen=True, kw_only=True)
class ScheduleGate:
    """Request at the given sequence positions only.

    ``positions`` must include 0 (the first context is always trained, by every learner; the
    first request there is that one). A position listed ``k`` times gets ``k`` requests in a row,
    as the paper protocol may make several at one position, so a random-request baseline can match
    an active run's budget (:func:`matching_random_schedule`): ``positions=(0, 0, 2)`` requests
    twice at position 0 and once at 2. The positions are kept sorted.
    """

    positions: tuple[int, ...]
    label: str = "random_requests"

    def __post_init__(self) -> None:
        positions = self.positions
        if isinstance(positions, str | bytes) or not isinstance(positions, Iterable):
            raise TypeError(
                f"ScheduleGate: positions must be a tuple of sequence positions, got {positions!r}"
            )
        positions = tuple(positions)
        for p in positions:
            check_int("ScheduleGate", "positions", p, minimum=0)
        if 0 not in positions:
            raise ValueError(
                "ScheduleGate: positions must include 0: the first context is always trained, so "
                f"a schedule without 0 would make one request more than it lists; got {positions}"
            )
        if not isinstance(self.label, str):
            raise TypeError(f"ScheduleGate: label must be a string, got {self.label!r}")
        object.__setattr__(self, "positions", tuple(sorted(int(p) for p in positions)))

    @property
    def name(self) -> str:
        return self.label


@dataclass(frozen=True, kw_only=True)
class OracleGate:
    """Request when the policy's mean reward on the context is below ``fraction`` of the expert's.

    "Below a fraction" is measured so that it works for negative (cost) rewards too: the policy is
    good enough iff ``r_policy >= r_expert - (1 - fraction) * |r_expert|``, on the same seeded
    episodes.
    """

    fraction: float = 0.9
    num_episodes: int = 3

    def __post_init__(self) -> None:
        check_number("OracleGate", "fraction", self.fraction)
        if not 0 < self.fraction <= 1:
            raise ValueError(f"OracleGate: fraction must be in (0, 1], got {self.fraction}")
        check_int("OracleGate", "num_episodes", self.num_episodes, minimum=1)

    @property
    def name(self) -> str:
        return "oracle"


Gate = DetectorGate | AlwaysGate | ScheduleGate | OracleGate


def random_request_positions(
    num_requests: int, num_positions: int, *, seed: int
) -> tuple[int, ...]:
    """Sorted positions of a random-request baseline with a given budget (a :class:`ScheduleGate`).

    The first position is always requested (as every learner must); up to ``num_positions - 1``
    others are drawn uniformly without replacement from the rest. A budget beyond one request per
    position (``num_requests > num_positions``, as a paper-protocol run that requested several
    times at one position may have) requests every position once and draws the remaining
    ``num_requests - num_positions`` uniformly with replacement from all positions, 0 included.
    """
    check_int("random_request_positions", "num_requests", num_requests, minimum=1)
    check_int("random_request_positions", "num_positions", num_positions, minimum=1)
    check_seed(seed, "random_request_positions")
    rng = np.random.default_rng(seed)
    distinct = min(num_requests, num_positions)
    # Drawn first and alone, so budgets within one request per position keep their old draws.
    rest = rng.choice(np.arange(1, num_positions), size=distinct - 1, replace=False)
    extra = rng.integers(0, num_positions, size=num_requests - distinct)
    return tuple(sorted([0, *(int(p) for p in rest), *(int(p) for p in extra)]))


# --------------------------------------------------------------------------------------------
# Configuration and results


@dataclass(frozen=True, kw_only=True)
class ActiveLearnerConfig:
    """Settings shared by every learner (the gate is passed separately)."""

    window: WindowConfig
    """Temporal windows of the policy's inputs."""
    num_demos_per_request: int = 5
    """Expert episodes added per request (the original: 5)."""
    omega_num_episodes: int = 1
    """Episodes per trained context used to recompute Omega after a retraining (original: 1)."""
    retrain: Literal["scratch", "warm"] = "scratch"
    """Retrain a fresh policy on all data (the original) or continue from the current one
    (``"warm"``: the fit config must offer ``warm_start``, as :class:`inference.svi.SVIConfig`
    does). The first fit is always from scratch, and each request's ledger record says how its
    fit started."""
    num_samples: int = 25
    """Posterior draws frozen into the controller used for acting."""
    uncertainty: UncertaintyKind = "epistemic"
    """Which std feeds sigma_t: ``"epistemic"`` (the spread of the noiseless outputs across
    posterior draws, which is what the paper's Monte Carlo estimate measures) or ``"total"``
    (epistemic plus the likelihood noise)."""
    num_eval_episodes: int = 5
    """Seeded episodes per evaluation context after every request and every position (0 disables
    evaluation)."""
    horizon: int | None = None
    """Episode length (default: the domain's horizon)."""
    env_options: dict[str, Any] = field(default_factory=dict)
    """Options of the domain's envs (e.g. the sliding block's ``discretisation``), used for
    demonstrations, probes and evaluations alike."""
    demo_initial_states: str | None = None
    """Named start states for demonstrations (e.g. ``"thakur2019-grid"``, which makes every
    request add the original's 36 sliding-block episodes); ``None``: seeded random starts."""
    demo_action_noise: float = 0.0
    """Standard deviation of the Gaussian noise added to the expert's (normalised) actions while
    it demonstrates (DART, :func:`envs.demonstrations.collect_demonstrations`' ``action_noise``):
    the demonstrations then visit the states a slightly wrong learner reaches and keep the
    noise-free expert actions as labels. 0: clean demonstrations, as in the paper."""

    def __post_init__(self) -> None:
        for name in ("num_demos_per_request", "omega_num_episodes", "num_samples"):
            check_int("ActiveLearnerConfig", name, getattr(self, name), minimum=1)
        check_int("ActiveLearnerConfig", "num_eval_episodes", self.num_eval_episodes, minimum=0)
        if self.horizon is not None:
            check_int("ActiveLearnerConfig", "horizon", self.horizon, minimum=1)
        if not isinstance(self.retrain, str) or self.retrain not in ("scratch", "warm"):
            raise ValueError("ActiveLearnerConfig: retrain must be 'scratch' or 'warm'")
        if not isinstance(self.uncertainty, str) or self.uncertainty not in ("total", "epistemic"):
            raise ValueError("ActiveLearnerConfig: uncertainty must be 'total' or 'epistemic'")
        noise = self.demo_action_noise
        if isinstance(noise, bool) or not isinstance(noise, int | float):
            raise TypeError(
                f"ActiveLearnerConfig: demo_action_noise must be a number, got {noise!r}"
            )
        if not (np.isfinite(noise) and noise >= 0):
            raise ValueError(
                f"ActiveLearnerConfig: demo_action_noise must be finite and >= 0, got {noise!r}"
            )


def mean_reward_by_context(result: RolloutResult) -> dict[str, float]:
    """Mean episodic reward per context of an evaluation, in the order the contexts were given."""
    rewards = result.total_rewards
    return {
        cid: float(rewards[result.context_ids == cid].mean())
        for cid in dict.fromkeys(result.context_ids.tolist())
    }


def summed_mean_reward(result: RolloutResult) -> float:
    """Sum over contexts of the mean episodic reward (the paper's cumulative reward, Fig. 4/5)."""
    return float(sum(mean_reward_by_context(result).values()))


@dataclass
class LearnerResult:
    """What one learner run produced."""

    gate: str
    sequence: list[str]
    ledger: Ledger
    omegas: list[float]
    """Omega after every retraining."""
    evaluations: list[tuple[int, int, RolloutResult]]
    """``(position, num_requests_so_far, evaluation)`` after every request and after every
    position, one entry per distinct ``(position, num_requests_so_far)``: a position that ends with
    a request is not evaluated twice, and a position without a request repeats the previous
    evaluation (the policy and the seeds are the same, so rolling out again would give the same
    result). Every evaluation uses the same seeded episodes."""
    policy: PredictivePolicy | None
    trained_contexts: list[str]

    def evaluation_after_requests(self, num_requests: int) -> RolloutResult:
        """The evaluation of the policy right after its ``num_requests``-th request."""
        for _, n, evaluation in self.evaluations:
            if n == num_requests:
                return evaluation
        raise ValueError(
            f"{self.gate}: no evaluation after {num_requests} requests (the run made "
            f"{self.ledger.num_requests}; evaluations are off when num_eval_episodes is 0)"
        )

    def evaluation_after_position(self, position: int) -> RolloutResult:
        """The evaluation of the policy at the end of ``position`` in the sequence."""
        found = [evaluation for p, _, evaluation in self.evaluations if p == position]
        if not found:
            raise ValueError(
                f"{self.gate}: no evaluation at position {position} (the sequence has "
                f"{len(self.sequence)}; evaluations are off when num_eval_episodes is 0)"
            )
        return found[-1]


def matching_random_schedule(result: LearnerResult, *, seed: int) -> ScheduleGate:
    """The random-request baseline with the budget of ``result``'s run.

    A :class:`ScheduleGate` making as many requests as the run did (its first one at position 0,
    the rest at random positions of the same sequence, see :func:`random_request_positions`), to
    be run on the same sequence.
    """
    if not isinstance(result, LearnerResult):
        raise TypeError(
            f"matching_random_schedule: result must be a LearnerResult, got {type(result).__name__}"
        )
    positions = random_request_positions(
        result.ledger.num_requests, len(result.sequence), seed=seed
    )
    return ScheduleGate(positions=positions)


# --------------------------------------------------------------------------------------------
# Acting and evaluating


def make_policy_fn(
    controller: Controller, uncertainty: UncertaintyKind = "total"
) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Adapt a policy's controller to the plain callable the env rollouts take.

    The callable maps `B x D` windows (NumPy) to actions (the predictive mean) and the per-dim
    std of the chosen kind, both `B x A` float64.
    """

    def act(windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            pd = controller(torch.from_numpy(np.asarray(windows, dtype=np.float64)))
        std = pd.std if uncertainty == "total" else pd.epistemic_std
        if std is None:
            raise ValueError("the policy's controller reports no epistemic_std")
        return pd.mean.double().numpy(), std.double().numpy()

    return act


def evaluate_policy(
    domain: Domain,
    policy_fn: Callable[[np.ndarray], Any],
    contexts: Sequence[Context],
    *,
    num_episodes: int,
    seed: int,
    window: WindowConfig,
    horizon: int | None = None,
    env_options: dict[str, Any] | None = None,
) -> RolloutResult:
    """Run ``num_episodes`` seeded episodes per context, all in one batch.

    The result's ``total_rewards`` are the paper's r_d and ``uncertainty_sums`` its sigma_d;
    ``uncertainty`` holds the per-step traces for offline replay.
    """
    return rollout(
        domain,
        list(contexts),
        policy_fn,
        num_episodes=num_episodes,
        seed=seed,
        window=window,
        horizon=horizon,
        env_options=env_options,
    )


def evaluate_random_actions(
    domain: Domain,
    contexts: Sequence[Context],
    *,
    num_episodes: int,
    seed: int,
    window: WindowConfig,
    horizon: int | None = None,
    env_options: dict[str, Any] | None = None,
) -> RolloutResult:
    """The paper's "random" baseline: uniform random actions in the env's action space."""
    env = domain.make_env(contexts[0], **(env_options or {}))
    low, high = env.action_space.low, env.action_space.high
    env.close()
    rng = np.random.default_rng(seed)

    def act(windows: np.ndarray) -> np.ndarray:
        return rng.uniform(low, high, size=(windows.shape[0], low.shape[0]))

    return evaluate_policy(
        domain,
        act,
        contexts,
        num_episodes=num_episodes,
        seed=seed,
        window=window,
        horizon=horizon,
        env_options=env_options,
    )


# --------------------------------------------------------------------------------------------
# The learner loop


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
            listed contexts of the domain, ``domain.family.contexts()``, as issue 5 asks). Those
            are 100 masses for the sliding block (1..100, 20-step episodes: cheap), 7 tip weights
            for the Furuta pendulum (400 steps), and 20 contexts each for HalfCheetah and Swimmer
            (1000 steps: at the ~3 HalfCheetah episodes/s measured with BBB in the loop, one
            evaluation of 20 x ``num_eval_episodes`` episodes takes about 30 s at the default 5,
            and a run makes one per position and per request). The original code validated on
            the MuJoCo contexts 0..9 only (``domain.family.contexts()[:10]``).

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
    if not isinstance(gate, DetectorGate | AlwaysGate | ScheduleGate | OracleGate):
        raise TypeError(f"run_learner: unknown gate {type(gate).__name__}")
    if config.retrain == "warm" and not (
        is_dataclass(fit_config) and "warm_start" in {f.name for f in fields(fit_config)}
    ):
        raise ValueError(
            "run_learner: retrain='warm' needs a fit config with a warm_start field (e.g. "
            f"inference.svi.SVIConfig), got {type(fit_config).__name__}"
        )
    run = _LearnerRun(domain, gate, make_policy, fit_config, config, seed, eval_contexts)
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
    )


class _LearnerRun:
    """The mutable state of one learner run and the steps of the loop."""

    def __init__(self, domain, gate, make_policy, fit_config, config, seed, eval_contexts) -> None:
        self.domain: Domain = domain
        self.gate: Gate = gate
        self.make_policy = make_policy
        self.fit_config = fit_config
        self.config: ActiveLearnerConfig = config
        self.seed: int = seed
        self.detector_config = gate.detector if isinstance(gate, DetectorGate) else None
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
            if isinstance(gate, DetectorGate) and gate.protocol == "paper":
                # Omega = 0 stands for a detector firing here, and Algorithm 1 restarts the
                # episode in the same context after every retraining, the first one included.
                self.probe_with_detector(position, context, attempt=1)
            elif isinstance(gate, ScheduleGate):
                # The first request is one of the schedule's requests at position 0.
                self.visit_with_schedule(position, context, attempt=1)
        elif isinstance(gate, DetectorGate):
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
                **fields,
            )
        )

    def probe_with_detector(self, position: int, context: Context, attempt: int = 0) -> None:
        """Probe with the detector; request (and, paper protocol, restart) when it fires.

        ``attempt`` numbers the first probe made here (1 for the restart after the unconditional
        first training).
        """
        gate = self.gate
        assert isinstance(gate, DetectorGate)
        while True:
            detector = UncertaintyDetector(gate.detector, omega=self.omega)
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
        fit(self.policy, inputs, targets, config=fit_config, seed=fit_seed, progress=False)
        fit_time = time.perf_counter() - start
        omega_before = self.omega
        self.omega = self.recompute_omega()
        self.omegas.append(self.omega)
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
