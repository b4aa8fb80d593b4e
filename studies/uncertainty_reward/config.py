"""The uncertainty-versus-reward study's config: one section per domain, and the profiles.

A domain's section (:class:`DomainSettings`) says which contexts it is trained and evaluated on,
how much demonstration data and fitting each family gets, the detector's proof-of-concept
settings and how failure is defined there. Each domain has its own subclass that only changes the
defaults (:class:`SlidingBlockSettings`, :class:`FurutaSettings`, :class:`HalfCheetahSettings`,
:class:`SwimmerSettings`), so that ``--set furuta.demos_per_context=10`` keeps the Furuta
defaults of every other field. The field documentation lives on :class:`DomainSettings`.
"""

from __future__ import annotations

import math

from checks import check_choice, check_int, check_number
from studies.budgets import paper_budgets
from studies.config import study_config

__all__ = [
    "DOMAINS",
    "DOMAIN_SECTIONS",
    "FAILURE_RULES",
    "FAMILIES",
    "PROFILES",
    "SETTINGS",
    "DomainSettings",
    "FurutaSettings",
    "HalfCheetahSettings",
    "MujocoSettings",
    "SlidingBlockSettings",
    "SwimmerSettings",
    "UncertaintyRewardConfig",
]

FAMILIES = ("bbb", "thakur2019", "mc_dropout", "exact_gp", "sparse_gp", "deep_ensemble")
"""Policy families: paper-intended BBB, the original code's 25-member preset, MC-dropout, the
exact GP (replaced by the sparse GP where the data outgrow ``exact_gp_max_points``), the sparse
GP, and a deep ensemble (not in the paper)."""

SETTINGS = ("single", "set")
"""Training settings: demonstrations of one context, or of a set of contexts."""

DOMAINS = ("SlidingBlock", "Furuta", "HalfCheetah", "Swimmer")
DOMAIN_SECTIONS = {
    "SlidingBlock": "sliding_block",
    "Furuta": "furuta",
    "HalfCheetah": "half_cheetah",
    "Swimmer": "swimmer",
}
"""Each domain's config section."""

FAILURE_RULES = ("optimum_shortfall", "expert_shortfall", "no_swing_up")
"""How an episode's failure is defined (see :attr:`DomainSettings.failure`)."""


