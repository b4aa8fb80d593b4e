"""The query-efficiency study's config: one section per domain, the gates, and the profiles.

A domain's section (:class:`DomainSettings`) says which sequences are met (the proof-of-concept
sequence and random orderings of a set of contexts), which contexts are evaluated, how the
learner and its policy are set up, and each gate's settings there. Each domain has a subclass
that only changes defaults, so ``--set furuta.alphas=[0.1]`` keeps every other Furuta default.
"""

from __future__ import annotations

import math

from checks import check_choice, check_int, check_number
from studies.budgets import paper_budgets
from studies.config import study_config

__all__ = [
    "DOMAINS",
    "DOMAIN_SECTIONS",
    "GATES",
    "PROFILES",
    "PROTOCOLS",
    "DomainSettings",
    "FurutaSettings",
    "HalfCheetahSettings",
    "MujocoSettings",
    "QueryEfficiencyConfig",
    "SlidingBlockSettings",
    "SwimmerSettings",
]

DOMAINS = ("SlidingBlock", "Furuta", "HalfCheetah", "Swimmer")
DOMAIN_SECTIONS = {
    "SlidingBlock": "sliding_block",
    "Furuta": "furuta",
    "HalfCheetah": "half_cheetah",
    "Swimmer": "swimmer",
}

PROTOCOLS = ("paper", "thakur2019-code")
"""``paper``: Algorithm 1 (restart after a request) with the paper-intended BBB;
``thakur2019-code``: the original code's one probe per context, Omega = max, with its
``thakur2019`` policy (the 25-member variational ensemble). Every gate of a protocol, the
baselines included, learns with that protocol's policy, so naive and active are paired."""

GATES = (
    "detector",
    "conformal",
    "quantile",
    "naive",
    "oracle",
    "random_actions",
    "random_requests",
)
"""The gates and baselines: the paper's detector (c * Omega), the conformal gate (alpha), the
ThriftyDAgger quantile gate (target rate), naive (every context), the oracle (reward below the
expert's bar), random actions (no learning), random requests with an active run's budget."""


