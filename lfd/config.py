"""The settings every learner shares (:class:`ActiveLearnerConfig`); the gate is passed apart."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from checks import check_choice, check_int, check_number
from envs.windows import WindowConfig

__all__ = ["ActiveLearnerConfig", "UncertaintyKind"]

UncertaintyKind = Literal["total", "epistemic"]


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
        check_choice("ActiveLearnerConfig", "retrain", self.retrain, ("scratch", "warm"))
        check_choice("ActiveLearnerConfig", "uncertainty", self.uncertainty, ("total", "epistemic"))
        check_number("ActiveLearnerConfig", "demo_action_noise", self.demo_action_noise, minimum=0)
