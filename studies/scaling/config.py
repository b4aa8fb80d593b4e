"""The scaling study's config: one section per domain, the tuning budget, and the profiles.

A domain's section (:class:`ScalingDomainSettings`) says which window sizes ``k`` and
demonstration sizes ``n`` it is studied at, where it is trained and evaluated, and each family's
training budget. The budget fields carry the names of
:class:`studies.uncertainty_reward.config.DomainSettings`, so that study's
:func:`~studies.uncertainty_reward.trial.make_policy` builds every family here too (one place
decides what "the sparse GP with this budget" is). Each domain has its own subclass that only
changes the defaults, so ``--set furuta.bnn_epochs=30`` keeps every other Furuta default.
"""

from __future__ import annotations

import math

from checks import check_choice, check_int, check_number
from studies.budgets import paper_budgets
from studies.config import study_config

__all__ = [
    "DOMAINS",
    "DOMAIN_SECTIONS",
    "FAMILIES",
    "GP_FAMILIES",
    "KERNELS",
    "PROFILES",
    "FurutaSettings",
    "HalfCheetahSettings",
    "ScalingConfig",
    "ScalingDomainSettings",
    "SlidingBlockSettings",
    "SwimmerSettings",
]

FAMILIES = ("exact_gp", "sparse_gp", "bbb", "thakur2019", "mc_dropout", "deep_ensemble")
"""Policy families: the exact GP (the sparse GP above ``exact_gp_max_points`` windows), the sparse
GP, paper-intended BBB, the original code's 25-member preset, MC-dropout and a deep ensemble."""

GP_FAMILIES = ("exact_gp", "sparse_gp")
"""The families whose tuning candidates are kernels (the others' are learning rates)."""

KERNELS = ("rbf", "matern12", "matern32", "matern52")
"""Kernels a GP candidate may use (``models.gp.config.KernelName``)."""

DOMAINS = ("SlidingBlock", "Furuta", "HalfCheetah", "Swimmer")
DOMAIN_SECTIONS = {
    "SlidingBlock": "sliding_block",
    "Furuta": "furuta",
    "HalfCheetah": "half_cheetah",
    "Swimmer": "swimmer",
}
"""Each domain's config section."""