@study_config
class DomainSettings:
    """How one domain is studied (each domain's subclass sets its own defaults)."""

    poc_sequence: tuple[str, ...] = ("0", "1", "2")
    """Labels of the proof-of-concept sequence (similar, similar, different)."""

    ordering_contexts: tuple[str, ...] = ()
    """Labels whose random orderings are met (each seed and ordering its own permutation);
    empty: no random orderings."""

    num_orderings: int = 0
    """Random orderings per seed (an axis: raising it extends a run)."""

    eval_labels: tuple[str, ...] = ()
    """Listed contexts evaluated after every request (the paper's summed reward sums over
    them); empty: every listed context. Must hold every sequence context (a request's "needed"
    comes from the evaluation of the context it was made on)."""

    poc_c: float = 3.0
    """The detector's c on the proof-of-concept sequence."""

    poc_m: int = 5
    """The detector's moving-average window on the proof-of-concept sequence (the conformal
    and quantile gates smooth with it too)."""

    grid_c: tuple[float, ...] = ()
    """The detector's c on the random orderings, paired with ``grid_m`` (the paper's Fig. 5
    grid)."""

    grid_m: tuple[int, ...] = ()
    """The detector's m on the random orderings, one per ``grid_c``."""

    t_start: int = 3
    """No decision before this many probe steps (1-based, as the original ``Detector.py``)."""

    alphas: tuple[float, ...] = (0.05, 0.1, 0.2)
    """The conformal gate's false-alarm rates (an axis)."""

    quantile_rates: tuple[float, ...] = (0.05,)
    """The quantile gate's target rates (an axis)."""

    num_calibration_episodes: int = 20
    """The conformal gate's fresh calibration episodes per trained context after every fit
    (alpha = 0.05 needs 19 pooled episodes for a finite threshold: with fewer, the gate never
    fires)."""

    max_requests_per_context: int = 3
    """Paper protocol: requests at one position at most (a context that never becomes confident
    cannot loop for ever; the runs table lists those that hit it below the expert's level)."""

    num_false_alarm_episodes: int = 20
    """Fresh episodes per trained context on which a probing gate's final threshold is tested
    (its false-alarm rate on trained contexts)."""

    needed_fraction: float = 0.9
    """A context "needs" a request when the policy's mean evaluation reward there is below the
    expert's minus ``1 - needed_fraction`` of its size (the oracle gate's bar)."""

    num_demos_per_request: int = 5
    """Expert episodes per request (ignored where ``demo_initial_states`` names start states)."""

    demo_initial_states: str = ""
    """Named start states of every request's demonstrations (the sliding block's
    ``thakur2019-grid``); empty: seeded random starts."""

    demo_action_noise: float = 0.0
    """DART noise on the expert's executed actions while it demonstrates (labels stay clean)."""

    num_eval_episodes: int = 4
    """Seeded evaluation episodes per evaluation context after every request."""

    omega_num_episodes: int = 2
    """Episodes per trained context behind Omega after every fit."""

    num_samples: int = 25
    """Posterior draws frozen in the controller."""

    horizon: int = 0
    """Episode length; 0: the domain's own."""

    window: int = 2
    """Window size k of the policy's inputs (the paper's 2)."""

    hidden_sizes: tuple[int, ...] = (50, 50)
    """BBB hidden layers (the paper protocol's policy)."""

    bnn_epochs: int = 300
    """BBB SVI epochs per fit."""

    bnn_steps: int = 0
    """A fixed number of Adam steps for BBB and MC-dropout instead of ``bnn_epochs`` (0: epochs,
    whose steps grow with the data). The reproduction's budget: the same steps at any data size,
    shown converged by the report's loss curves."""

    bnn_batch_size: int = 128
    """BBB SVI minibatch size."""

    bnn_learning_rate: float = 1e-2
    """BBB initial Adam step size."""

    bnn_final_learning_rate: float = 1e-2
    """BBB final Adam step size (exponential decay from the initial one)."""

    thakur2019_epochs: int = 100
    """Epochs of the thakur2019 policy (the original trained 10001)."""

    thakur2019_steps: int = 0
    """A fixed number of Adam steps of the thakur2019 preset, on minibatches of
    ``thakur2019_batch_size`` rows, instead of ``thakur2019_epochs`` of the original's 20
    minibatches (0: epochs; both the steps and the rows per step then grow with the data)."""

    thakur2019_batch_size: int = 256
    """Rows per minibatch of the thakur2019 preset when ``thakur2019_steps`` is set."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        if len(self.poc_sequence) < 2:
            raise ValueError(f"{owner}: poc_sequence must list at least two contexts")
        for name in ("ordering_contexts", "eval_labels", "alphas", "quantile_rates"):
            values = getattr(self, name)
            if len(set(values)) != len(values):
                raise ValueError(f"{owner}: {name} must not repeat, got {list(values)}")
        if len(self.grid_c) != len(self.grid_m):
            raise ValueError(f"{owner}: grid_c and grid_m must pair up (equal lengths)")
        if self.num_orderings and len(self.ordering_contexts) < 2:
            raise ValueError(f"{owner}: random orderings need at least two ordering_contexts")
        if self.num_orderings and not self.grid_c:
            raise ValueError(f"{owner}: random orderings need a detector grid (grid_c, grid_m)")
        if self.eval_labels:
            ordered = self.ordering_contexts if self.num_orderings else ()
            wanted = dict.fromkeys((*self.poc_sequence, *ordered))
            missing = [x for x in wanted if x not in self.eval_labels]
            if missing:
                raise ValueError(f"{owner}: eval_labels must include the sequences' {missing}")
        for alpha in self.alphas:
            check_number(owner, "alphas", alpha, positive=True, maximum=0.99)
        for rate in self.quantile_rates:
            check_number(owner, "quantile_rates", rate, positive=True, maximum=0.99)
        for c in (self.poc_c, *self.grid_c):
            check_number(owner, "c", c, positive=True)
        for m in (self.poc_m, *self.grid_m):
            check_int(owner, "m", m, minimum=1)
        for name, minimum in (
            ("num_orderings", 0),
            ("t_start", 1),
            ("num_calibration_episodes", 1),
            ("max_requests_per_context", 1),
            ("num_false_alarm_episodes", 1),
            ("num_demos_per_request", 1),
            ("num_eval_episodes", 1),
            ("omega_num_episodes", 1),
            ("num_samples", 2),
            ("horizon", 0),
            ("window", 1),
            ("bnn_epochs", 1),
            ("bnn_batch_size", 1),
            ("thakur2019_epochs", 1),
            ("bnn_steps", 0),
            ("thakur2019_steps", 0),
            ("thakur2019_batch_size", 1),
        ):
            check_int(owner, name, getattr(self, name), minimum=minimum)
        for size in self.hidden_sizes:
            check_int(owner, "hidden_sizes", size, minimum=1)
        check_number(owner, "needed_fraction", self.needed_fraction, positive=True, maximum=1)
        check_number(owner, "demo_action_noise", self.demo_action_noise, minimum=0)
        for name in ("bnn_learning_rate", "bnn_final_learning_rate"):
            check_number(owner, name, getattr(self, name), positive=True)
        if self.horizon and self.t_start > self.horizon:
            raise ValueError(f"{owner}: t_start must not exceed the horizon")


@study_config
class SlidingBlockSettings(DomainSettings):
    """The sliding block: the lfd proof of concept (masses 60, 65, 5; c = 3, m = 5, t_start = 3
    of 20 steps; the original's 36-start grid per request; BBB 50-50 with 300 epochs), evaluated
    on nine masses from 1 to 100; random orderings of five masses."""

    poc_sequence: tuple[str, ...] = ("60", "65", "5")
    ordering_contexts: tuple[str, ...] = ("5", "20", "40", "65", "100")
    num_orderings: int = 1
    eval_labels: tuple[str, ...] = ("1", "5", "10", "20", "40", "60", "65", "80", "100")
    poc_c: float = 3.0
    poc_m: int = 5
    grid_c: tuple[float, ...] = (3.0, 2.0)
    grid_m: tuple[int, ...] = (5, 5)
    t_start: int = 3
    demo_initial_states: str = "thakur2019-grid"
    omega_num_episodes: int = 4
    num_samples: int = 50


@study_config
class FurutaSettings(DomainSettings):
    """The Furuta pendulum: the lfd proof of concept (tips 0 g, 10 g, 70 g; c = 2, m = 10,
    t_start = 150 of 400 steps; 20 DART demonstrations per request; BBB 128-128, 60 epochs),
    evaluated on all seven listed tips; random orderings of the seven tips (paper profile)."""

    poc_sequence: tuple[str, ...] = ("0", "1", "5")
    ordering_contexts: tuple[str, ...] = ("0", "1", "2", "3", "4", "5", "6")
    num_orderings: int = 0
    poc_c: float = 2.0
    poc_m: int = 10
    grid_c: tuple[float, ...] = (2.0, 1.5, 3.0)
    grid_m: tuple[int, ...] = (10, 10, 50)
    t_start: int = 150
    num_demos_per_request: int = 20
    demo_action_noise: float = 0.2
    hidden_sizes: tuple[int, ...] = (128, 128)
    bnn_epochs: int = 60
    bnn_batch_size: int = 512
    bnn_final_learning_rate: float = 1e-3


@study_config
class MujocoSettings(DomainSettings):
    """What HalfCheetah and Swimmer share: the original's settings (t_start = 200 of 1000 steps,
    5 demonstrations per request, the 90-30-10 network, evaluation on contexts 0..9), random
    orderings of contexts 0..9 with the original's (c, m) grid."""

    ordering_contexts: tuple[str, ...] = tuple(str(i) for i in range(10))
    num_orderings: int = 1
    eval_labels: tuple[str, ...] = tuple(str(i) for i in range(10))
    poc_m: int = 200
    grid_c: tuple[float, ...] = (1.7, 1.7, 1.5, 1.2, 1.2)
    grid_m: tuple[int, ...] = (200, 50, 100, 200, 50)
    t_start: int = 200
    num_demos_per_request: int = 5
    demo_action_noise: float = 0.1
    num_eval_episodes: int = 5
    hidden_sizes: tuple[int, ...] = (90, 30, 10)
    bnn_epochs: int = 100
    bnn_batch_size: int = 256
    bnn_final_learning_rate: float = 1e-3


