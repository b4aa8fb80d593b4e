"""Gymnasium envs of HalfCheetah and Swimmer contexts: the stock v5 envs on a context's model.

Registered as ``unsure/HalfCheetah-v5`` and ``unsure/Swimmer-v5`` (1000-step TimeLimit, as the
stock envs and the original code). The context families are in :mod:`envs.mujoco_families`.

Rendering is the stock envs' (Gymnasium's ``MujocoRenderer``). For the offscreen modes
(``"rgb_array"``, ``"depth_array"``, ``"rgbd_tuple"``) on a machine without a display, an env
built with one of them picks a headless OpenGL backend when ``MUJOCO_GL`` is unset: EGL where
``libEGL`` is found, else OSMesa (:func:`select_headless_gl`); a ``MUJOCO_GL`` already set wins.
"""

from __future__ import annotations

import ctypes.util
import logging
import os
from types import MappingProxyType
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import utils as gym_utils
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
from gymnasium.envs.mujoco.swimmer_v5 import SwimmerEnv
from gymnasium.spaces import Box

from checks import check_bool
from envs.mujoco_families import HalfCheetahContextFamily, MujocoContextFamily, SwimmerContextFamily
from envs.mujoco_models import check_physics
from envs.specs import ContextSpecMixin

__all__ = [
    "ENV_IDS",
    "HORIZON",
    "TIME_FEATURE_SCALE",
    "HalfCheetahContextEnv",
    "MujocoContextEnv",
    "SwimmerContextEnv",
    "find_headless_gl",
    "register_mujoco_envs",
    "select_headless_gl",
]

_LOG = logging.getLogger(__name__)
_OFFSCREEN_MODES = ("rgb_array", "depth_array", "rgbd_tuple")
# MuJoCo's Python bindings load these libraries for MUJOCO_GL=egl and MUJOCO_GL=osmesa.
_HEADLESS_LIBRARIES = (("egl", "EGL"), ("osmesa", "OSMesa"))


def find_headless_gl() -> str | None:
    """``"egl"`` or ``"osmesa"``, whichever library is found first, or ``None`` if neither is.

    Looked up by name rather than by opening a context: PyOpenGL binds to one platform on first
    import, so a failed EGL trial would leave OSMesa unusable in the same process.
    """
    for backend, library in _HEADLESS_LIBRARIES:
        if ctypes.util.find_library(library) is not None:
            return backend
    return None


def select_headless_gl() -> str:
    """Set ``MUJOCO_GL`` to a headless backend unless it is set; returns the backend in use.

    ``RuntimeError`` if it is unset and neither EGL nor OSMesa is installed.
    """
    backend = os.environ.get("MUJOCO_GL")
    if backend:
        return backend
    backend = find_headless_gl()
    if backend is None:
        raise RuntimeError(
            "MuJoCo offscreen rendering needs a headless OpenGL: neither libEGL nor libOSMesa was "
            "found (on Debian: apt-get install libegl1, or libosmesa6), or set MUJOCO_GL"
        )
    if backend != "egl":
        _LOG.info("libEGL not found; MuJoCo renders with MUJOCO_GL=%s (software, slower)", backend)
    os.environ["MUJOCO_GL"] = backend
    return backend


# The original PPO code appended t * 1e-3 to every observation (0 at reset).
TIME_FEATURE_SCALE = 1e-3