@study_config
class ScalingDomainSettings:
    """How one domain is studied (each domain's subclass sets its own defaults)."""

    families: tuple[str, ...] = FAMILIES
    """Policy families fitted at every ``k`` and ``n`` (an axis): ``exact_gp``, ``sparse_gp``,
    ``bbb``, ``thakur2019``, ``mc_dropout``, ``deep_ensemble``."""

    windows: tuple[int, ...] = (1, 2, 5, 10)
    """Window sizes ``k`` (an axis); the input dimension is ``(k - 1) (O + A + 1) + O``."""

    num_windows: tuple[int, ...] = (200, 2000)
    """Training-set sizes ``n`` in windows (an axis): a seeded subset of the windows of
    ``max(min_demo_episodes, ceil(n / horizon))`` expert episodes of the training context, the
    same subset for every family and window size of a seed."""

    train_label: str = "0"
    """Label of the listed context the demonstrations come from (the domain's nominal one)."""

    eval_labels: tuple[str, ...] = ()
    """Listed contexts the policy is scored on; empty: every listed context."""

    context_parameter: str = ""
    """The context parameter the report's Fig. 2-style plot puts on its x-axis (``mass``);
    empty: the contexts' labels in order."""

    horizon: int = 0
    """Episode length in steps; 0: the domain's own."""

    demo_action_noise: float = 0.0
    """DART noise on the executed expert action of every expert episode here (training,
    validation and held-out test alike; the labels stay the expert's clean actions)."""

    min_demo_episodes: int = 5
    """Fewest demonstration episodes a training set is drawn from (so that a small ``n`` on a
    long-horizon domain still covers several start states)."""

    num_validation_episodes: int = 3
    """Expert episodes of the training context, apart from the demonstrations and the test
    episodes, on which each family's tuning candidates are compared."""

    num_test_episodes: int = 3
    """Held-out expert episodes per evaluation context, scored window by window."""

    num_eval_episodes: int = 3
    """Episodes per evaluation context the fitted policy acts in (its predictive mean), beside
    the context's expert on the same start states."""

    max_heldout_windows: int = 200
    """Held-out windows per evaluation context scored (a seeded subset, the same for every family
    of a seed, when the test episodes hold more)."""

    max_visited_states: int = 200
    """Visited states per evaluation context scored against the expert (a seeded subset when the
    episodes visited more)."""

    num_samples: int = 25
    """Posterior draws ``S`` frozen in the controller (the original's 25)."""

    hidden_sizes: tuple[int, ...] = (50, 50)
    """Hidden layers of BBB, MC-dropout and the deep ensemble (thakur2019 keeps 90-30-10)."""

    bnn_epochs: int = 150
    """SVI epochs of BBB and MC-dropout."""

    bnn_steps: int = 0
    """A fixed number of Adam steps for BBB and MC-dropout instead of ``bnn_epochs`` (0: epochs,
    whose steps grow with the data). The reproduction's budget: the same steps at any data size,
    shown converged by the report's loss curves."""

    bnn_batch_size: int = 128
    """SVI minibatch size of BBB and MC-dropout."""

    bnn_learning_rate: float = 1e-2
    """Initial Adam step size of BBB and MC-dropout (times the candidate's factor)."""

    bnn_final_learning_rate: float = 1e-2
    """Adam step size at the end of the fit (times the candidate's factor)."""

    thakur2019_epochs: int = 50
    """Epochs of the thakur2019 preset (20 minibatches each; its step size 1e-3 times the
    candidate's factor)."""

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
    """Adam step size of the deep ensemble (times the candidate's factor)."""

    exact_gp_steps: int = 30
    """L-BFGS iterations of the exact GP's marginal likelihood (Cholesky solver, pinned)."""

    exact_gp_max_points: int = 2000
    """The rule for the exact GP: it is fitted exactly up to this many windows; above it the
    ``exact_gp`` family fits the sparse GP instead (an exact GP's Cholesky is cubic in ``n``:
    2,000 windows take tens of seconds per fit, 20,000 would take hours and 3 GB per output).
    The tables' ``model`` column says which ran."""

    sparse_gp_inducing: int = 64
    """Inducing points of the sparse GP (capped at ``n``)."""

    sparse_gp_steps: int = 200
    """Adam steps of the sparse GP's minibatch ELBO."""

    sparse_gp_batch_size: int = 256
    """Minibatch size of the sparse GP."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        for name, values, choices in (
            ("families", self.families, FAMILIES),
            ("windows", self.windows, None),
            ("num_windows", self.num_windows, None),
        ):
            if not values:
                raise ValueError(f"{owner}: {name} must not be empty")
            if len(set(values)) != len(values):
                raise ValueError(f"{owner}: {name} must not repeat, got {list(values)}")
            for value in values:
                if choices is None:
                    check_int(owner, name, value, minimum=1)
                else:
                    check_choice(owner, name, value, choices)
        if not self.train_label:
            raise ValueError(f"{owner}: train_label must name a listed context")
        if len(set(self.eval_labels)) != len(self.eval_labels):
            raise ValueError(f"{owner}: eval_labels must not repeat")
        check_number(owner, "demo_action_noise", self.demo_action_noise, minimum=0.0)
        for name, minimum in (
            ("horizon", 0),
            ("min_demo_episodes", 1),
            ("num_validation_episodes", 1),
            ("num_test_episodes", 1),
            ("num_eval_episodes", 1),
            ("max_heldout_windows", 1),
            ("max_visited_states", 1),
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
        ):
            check_int(owner, name, getattr(self, name), minimum=minimum)
        for size in self.hidden_sizes:
            check_int(owner, "hidden_sizes", size, minimum=1)
        for name in ("bnn_learning_rate", "bnn_final_learning_rate", "ensemble_learning_rate"):
            check_number(owner, name, getattr(self, name), positive=True)


@study_config
class SlidingBlockSettings(ScalingDomainSettings):
    """The sliding block (the paper's Fig. 2 top): trained on mass 65 (the original's), scored on
    masses from 2 to 100; input dimensions 2, 6, 18 and 38 at k = 1, 2, 5, 10."""

    train_label: str = "65"
    eval_labels: tuple[str, ...] = ("2", "5", "10", "20", "35", "50", "65", "80", "100")
    context_parameter: str = "mass"


@study_config
class FurutaSettings(ScalingDomainSettings):
    """The Furuta pendulum: trained on the 35 g tip with DART demonstrations (clean ones do not
    swing up: see ``studies.uncertainty_reward.config.FurutaSettings``), scored on every listed
    tip mass; its network and budgets as the uncertainty study's."""

    train_label: str = "3"
    context_parameter: str = "tip_mass"
    demo_action_noise: float = 0.2
    num_test_episodes: int = 2
    num_eval_episodes: int = 2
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