@study_config
class DomainSettings:
    """How one domain is studied (each domain's subclass sets its own defaults)."""

    families: tuple[str, ...] = FAMILIES
    """Policy families fitted on this domain, each once (an axis: adding families extends a
    run): ``bbb``, ``thakur2019``, ``mc_dropout``, ``exact_gp``, ``sparse_gp``,
    ``deep_ensemble``."""

    train_single: str = "0"
    """Label of the listed context the ``single`` setting is trained on."""

    train_set: tuple[str, ...] = ("0", "1")
    """Labels of the listed contexts the ``set`` setting is trained on (at least two)."""

    demos_per_context: int = 10
    """Demonstration episodes per training context (ignored where ``demo_initial_states`` names
    a set of start states: then one episode per start state)."""

    demo_initial_states: str = ""
    """Named start states of the demonstrations (the sliding block's ``thakur2019-grid``: the
    original's 6 x 6 grid); empty: seeded random starts."""

    demo_action_noise: float = 0.0
    """DART noise (std of Gaussian noise on the executed normalised action; the labels stay the
    expert's clean actions). 0: clean demonstrations, as in the paper."""

    eval_labels: tuple[str, ...] = ()
    """Listed contexts evaluated on; empty: every listed context."""

    filmstrip_context: str = "1"
    """Label of the untrained context whose episode the report's filmstrip shows beside one of
    ``train_single`` (seed 0's ``single`` trials; see ``UncertaintyRewardConfig.filmstrip_frames``);
    chosen as a listed context where the ``single`` policies fail."""

    continuum_parameter: str = ""
    """Context parameter swept by the dense continuum of evaluation contexts (e.g. ``mass``);
    empty: no continuum (the MuJoCo domains, whose experts exist for the listed contexts only)."""

    continuum_start: float = 0.0
    """First value of the continuum (in the parameter's SI unit)."""

    continuum_stop: float = 1.0
    """Last value of the continuum."""

    continuum_num: int = 0
    """Number of continuum values (0: no continuum)."""

    continuum_spacing: str = "linear"
    """``linear`` or ``log`` spacing of the continuum."""

    num_eval_episodes: int = 6
    """Seeded evaluation episodes per evaluation context (the same start states in every
    context, for the policy and for the context's expert)."""

    num_omega_episodes: int = 2
    """Episodes per training context from which the detector's Omega is computed (separate from
    the evaluation episodes)."""

    horizon: int = 0
    """Episode length in steps; 0: the domain's own."""

    window: int = 2
    """Temporal window size ``k`` of the policy's inputs (the paper's k = 2)."""

    num_samples: int = 25
    """Posterior draws frozen in the controller while it acts (the original's 25)."""

    hidden_sizes: tuple[int, ...] = (50, 50)
    """Hidden layers of BBB, MC-dropout and the deep ensemble (thakur2019 keeps the original's
    90-30-10)."""

    bnn_epochs: int = 150
    """SVI epochs of BBB and MC-dropout."""

    bnn_steps: int = 0
    """A fixed number of Adam steps for BBB and MC-dropout instead of ``bnn_epochs`` (0: epochs,
    whose steps grow with the data). The reproduction's budget: the same steps at any data size,
    shown converged by the report's loss curves."""

    bnn_batch_size: int = 128
    """SVI minibatch size of BBB and MC-dropout."""

    bnn_learning_rate: float = 1e-2
    """Initial Adam step size of BBB and MC-dropout."""

    bnn_final_learning_rate: float = 1e-2
    """Adam step size at the end of the fit (an exponential decay from the initial one)."""

    thakur2019_epochs: int = 50
    """Epochs of the thakur2019 preset (the original's 20 minibatches per epoch; it trained
    10001)."""

    thakur2019_steps: int = 0
    """A fixed number of Adam steps of the thakur2019 preset, on minibatches of
    ``thakur2019_batch_size`` rows, instead of ``thakur2019_epochs`` of the original's 20
    minibatches (0: epochs; both the steps and the rows per step then grow with the data)."""

    thakur2019_batch_size: int = 256
    """Rows per minibatch of the thakur2019 preset when ``thakur2019_steps`` is set."""

    ensemble_members: int = 5
    """Members of the deep ensemble."""

    ensemble_steps: int = 1000
    """Adam steps of the deep ensemble."""

    ensemble_batch_size: int = 128
    """Minibatch rows per member and step of the deep ensemble."""

    ensemble_learning_rate: float = 1e-3
    """Adam step size of the deep ensemble."""

    exact_gp_steps: int = 30
    """L-BFGS iterations of the exact GP's marginal likelihood."""

    exact_gp_max_points: int = 2000
    """Largest training set the ``exact_gp`` family fits exactly; above it the sparse GP is
    fitted instead (the table's ``model`` column says which ran)."""

    sparse_gp_inducing: int = 64
    """Inducing points of the sparse GP."""

    sparse_gp_steps: int = 200
    """Adam steps of the sparse GP's minibatch ELBO."""

    sparse_gp_batch_size: int = 256
    """Minibatch size of the sparse GP."""

    detector_c: float = 3.0
    """Detector threshold scale ``c``: it fires when the smoothed sigma_t reaches c * Omega."""

    detector_m: int = 5
    """Detector moving-average window ``m`` in steps."""

    detector_t_start: int = 3
    """No detector decision before this many steps (1-based, as the original ``Detector.py``)."""

    detector_omega_rule: str = "mean"
    """Omega over the training contexts' mean sigma_t: ``mean`` (the paper) or ``max`` (the
    original code)."""

    failure: str = "expert_shortfall"
    """Failure of an episode: ``optimum_shortfall`` (reward short of the optimum's on the same
    start by more than ``failure_fraction`` of its size: a cost above 1.5x the optimum at 0.5),
    ``expert_shortfall`` (the same against the context's expert: reward below half the expert's
    at 0.5), ``no_swing_up`` (the Furuta pendulum not balanced upright at the end)."""

    failure_fraction: float = 0.5
    """The shortfall, as a fraction of the reference's absolute reward, beyond which an episode
    failed (the shortfall rules)."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        if not self.families:
            raise ValueError(f"{owner}: families must name at least one family")
        for family in self.families:
            check_choice(owner, "families", family, FAMILIES)
        if len(set(self.families)) != len(self.families):
            raise ValueError(f"{owner}: families must not repeat, got {list(self.families)}")
        if not self.train_single:
            raise ValueError(f"{owner}: train_single must name a listed context")
        if self.filmstrip_context == self.train_single:
            raise ValueError(
                f"{owner}: filmstrip_context must be an untrained context, not train_single "
                f"{self.train_single!r}"
            )
        if len(self.train_set) < 2 or len(set(self.train_set)) != len(self.train_set):
            raise ValueError(
                f"{owner}: train_set must name at least two different contexts, got "
                f"{list(self.train_set)}"
            )
        if len(set(self.eval_labels)) != len(self.eval_labels):
            raise ValueError(f"{owner}: eval_labels must not repeat")
        check_int(owner, "demos_per_context", self.demos_per_context, minimum=1)
        check_number(owner, "demo_action_noise", self.demo_action_noise, minimum=0.0)
        check_choice(owner, "continuum_spacing", self.continuum_spacing, ("linear", "log"))
        check_int(owner, "continuum_num", self.continuum_num, minimum=0)
        check_number(owner, "continuum_start", self.continuum_start)
        check_number(owner, "continuum_stop", self.continuum_stop)
        if self.continuum_num and not self.continuum_parameter:
            raise ValueError(f"{owner}: a continuum needs continuum_parameter")
        if self.continuum_num and self.continuum_spacing == "log" and self.continuum_start <= 0:
            raise ValueError(f"{owner}: a log-spaced continuum needs continuum_start > 0")
        for name, minimum in (
            ("num_eval_episodes", 2),
            ("num_omega_episodes", 1),
            ("horizon", 0),
            ("window", 1),
            ("num_samples", 2),
            ("bnn_epochs", 1),
            ("bnn_batch_size", 1),
            ("thakur2019_epochs", 1),
            ("bnn_steps", 0),
            ("thakur2019_steps", 0),
            ("thakur2019_batch_size", 1),
            ("ensemble_members", 2),
            ("ensemble_steps", 1),
            ("ensemble_batch_size", 1),
            ("exact_gp_steps", 0),
            ("exact_gp_max_points", 1),
            ("sparse_gp_inducing", 1),
            ("sparse_gp_steps", 1),
            ("sparse_gp_batch_size", 1),
            ("detector_m", 1),
            ("detector_t_start", 1),
        ):
            check_int(owner, name, getattr(self, name), minimum=minimum)
        for size in self.hidden_sizes:
            check_int(owner, "hidden_sizes", size, minimum=1)
        for name in (
            "bnn_learning_rate",
            "bnn_final_learning_rate",
            "ensemble_learning_rate",
            "detector_c",
        ):
            check_number(owner, name, getattr(self, name), positive=True)
        check_choice(owner, "detector_omega_rule", self.detector_omega_rule, ("mean", "max"))
        check_choice(owner, "failure", self.failure, FAILURE_RULES)
        check_number(owner, "failure_fraction", self.failure_fraction, positive=True)
        if self.horizon and self.detector_t_start > self.horizon:
            raise ValueError(f"{owner}: detector_t_start must not exceed the horizon")


@study_config
class SlidingBlockSettings(DomainSettings):
    """The sliding block: trained on mass 65 (the original's README run) or on masses 10 and 90
    (the original's ``Housekeeping`` context code for two masses), evaluated on every listed
    mass 1..100 and 30 log-spaced masses between; failure is a cost above 1.5x the optimum
    (the finite-horizon LQR of the same start); the detector of the README's proof of concept
    (c = 3, m = 5, t_start = 3 of 20 steps)."""

    train_single: str = "65"
    train_set: tuple[str, ...] = ("10", "90")
    filmstrip_context: str = "4"
    demo_initial_states: str = "thakur2019-grid"
    continuum_parameter: str = "mass"
    continuum_start: float = 1.0
    continuum_stop: float = 100.0
    continuum_num: int = 30
    continuum_spacing: str = "log"
    failure: str = "optimum_shortfall"


@study_config
class FurutaSettings(DomainSettings):
    """The Furuta pendulum: trained on the 35 g tip (the middle of the listed 0..100 g) or on
    the 10 g and 70 g tips, evaluated on the listed tips and on 0..100 g in 5 g steps; DART
    demonstrations (behaviour cloning from clean ones does not swing up: README, "Furuta
    pendulum", ``python -m benchmarks.bench_furuta_transfer --train 2 --action-noise 0``);
    failure is no swing-up;
    the detector of the lfd Furuta proof of concept (c = 2, m = 10, t_start = 150 of 400)."""

    families: tuple[str, ...] = ("bbb", "deep_ensemble")
    train_single: str = "3"
    train_set: tuple[str, ...] = ("1", "5")
    filmstrip_context: str = "6"
    demos_per_context: int = 20
    demo_action_noise: float = 0.2
    continuum_parameter: str = "tip_mass"
    continuum_start: float = 0.0
    continuum_stop: float = 0.1
    continuum_num: int = 21
    num_eval_episodes: int = 4
    hidden_sizes: tuple[int, ...] = (128, 128)
    bnn_epochs: int = 60
    bnn_batch_size: int = 512
    bnn_final_learning_rate: float = 1e-3
    ensemble_steps: int = 1500
    ensemble_batch_size: int = 256
    ensemble_learning_rate: float = 3e-3
    sparse_gp_inducing: int = 128
    sparse_gp_steps: int = 500
    sparse_gp_batch_size: int = 512
    detector_c: float = 2.0
    detector_m: int = 10
    detector_t_start: int = 150
    failure: str = "no_swing_up"


@study_config
class MujocoSettings(DomainSettings):
    """What HalfCheetah and Swimmer share: evaluation on contexts 0..9 (those with committed
    experts), 5 demonstrations per context (the original's) with clean labels under small
    injected noise, the original's 90-30-10 network, failure as a return below half the expert's
    on the same start, and the original's detector window (m = 200, t_start = 200, Omega = max)."""

    train_single: str = "0"
    demos_per_context: int = 5
    demo_action_noise: float = 0.1
    eval_labels: tuple[str, ...] = ("0", "1", "2", "3", "4", "5", "6", "7", "8", "9")
    num_eval_episodes: int = 5
    hidden_sizes: tuple[int, ...] = (90, 30, 10)
    bnn_epochs: int = 100
    bnn_batch_size: int = 256
    bnn_final_learning_rate: float = 1e-3
    thakur2019_epochs: int = 100
    ensemble_steps: int = 4000
    ensemble_batch_size: int = 256
    sparse_gp_inducing: int = 256
    sparse_gp_steps: int = 1000
    sparse_gp_batch_size: int = 1024
    detector_m: int = 200
    detector_t_start: int = 200
    detector_omega_rule: str = "max"
    failure: str = "expert_shortfall"


@study_config
class HalfCheetahSettings(MujocoSettings):
    """HalfCheetah: trained on context 0 (the stock masses) or on contexts 0, 2 and 8 (stock,
    a 0.5 kg torso, a 10 kg torso with a 4.5 kg back thigh); the original's proof-of-concept
    threshold c = 7 (the rest as :class:`MujocoSettings`)."""

    train_set: tuple[str, ...] = ("0", "2", "8")
    filmstrip_context: str = "8"
    detector_c: float = 7.0


@study_config
class SwimmerSettings(MujocoSettings):
    """Swimmer: trained on context 0 (stock) or on contexts 0, 4 and 7 (stock, a 10 m torso, a
    32 kg back segment); the original's Swimmer threshold c = 20 (the rest as
    :class:`MujocoSettings`)."""

    train_set: tuple[str, ...] = ("0", "4", "7")
    filmstrip_context: str = "4"
    detector_c: float = 20.0


@study_config
class UncertaintyRewardConfig:
    """Configuration of the uncertainty-versus-reward study (every field takes ``--set``)."""

    seed: int = 0
    """Run seed; every trial's seed derives from it and the trial's key."""

    num_seeds: int = 3
    """Seeds per domain, family and setting (an axis: raising it extends a run). A seed fixes
    the demonstrations and evaluation start states (shared by all families) and the fits."""

    domains: tuple[str, ...] = ("SlidingBlock", "Furuta")
    """Domains studied (an axis): ``SlidingBlock``, ``Furuta``, ``HalfCheetah``, ``Swimmer``."""

    settings: tuple[str, ...] = SETTINGS
    """Training settings (an axis): ``single`` (one context) and ``set`` (several)."""

    sliding_block: SlidingBlockSettings = SlidingBlockSettings()
    """The sliding block's section."""

    furuta: FurutaSettings = FurutaSettings()
    """The Furuta pendulum's section."""

    half_cheetah: HalfCheetahSettings = HalfCheetahSettings()
    """HalfCheetah's section."""

    swimmer: SwimmerSettings = SwimmerSettings()
    """Swimmer's section."""

    calibration_states: int = 16
    """Visited states per evaluation context and trial at which calibration is scored."""

    calibration_draws: int = 200
    """Posterior-predictive draws per calibration state."""

    artifact_states: int = 64
    """Calibration states per trial whose draws are kept in the trial's ``.npz`` artifact."""

    artifact_draws: int = 100
    """Draws per state kept in the artifact."""

    filmstrip_frames: int = 6
    """Frames of each filmstrip (0: none). Seed 0's ``single`` trials replay one episode of the
    policy in its training context and in the section's ``filmstrip_context`` with
    ``render_mode="rgb_array"`` and keep these frames and its sigma_t trace
    (``artifacts/filmstrip.npz``), which the report shows beside the detector's threshold."""

    bootstrap_resamples: int = 1000
    """Cluster-bootstrap resamples (of contexts) behind every confidence interval."""

    confidence_level: float = 0.95
    """Nominal coverage of the confidence intervals."""

    def __post_init__(self) -> None:
        owner = "UncertaintyRewardConfig"
        check_int(owner, "num_seeds", self.num_seeds, minimum=1)
        for names, allowed, field in (
            (self.domains, DOMAINS, "domains"),
            (self.settings, SETTINGS, "settings"),
        ):
            if not names:
                raise ValueError(f"{owner}: {field} must not be empty")
            for name in names:
                check_choice(owner, field, name, allowed)
            if len(set(names)) != len(names):
                raise ValueError(f"{owner}: {field} must not repeat, got {list(names)}")
        for name, minimum in (
            ("calibration_states", 1),
            ("calibration_draws", 2),
            ("artifact_states", 0),
            ("artifact_draws", 1),
            ("filmstrip_frames", 0),
            ("bootstrap_resamples", 10),
        ):
            check_int(owner, name, getattr(self, name), minimum=minimum)
        if self.filmstrip_frames == 1:
            raise ValueError(f"{owner}: filmstrip_frames must be 0 (none) or at least 2")
        if self.artifact_draws > self.calibration_draws:
            raise ValueError(f"{owner}: artifact_draws must not exceed calibration_draws")
        level = check_number(owner, "confidence_level", self.confidence_level)
        if not 0.5 <= level < 1 or math.isnan(level):
            raise ValueError(f"{owner}: confidence_level must be in [0.5, 1), got {level}")

    def section(self, domain: str) -> DomainSettings:
        """The settings section of ``domain``."""
        return getattr(self, DOMAIN_SECTIONS[domain])


_WITHOUT_EXACT_GP = [f for f in FAMILIES if f != "exact_gp"]

PROFILES: dict[str, dict] = {
    # Tiny budgets: the tests run it; what it measures is not meant to be read.
    "smoke": {
        "num_seeds": 1,
        "domains": ["SlidingBlock", "Furuta"],
        "sliding_block": {
            "families": ["bbb", "exact_gp", "deep_ensemble"],
            "eval_labels": ["2", "10", "40", "65", "100"],
            "continuum_num": 4,
            "num_eval_episodes": 3,
            "bnn_epochs": 20,
            "ensemble_steps": 100,
            "exact_gp_steps": 5,
            # The set's 1,440 windows take the sparse-GP path of the exact_gp family.
            "exact_gp_max_points": 1000,
            "sparse_gp_inducing": 32,
            "sparse_gp_steps": 30,
        },
        "furuta": {
            "families": ["bbb"],
            "eval_labels": ["0", "3", "6"],
            "continuum_num": 3,
            "num_eval_episodes": 2,
            "demos_per_context": 2,
            "horizon": 250,
            "hidden_sizes": [16, 16],
            "bnn_epochs": 3,
        },
        "calibration_states": 4,
        "calibration_draws": 20,
        "artifact_states": 8,
        "artifact_draws": 10,
        "bootstrap_resamples": 50,
    },
    # The README's numbers: every family on both low-dimensional domains, two seeds, within the
    # main job's 5 minutes on 2 cores (three seeds took 6 min 30 s on an idle 2-core AMD EPYC:
    # 5 min 9 s of trials, 41 s of bootstrap aggregates, 37 s of report). On the Furuta pendulum
    # the exact GP is left out: its 8,000 windows (20 demonstrations of 400 steps) are beyond
    # exact_gp_max_points, so the exact_gp family would fit the sparse GP a second time; its
    # continuum is every 10 g (not 5 g) with 3 episodes per context (not 4), which halves the
    # evaluation of every trial.
    "default": {
        "num_seeds": 2,
        "domains": ["SlidingBlock", "Furuta"],
        "furuta": {
            "families": [f for f in FAMILIES if f != "exact_gp"],
            "continuum_num": 11,
            "num_eval_episodes": 3,
        },
    },
    # The reproduction (python -m studies reproduce): every domain, five seeds, and the step
    # budgets of studies.budgets (the same steps at any data size, instead of epochs). Every
    # family runs on every domain except the exact GP where its data outgrow
    # exact_gp_max_points (Furuta: 8,000 windows and more; MuJoCo: 5,000 and more): there the
    # exact_gp family would fit the sparse GP the sparse_gp family already fits, under another
    # name and seed (30 of 240 trials, about 50 CPU-minutes of sparse-GP fits and rollouts).
    "paper": {
        "num_seeds": 5,
        "domains": list(DOMAINS),
        **paper_budgets(
            DomainSettings,
            DOMAIN_SECTIONS.values(),
            furuta={"families": _WITHOUT_EXACT_GP, "num_eval_episodes": 8},
            half_cheetah={"families": _WITHOUT_EXACT_GP},
            swimmer={"families": _WITHOUT_EXACT_GP},
        ),
        "bootstrap_resamples": 2000,
    },
}