@study_config
class HalfCheetahSettings(MujocoSettings):
    """HalfCheetah: the original's proof of concept [8, 3, 7] with c = 7, m = 200."""

    poc_sequence: tuple[str, ...] = ("8", "3", "7")
    poc_c: float = 7.0


@study_config
class SwimmerSettings(MujocoSettings):
    """Swimmer: the original's proof of concept [3, 4, 0] with c = 20, m = 200."""

    poc_sequence: tuple[str, ...] = ("3", "4", "0")
    poc_c: float = 20.0


@study_config
class QueryEfficiencyConfig:
    """Configuration of the query-efficiency study (every field takes ``--set``)."""

    seed: int = 0
    """Run seed; every trial's seed derives from it and the trial's key."""

    num_seeds: int = 5
    """Seeds per domain, protocol, gate and ordering (an axis). A seed fixes the orderings, the
    demonstrations, the fits' seeds and the evaluation starts, shared by every gate."""

    domains: tuple[str, ...] = ("SlidingBlock", "Furuta")
    """Domains studied (an axis): ``SlidingBlock``, ``Furuta``, ``HalfCheetah``, ``Swimmer``."""

    protocols: tuple[str, ...] = ("paper",)
    """Learner protocols (an axis): ``paper``, ``thakur2019-code``."""

    gates: tuple[str, ...] = GATES
    """Gates and baselines run (an axis)."""

    ordering_gates: tuple[str, ...] = ()
    """Gates and baselines run on the random orderings (empty: all of ``gates``); the
    proof-of-concept sequence runs every one of ``gates``."""

    ordering_protocols: tuple[str, ...] = ()
    """Protocols run on the random orderings (empty: all of ``protocols``)."""

    random_request_gates: tuple[str, ...] = ()
    """Probing gates whose runs each get random-request schedules with their budget (empty:
    every probing gate)."""

    random_schedules_short: int = 3
    """Random-request schedules per active run on a sequence of at most three positions (one
    random schedule often equals the active one there)."""

    random_schedules_long: int = 1
    """Random-request schedules per active run on longer orderings (the seeds give the
    spread)."""

    replay_c: tuple[float, ...] = (1.2, 1.5, 1.7, 2.0, 2.5, 3.0, 4.0, 5.0, 7.0, 10.0, 20.0)
    """c values of the offline replay grid."""

    replay_m: tuple[int, ...] = (1, 5, 10, 50, 200)
    """m values of the replay grid (values above a domain's horizon are skipped)."""

    replay_t_start: tuple[int, ...] = (1, 3, 150, 200)
    """t_start values of the replay grid (values above a domain's horizon are skipped)."""

    replay_omega_rules: tuple[str, ...] = ("mean", "max")
    """Omega rules of the replay grid."""

    confidence_level: float = 0.95
    """Nominal coverage of every interval."""

    sliding_block: SlidingBlockSettings = SlidingBlockSettings()
    """The sliding block's section."""

    furuta: FurutaSettings = FurutaSettings()
    """The Furuta pendulum's section."""

    half_cheetah: HalfCheetahSettings = HalfCheetahSettings()
    """HalfCheetah's section."""

    swimmer: SwimmerSettings = SwimmerSettings()
    """Swimmer's section."""

    def __post_init__(self) -> None:
        owner = "QueryEfficiencyConfig"
        check_int(owner, "num_seeds", self.num_seeds, minimum=2)
        for names, allowed, field in (
            (self.domains, DOMAINS, "domains"),
            (self.protocols, PROTOCOLS, "protocols"),
            (self.gates, GATES, "gates"),
            (self.replay_omega_rules, ("mean", "max"), "replay_omega_rules"),
        ):
            if not names:
                raise ValueError(f"{owner}: {field} must not be empty")
            for name in names:
                check_choice(owner, field, name, allowed)
            if len(set(names)) != len(names):
                raise ValueError(f"{owner}: {field} must not repeat, got {list(names)}")
        for field, allowed in (
            ("ordering_gates", self.gates),
            ("ordering_protocols", self.protocols),
            ("random_request_gates", ("detector", "conformal", "quantile")),
        ):
            names = getattr(self, field)
            for name in names:
                check_choice(owner, field, name, allowed)
            if len(set(names)) != len(names):
                raise ValueError(f"{owner}: {field} must not repeat, got {list(names)}")
        for name in ("random_schedules_short", "random_schedules_long"):
            check_int(owner, name, getattr(self, name), minimum=1)
        for c in self.replay_c:
            check_number(owner, "replay_c", c, positive=True)
        for name in ("replay_m", "replay_t_start"):
            for value in getattr(self, name):
                check_int(owner, name, value, minimum=1)
        level = check_number(owner, "confidence_level", self.confidence_level)
        if not 0.5 <= level < 1 or math.isnan(level):
            raise ValueError(f"{owner}: confidence_level must be in [0.5, 1), got {level}")

    def section(self, domain: str) -> DomainSettings:
        """The settings section of ``domain``."""
        return getattr(self, DOMAIN_SECTIONS[domain])