@study_config
class MujocoSettings(ScalingDomainSettings):
    """What HalfCheetah and Swimmer share: k in 1, 2, 5 (the issue's), trained on the stock
    context 0, scored on contexts 0..9 (those with committed experts), small DART noise, the
    original's 90-30-10 network and the uncertainty study's budgets."""

    windows: tuple[int, ...] = (1, 2, 5)
    train_label: str = "0"
    eval_labels: tuple[str, ...] = ("0", "1", "2", "3", "4", "5", "6", "7", "8", "9")
    demo_action_noise: float = 0.1
    num_test_episodes: int = 2
    num_eval_episodes: int = 2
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


@study_config
class HalfCheetahSettings(MujocoSettings):
    """HalfCheetah (17 observations, 6 actions): as :class:`MujocoSettings`."""


@study_config
class SwimmerSettings(MujocoSettings):
    """Swimmer (8 observations, 2 actions; the paper's Fig. 2 bottom): as
    :class:`MujocoSettings`."""


@study_config
class ScalingConfig:
    """Configuration of the scaling study (every field takes ``--set``)."""

    seed: int = 0
    """Run seed; every trial's seed derives from it and the trial's key."""

    num_seeds: int = 3
    """Seeds per domain, k, n and family (an axis). A seed fixes the demonstrations, the
    validation and test episodes and the evaluation start states (shared by all families)."""

    domains: tuple[str, ...] = ("SlidingBlock", "Furuta")
    """Domains studied (an axis): ``SlidingBlock``, ``Furuta``, ``HalfCheetah``, ``Swimmer``."""

    sliding_block: SlidingBlockSettings = SlidingBlockSettings()
    """The sliding block's section."""

    furuta: FurutaSettings = FurutaSettings()
    """The Furuta pendulum's section."""

    half_cheetah: HalfCheetahSettings = HalfCheetahSettings()
    """HalfCheetah's section."""

    swimmer: SwimmerSettings = SwimmerSettings()
    """Swimmer's section."""

    learning_rate_factors: tuple[float, ...] = (1.0, 0.3)
    """The neural families' tuning candidates: factors on the section's learning rate (one fit
    per factor). As many as ``gp_kernels``: every family tries the same number of settings."""

    gp_kernels: tuple[str, ...] = ("rbf", "matern52")
    """The GP families' tuning candidates: kernels (their hyperparameters are then fitted by the
    marginal likelihood or the ELBO)."""

    selection_metric: str = "mse"
    """What picks a family's candidate on the validation episodes: ``mse`` of the predictive mean
    against the expert's action (the paper's error) or the Gaussian ``nll``."""

    predictive_draws: int = 100
    """Posterior-predictive draws per scored window (NLL uses the mean and std, CRPS the draws)."""

    latency_batch_size: int = 64
    """Rows of the batched controller step whose latency is measured (parallel episodes)."""

    latency_repeats: int = 30
    """Timed controller steps per latency (the median is kept), after 3 untimed ones."""

    claim_gp_family: str = "exact_gp"
    """The GP of the paper's Fig. 2 claim (the gp_vs_bnn aggregate)."""

    claim_bnn_family: str = "bbb"
    """The BNN of the paper's Fig. 2 claim (Bayes-by-Backprop, as the paper)."""

    bootstrap_resamples: int = 1000
    """Bootstrap resamples (of seeds) behind every confidence interval."""

    confidence_level: float = 0.95
    """Nominal coverage of the confidence intervals."""

    def __post_init__(self) -> None:
        owner = "ScalingConfig"
        check_int(owner, "num_seeds", self.num_seeds, minimum=1)
        if not self.domains:
            raise ValueError(f"{owner}: domains must not be empty")
        for name in self.domains:
            check_choice(owner, "domains", name, DOMAINS)
        if len(set(self.domains)) != len(self.domains):
            raise ValueError(f"{owner}: domains must not repeat, got {list(self.domains)}")
        if not self.learning_rate_factors:
            raise ValueError(f"{owner}: learning_rate_factors must not be empty")
        for factor in self.learning_rate_factors:
            check_number(owner, "learning_rate_factors", factor, positive=True)
        for kernel in self.gp_kernels:
            check_choice(owner, "gp_kernels", kernel, KERNELS)
        if len(self.gp_kernels) != len(self.learning_rate_factors):
            # The fairness rule of the issue: the same small budget of settings for every family.
            raise ValueError(
                f"{owner}: gp_kernels ({len(self.gp_kernels)}) and learning_rate_factors "
                f"({len(self.learning_rate_factors)}) must hold as many candidates"
            )
        check_choice(owner, "selection_metric", self.selection_metric, ("mse", "nll"))
        for name, minimum in (
            ("predictive_draws", 2),
            ("latency_batch_size", 1),
            ("latency_repeats", 1),
            ("bootstrap_resamples", 10),
        ):
            check_int(owner, name, getattr(self, name), minimum=minimum)
        check_choice(owner, "claim_gp_family", self.claim_gp_family, GP_FAMILIES)
        bnns = tuple(f for f in FAMILIES if f not in GP_FAMILIES)
        check_choice(owner, "claim_bnn_family", self.claim_bnn_family, bnns)
        level = check_number(owner, "confidence_level", self.confidence_level)
        if not 0.5 <= level < 1 or math.isnan(level):
            raise ValueError(f"{owner}: confidence_level must be in [0.5, 1), got {level}")

    @property
    def num_candidates(self) -> int:
        """Settings every family tries (its tuning budget)."""
        return len(self.learning_rate_factors)

    def section(self, domain: str) -> ScalingDomainSettings:
        """The settings section of ``domain``."""
        return getattr(self, DOMAIN_SECTIONS[domain])


