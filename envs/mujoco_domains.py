"""The HalfCheetah and Swimmer domains (registered as ``"HalfCheetah"`` and ``"Swimmer"``).

Experts (:meth:`MujocoDomain.make_expert`) are committed for contexts 0..9, trained in the
faithful physics mode (``envs/experts``, ``scripts/train_experts.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from checks import check_bool, check_int
from envs.contexts import Context
from envs.domains import DomainBase, register_domain
from envs.experts import MlpExpert, find_expert_path, load_expert
from envs.mujoco_batched import MujocoBatchedEnv
from envs.mujoco_envs import (
    ENV_IDS,
    HORIZON,
    HalfCheetahContextEnv,
    MujocoContextEnv,
    SwimmerContextEnv,
)
from envs.mujoco_families import HalfCheetahContextFamily, SwimmerContextFamily
from envs.mujoco_models import check_physics

__all__ = ["HalfCheetahDomain", "MujocoConfig", "MujocoDomain", "SwimmerDomain"]


@dataclass(frozen=True, kw_only=True)
class MujocoConfig:
    """Options of a MuJoCo domain (the stock env's own keyword arguments pass through as well)."""

    physics: str = "faithful"
    """``"faithful"`` or ``"consistent"`` (:mod:`envs.mujoco_models`)."""
    time_feature: bool = False
    """Append ``t * 1e-3`` to the observation, as the original PPO code did."""
    horizon: int = HORIZON
    """Episode length in steps (the TimeLimit of ``make_env``, the batched env's truncation)."""

    def __post_init__(self) -> None:
        check_physics(self.physics)
        check_bool("MujocoConfig", "time_feature", self.time_feature)
        check_int("MujocoConfig", "horizon", self.horizon, minimum=1)


class MujocoDomain(DomainBase):
    """A MuJoCo context domain (HalfCheetah or Swimmer); build it with :func:`get_domain`.

    Args:
        **options: :class:`MujocoConfig` fields (``physics``, ``time_feature``, ``horizon``);
            the ``make_*`` methods also take the stock env's keyword arguments.

    Attributes:
        name: ``"HalfCheetah"`` or ``"Swimmer"``.
        env_id: the registered Gymnasium id.
        family: the context family.
        observation_dim: `O` (17 / 8, plus one with the time feature).
        action_dim: `A` (6 / 2).
        horizon: episode length (1000 by default).
        physics: default physics mode of the envs it makes.
        time_feature: whether its envs append the time feature by default.
    """

    config_class = MujocoConfig
    passes_env_kwargs = True
    env_class: ClassVar[type[MujocoContextEnv]]
    base_observation_dim: ClassVar[int]

    @property
    def observation_dim(self) -> int:
        """`O` with this domain's options."""
        return self.base_observation_dim + int(self.config.time_feature)

    @property
    def physics(self) -> str:
        """The default physics mode of the envs, batched envs and experts it makes."""
        return self.config.physics

    @property
    def time_feature(self) -> bool:
        """Whether its envs append the time feature by default."""
        return self.config.time_feature

    def _env_kwargs(self, config: MujocoConfig) -> dict[str, Any]:
        return {
            "max_episode_steps": config.horizon,
            "physics": config.physics,
            "time_feature": config.time_feature,
        }

    def _make_batched_env(
        self, contexts: list[Context], config: MujocoConfig, **env_kwargs: Any
    ) -> MujocoBatchedEnv:
        return MujocoBatchedEnv(
            self.env_class,
            contexts,
            horizon=config.horizon,
            physics=config.physics,
            time_feature=config.time_feature,
            **env_kwargs,
        )

    def _make_expert(
        self,
        context: Context,
        config: MujocoConfig,
        *,
        stochastic: bool = False,
        seed: int | None = None,
        action_std: float | Sequence[float] | None = None,
        clip_actions: bool = True,
        allow_physics_mismatch: bool = False,
        **env_kwargs: Any,
    ) -> MlpExpert:
        """The committed expert of ``context`` (see :func:`envs.experts.load_expert`).

        Args:
            context: the resolved context.
            config: the domain's options with the call's overrides: ``physics`` and
                ``time_feature`` are honoured (the expert drops the time-feature column).
            stochastic: sample Gaussian actions (seeded by ``seed``) instead of the mean.
            seed: seed of the sampling generator (stochastic only).
            action_std: noise std overriding the learned one (needed for ARS experts).
            clip_actions: clip actions to ``[-1, 1]`` (SB3's convention).
            allow_physics_mismatch: use an expert trained in the other physics mode even where
                the two modes differ for this context (they agree on the default and
                length-only contexts).
            **env_kwargs: the stock env's keyword arguments, accepted so that one set of options
                serves both :meth:`make_env` and this; they do not concern the expert.

        Raises:
            ValueError: no committed expert for ``context`` (experts exist for contexts 0..9).
        """
        expert = load_expert(
            find_expert_path(self.name, context),
            stochastic=stochastic,
            seed=seed,
            action_std=action_std,
            clip_actions=clip_actions,
            time_feature=config.time_feature,
        )
        if (
            expert.physics != config.physics
            and self.family.has_mass_overrides(context)
            and not allow_physics_mismatch
        ):
            raise ValueError(
                f"the expert of {context} was trained in {expert.physics!r} physics but the envs "
                f"use {config.physics!r}, and the two differ for this context; pass "
                "allow_physics_mismatch=True to use it anyway"
            )
        return expert


class HalfCheetahDomain(MujocoDomain):
    """The HalfCheetah domain (registered as ``"HalfCheetah"``)."""

    name = "HalfCheetah"
    env_id = ENV_IDS["HalfCheetah"]
    action_dim = 6
    base_observation_dim = 17
    family_class = HalfCheetahContextFamily
    env_class = HalfCheetahContextEnv


class SwimmerDomain(MujocoDomain):
    """The Swimmer domain (registered as ``"Swimmer"``)."""

    name = "Swimmer"
    env_id = ENV_IDS["Swimmer"]
    action_dim = 2
    base_observation_dim = 8
    family_class = SwimmerContextFamily
    env_class = SwimmerContextEnv


register_domain("HalfCheetah", HalfCheetahDomain)
register_domain("Swimmer", SwimmerDomain)