class MujocoContextEnv(ContextSpecMixin):
    """Context, physics mode and optional time feature on top of a stock Gymnasium MuJoCo env.

    The stock env's dynamics, rewards, reset noise and keyword arguments are unchanged; only the
    compiled model differs (built by the context family), and with ``time_feature=True`` the
    observation gets ``t * 1e-3`` appended (``t`` = steps since reset), as in the original code.
    The env's spec records the context's parameters (:class:`~envs.specs.ContextSpecMixin`).
    """

    family_class: ClassVar[type[MujocoContextFamily]]

    def __init__(
        self,
        context: Any = None,
        physics: str = "faithful",
        time_feature: bool = False,
        **kwargs: Any,
    ) -> None:
        if "xml_file" in kwargs:
            raise TypeError(
                f"{type(self).__name__}: xml_file is fixed (the model is built from the stock XML "
                "and the context); pass context= instead"
            )
        check_bool(type(self).__name__, "time_feature", time_feature)
        self.family = self.family_class()
        self.context = self.family.resolve(context)
        self.physics = check_physics(physics)
        self.time_feature = time_feature
        self._num_steps = 0
        render_mode = kwargs.get("render_mode")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"{type(self).__name__}: unknown render_mode {render_mode!r}; supported: None or "
                + ", ".join(repr(mode) for mode in self.metadata["render_modes"])
            )
        if render_mode in _OFFSCREEN_MODES:
            select_headless_gl()
        super().__init__(**kwargs)
        if time_feature:
            size = self.observation_space.shape[0] + 1
            self.observation_space = Box(low=-np.inf, high=np.inf, shape=(size,), dtype=np.float64)
        # Re-record the constructor arguments so that copies / pickles rebuild this env.
        gym_utils.EzPickle.__init__(
            self, context=self.context, physics=physics, time_feature=time_feature, **kwargs
        )

    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        model = self.family.build_model(self.context, self.physics)
        # As the stock env: only grow the offscreen framebuffer to the requested render size.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        return model, mujoco.MjData(model)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._num_steps += 1  # before the stock step, which builds the observation
        return super().step(action)

    def reset_model(self) -> np.ndarray:
        self._num_steps = 0
        return super().reset_model()

    def _get_obs(self) -> np.ndarray:
        observation = super()._get_obs()
        if self.time_feature:
            observation = np.append(observation, self._num_steps * TIME_FEATURE_SCALE)
        return observation


class HalfCheetahContextEnv(MujocoContextEnv, HalfCheetahEnv):
    """Gymnasium ``HalfCheetah-v5`` in one context (registered as ``unsure/HalfCheetah-v5``).

    Args:
        context: any form of :func:`envs.contexts.resolve_context` (a ``Context``, an index, a
            label ``"0"``..``"19"``, a mapping of masses), or ``None`` for "0".
        physics: ``"faithful"`` or ``"consistent"`` (module docstring).
        time_feature: append ``t * 1e-3`` to the observation (`O` = 18 instead of 17).
        **kwargs: the stock ``HalfCheetahEnv`` keyword arguments (except ``xml_file``).
    """

    family_class = HalfCheetahContextFamily


class SwimmerContextEnv(MujocoContextEnv, SwimmerEnv):
    """Gymnasium ``Swimmer-v5`` in one context (registered as ``unsure/Swimmer-v5``).

    Args:
        context: any form of :func:`envs.contexts.resolve_context` (a ``Context``, an index, a
            label ``"0"``..``"19"``, a mapping of lengths and masses), or ``None`` for "0".
        physics: ``"faithful"`` or ``"consistent"`` (module docstring).
        time_feature: append ``t * 1e-3`` to the observation (`O` = 9 instead of 8).
        **kwargs: the stock ``SwimmerEnv`` keyword arguments (except ``xml_file``).
    """

    family_class = SwimmerContextFamily


ENV_IDS = MappingProxyType({"HalfCheetah": "unsure/HalfCheetah-v5", "Swimmer": "unsure/Swimmer-v5"})
_ENTRY_POINTS = {
    "HalfCheetah": "envs.mujoco_envs:HalfCheetahContextEnv",
    "Swimmer": "envs.mujoco_envs:SwimmerContextEnv",
}
HORIZON = 1000
"""The stock (and the original's) TimeLimit of both envs."""


def register_mujoco_envs() -> None:
    """Register ``unsure/HalfCheetah-v5`` and ``unsure/Swimmer-v5`` (idempotent)."""
    for name, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=_ENTRY_POINTS[name], max_episode_steps=HORIZON)


register_mujoco_envs()