_TINY_BBB = {"hidden_sizes": [16, 16], "num_samples": 8, "num_eval_episodes": 2}

PROFILES: dict[str, dict] = {
    # Tiny budgets: the tests run it; what it measures is not meant to be read.
    "smoke": {
        "num_seeds": 2,
        "domains": ["SlidingBlock"],
        "protocols": ["paper", "thakur2019-code"],
        "random_schedules_short": 2,
        "replay_c": [2.0, 3.0],
        "replay_m": [1, 5],
        "replay_t_start": [3],
        "sliding_block": {
            **_TINY_BBB,
            "eval_labels": ["5", "20", "60", "65", "100"],
            "ordering_contexts": ["5", "20", "65"],
            "grid_c": [3.0],
            "grid_m": [5],
            "alphas": [0.2],
            "demo_initial_states": "",
            "num_demos_per_request": 3,
            "num_calibration_episodes": 5,
            "num_false_alarm_episodes": 5,
            "omega_num_episodes": 1,
            "bnn_epochs": 5,
            "thakur2019_epochs": 2,
        },
        "furuta": {
            **_TINY_BBB,
            "eval_labels": ["0", "1", "5"],
            "num_orderings": 0,
            "alphas": [0.2],
            "horizon": 160,
            "t_start": 100,
            "num_demos_per_request": 2,
            "num_calibration_episodes": 5,
            "num_false_alarm_episodes": 3,
            "omega_num_episodes": 1,
            "bnn_epochs": 2,
            "thakur2019_epochs": 1,
        },
    },
    # The README's numbers: the sliding block and the Furuta pendulum on their proof-of-concept
    # sequences, and on the sliding block one random ordering of four masses per seed (with two
    # detector settings); five seeds; the paper protocol; every gate. The thakur2019-code
    # protocol is in the smoke and paper profiles (its ensemble costs a multiple of BBB's fits).
    "default": {
        "num_seeds": 5,
        "domains": ["SlidingBlock", "Furuta"],
        "random_schedules_short": 2,
        "sliding_block": {
            "ordering_contexts": ["5", "40", "65", "100"],
            "grid_c": [3.0, 2.0],
            "grid_m": [5, 5],
        },
    },
    # The reproduction: all four domains with the original's MuJoCo settings, the paper's
    # protocol, one ordering of contexts 0..9 per seed (five, as the original's five runs) with
    # the original's grid. The thakur2019-code protocol (its 25-member ensemble refitted at
    # every request) would add about 6.5 CPU-hours (partly estimated), most of them on MuJoCo,
    # and is left out to keep the reproduction in its 8 hours (benchmarks/README.md, "The
    # levers applied"); --set protocols=[paper,thakur2019-code] brings it back.
    "paper": {
        "num_seeds": 5,
        "domains": list(DOMAINS),
        "protocols": ["paper"],
        # The random orderings (Fig. 5) run the paper's protocol with the detector's grid and
        # the baselines it is compared with; random requests are matched to the detector's runs
        # only; the conformal and quantile gates run on the proof-of-concept sequences (the
        # conformal false-alarm rate is measured there). This
        # keeps the orderings' refits, most of the profile's cost, to the runs the paper's
        # claims need (benchmarks/README.md, "The reproduction").
        "ordering_gates": ["detector", "naive", "oracle", "random_actions", "random_requests"],
        "ordering_protocols": ["paper"],
        "random_request_gates": ["detector"],
        **paper_budgets(
            DomainSettings,
            DOMAIN_SECTIONS.values(),
            sliding_block={"num_orderings": 3},
            furuta={"num_orderings": 1},
        ),
    },
}