PROFILES: dict[str, dict] = {
    # Seconds, for the tests: what it measures is not meant to be read. The second n exceeds
    # exact_gp_max_points, so the exact GP's sparse fallback runs too.
    "smoke": {
        "num_seeds": 1,
        "domains": ["SlidingBlock"],
        "sliding_block": {
            "families": ["exact_gp", "sparse_gp", "bbb"],
            "windows": [1, 2],
            "num_windows": [60, 140],
            "eval_labels": ["10", "65", "100"],
            "min_demo_episodes": 2,
            "num_validation_episodes": 2,
            "num_test_episodes": 2,
            "num_eval_episodes": 2,
            "bnn_epochs": 15,
            "exact_gp_steps": 5,
            "exact_gp_max_points": 100,
            "sparse_gp_inducing": 16,
            "sparse_gp_steps": 20,
        },
        "predictive_draws": 30,
        "latency_repeats": 3,
        "bootstrap_resamples": 50,
    },
    # The README's run: minutes on 2 cores. The sliding block at n up to the exact GP's
    # practical 2,000; budgets a little below the uncertainty study's so that 2 candidates x 6
    # families x 3 seeds fit. The Furuta pendulum (400-step episodes: every scored state and an
    # exact GP at 2,000 windows cost most there) at k = 1, 2, 5, n up to 1,000, three of its tips.
    "default": {
        "num_seeds": 3,
        "domains": ["SlidingBlock", "Furuta"],
        "sliding_block": {
            "bnn_epochs": 60,
            "thakur2019_epochs": 25,
            "ensemble_steps": 300,
            "exact_gp_steps": 15,
            "sparse_gp_steps": 100,
        },
        "furuta": {
            "windows": [1, 2, 5],
            "num_windows": [200, 1000],
            "eval_labels": ["0", "3", "6"],
            "num_test_episodes": 1,
            "max_heldout_windows": 100,
            "max_visited_states": 100,
            "bnn_epochs": 30,
            "thakur2019_epochs": 15,
            "ensemble_steps": 300,
            "exact_gp_steps": 15,
            "sparse_gp_steps": 100,
        },
        "latency_repeats": 20,
    },
    # The grid: every domain, k in 1, 2, 5, 10 (1, 2, 5 on the MuJoCo domains), n from
    # 200 to 20,000 (the sparse GP takes over from the exact one there), 5 seeds.
    "paper": {
        "num_seeds": 5,
        "domains": list(DOMAINS),
        # The paper's Fig. 2 compares the GP with BBB, and only those two run here: the other
        # families would nearly double the study's cost (projected per family in
        # benchmarks/README.md, "The levers applied") and the reproduction would not fit its
        # 8 hours. They stay one --set away (<section>.families). At n = 20,000 the
        # exact GP's row is its sparse fallback (exact_gp_max_points). On the MuJoCo domains
        # the sparse GP takes 128 inducing points and minibatches of 256 (the uncertainty
        # study's 256 and 1,024 cost 0.27 CPU-s a step on HalfCheetah, 0.033 here:
        # python -m benchmarks.bench_convergence and benchmarks/README.md).
        **paper_budgets(
            ScalingDomainSettings,
            DOMAIN_SECTIONS.values(),
            **{
                name: {
                    "num_windows": [200, 2000, 20000],
                    "families": ["exact_gp", "bbb"],
                    **(
                        {"sparse_gp_inducing": 128, "sparse_gp_batch_size": 256}
                        if name in ("half_cheetah", "swimmer")
                        else {}
                    ),
                }
                for name in DOMAIN_SECTIONS.values()
            },
        ),
        "bootstrap_resamples": 2000,
    },
}
