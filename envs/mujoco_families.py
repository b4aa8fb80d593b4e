"""HalfCheetah and Swimmer context families: the original code's 20 contexts each, and bounds.

The 20 contexts per domain are those of the original code (``MuJoCo/multiple_tasks.py`` of
github.com/sanjaythakur/Uncertainty-aware-Imitation-Learning-on-Multiple-Tasks-using-Bayesian-Neural-Networks):
HalfCheetah varies the torso, back-thigh, back-shin and front-thigh masses; Swimmer varies segment
lengths (as the original's ``swimmer_1..4.xml`` did) and the mid/back segment masses. Only contexts
``"0"``..``"9"`` were used in the paper's experiments; all 20 are listed.

Parameters of a context are absolute physical values (kg, m). The family fills in defaults: the
stock body masses (rounded to 4 decimals) for HalfCheetah; for Swimmer each segment length defaults
to 1 and each segment mass to the density-derived mass of the segment at its length (rounded to 4
decimals). A mass parameter equal to its (rounded) default leaves the body as the density makes it,
so the default context is the stock model (masses and inertias agree with the stock compile to
floating-point rounding, ~1e-16 relative). The models themselves are built by
:mod:`envs.mujoco_models`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from types import MappingProxyType
from typing import Any, ClassVar

import mujoco
import numpy as np

from envs.contexts import Context, ListedContextFamily
from envs.mujoco_models import HalfCheetahModelBuilder, MujocoModelBuilder, SwimmerModelBuilder

__all__ = [
    "HalfCheetahContextFamily",
    "MujocoContextFamily",
    "SwimmerContextFamily",
    "build_context_model",
]

# Defaults are stated to this many decimals in context parameters (and ids).
_DEFAULT_DECIMALS = 4


class MujocoContextFamily(ListedContextFamily):
    """Shared machinery of the MuJoCo context families (see the module docstring).

    Distance: ``distance(context, training)`` is the smallest, over the training contexts, of the
    largest absolute log-ratio ``|log(p / p_train)|`` over all physical parameters (lengths and
    masses; an L-infinity distance in log space, so a factor of 2 in any parameter is ``log 2``
    whichever direction and whichever parameter).

    Attributes:
        domain: the domain name.
        parameter_names: the parameters a context may set (sorted).
    """

    default_label = "0"
    _builder: ClassVar[MujocoModelBuilder]
    # label -> parameters that differ from the defaults, as in the original code.
    _listed_overrides: ClassVar[Mapping[str, Mapping[str, float]]]

    def _listed_params(self) -> Iterable[tuple[str, Mapping[str, float]]]:
        return self._listed_overrides.items()

    def mass_overrides(self, context: Any) -> dict[str, float]:
        """Body name -> absolute mass for the masses that differ from their defaults."""
        context = self.resolve(context)
        defaults = self.default_params(self._geometry_params(context))
        return {
            body: context[param]
            for param, body in self._builder.mass_bodies.items()
            if context[param] != defaults[param]
        }

    def has_mass_overrides(self, context: Any) -> bool:
        """Whether the two physics modes differ for this context."""
        return bool(self.mass_overrides(context))

    def build_model(self, context: Any, physics: str = "faithful") -> mujoco.MjModel:
        """The compiled model of ``context`` in the given physics mode."""
        context = self.resolve(context)
        return self._builder.build(
            self._geometry_params(context), self.mass_overrides(context), physics
        )

    def _geometry_params(self, context: Context) -> dict[str, float]:
        return {}

    def distance(self, context: Any, training: Iterable[Any]) -> float:
        """Min over ``training`` of max over parameters of ``|log(p / p_train)|`` (0 if listed)."""
        context = self.resolve(context)
        training = [self.resolve(c) for c in training]
        if not training:
            raise ValueError(f"{self.domain}: distance needs at least one training context")
        p = np.log([context[name] for name in self.parameter_names])
        return float(
            min(
                np.max(np.abs(p - np.log([t[name] for name in self.parameter_names])))
                for t in training
            )
        )


class HalfCheetahContextFamily(MujocoContextFamily):
    """HalfCheetah contexts: absolute masses (kg) of the torso, back thigh/shin and front thigh.

    Defaults are the stock model's masses (MuJoCo 4: torso 6.2502, bthigh 1.5435, bshin 1.5874,
    fthigh 1.4381 kg). Contexts 0..19 are those of the original code (module docstring).

    Bounds: each of the four masses in ``[0.05, 50]`` kg, whatever the others (the listed contexts
    span 0.2 to 10 kg). A test runs every corner of that box in both physics modes for a whole
    episode of random actions without a MuJoCo instability warning.
    """

    domain = "HalfCheetah"
    parameter_names = ("bshin_mass", "bthigh_mass", "fthigh_mass", "torso_mass")
    parameter_bounds = MappingProxyType({name: (0.05, 50.0) for name in parameter_names})
    _builder = HalfCheetahModelBuilder()
    _listed_overrides = MappingProxyType(
        {
            "0": {},
            "1": {"torso_mass": 10, "bthigh_mass": 5},
            "2": {"torso_mass": 0.5},
            "3": {"bthigh_mass": 4.5},
            "4": {"bthigh_mass": 3},
            "5": {"torso_mass": 0.8},
            "6": {"torso_mass": 0.8, "bthigh_mass": 0.5},
            "7": {"torso_mass": 0.5, "bthigh_mass": 0.5},
            "8": {"torso_mass": 10, "bthigh_mass": 4.5},
            "9": {"torso_mass": 10, "bthigh_mass": 6},
            "10": {"torso_mass": 7, "fthigh_mass": 0.4},
            "11": {"torso_mass": 0.7, "fthigh_mass": 0.7},
            "12": {"bthigh_mass": 1.0, "fthigh_mass": 0.2},
            "13": {"bthigh_mass": 4.5, "fthigh_mass": 0.7},
            "14": {"fthigh_mass": 0.3},
            "15": {"torso_mass": 7, "bshin_mass": 0.4},
            "16": {"torso_mass": 0.7, "bshin_mass": 0.7},
            "17": {"bthigh_mass": 0.7, "bshin_mass": 0.4},
            "18": {"bshin_mass": 0.4},
            "19": {"bthigh_mass": 4.5, "bshin_mass": 0.7},
        }
    )

    def default_params(self, params: Mapping[str, float]) -> dict[str, float]:
        """The stock masses with ``params`` replacing some of them."""
        defaults = {
            param: round(mass, _DEFAULT_DECIMALS)
            for param, mass in self._builder.density_masses({}).items()
        }
        return {**defaults, **params}


class SwimmerContextFamily(MujocoContextFamily):
    """Swimmer contexts: segment lengths (m) and absolute segment masses (kg).

    Lengths default to 1 (the stock capsules); a mass defaults to the density-derived mass of its
    segment at the context's length (35.6047 kg at length 1 with MuJoCo 4), so a length context
    changes mass and inertia through density, as the original's ``swimmer_1..4.xml`` did.
    Contexts 0..19 are those of the original code (module docstring).

    Bounds: each segment length in ``[0.1, 20]`` m (the listed contexts span 1 to 10 m); each
    segment mass between 0.5 and 4 times the mass of that segment at the stock density
    (1000 kg/m^3) and its length, i.e. a mean density of 500 to 4000 kg/m^3 (the listed masses
    are 0.7 to 1 times it). The mass bound is relative because what the simulation tolerates is
    the mass against the segment's size: a 10 kg segment of 20 m, or a 2,000 kg one of 0.25 m, makes
    MuJoCo's integration blow up within an episode. A test runs every corner of these bounds in
    both physics modes for a whole episode of random actions without an instability warning.
    """

    domain = "Swimmer"
    parameter_names = (
        "back_length",
        "back_mass",
        "mid_length",
        "mid_mass",
        "torso_length",
        "torso_mass",
    )
    _length_names = ("back_length", "mid_length", "torso_length")
    parameter_bounds = MappingProxyType({name: (0.1, 20.0) for name in _length_names})
    density_ratio_bounds = (0.5, 4.0)
    """A segment mass over its mass at the stock density and its length: the allowed range."""
    _builder = SwimmerModelBuilder()
    _listed_overrides = MappingProxyType(
        {
            "0": {},
            "1": {"torso_length": 1.5},
            "2": {"mid_length": 1.5},
            "3": {"torso_length": 4},
            "4": {"torso_length": 10},
            "5": {"mid_mass": 28},
            "6": {"mid_mass": 32},
            "7": {"back_mass": 32},
            "8": {"mid_mass": 25},
            "9": {"torso_length": 10, "back_mass": 32},
            "10": {"torso_length": 1.5, "mid_mass": 28},
            "11": {"torso_length": 1.5, "mid_mass": 32},
            "12": {"torso_length": 1.5, "back_mass": 32},
            "13": {"torso_length": 1.5, "mid_mass": 25},
            "14": {"torso_length": 4, "mid_mass": 28},
            "15": {"torso_length": 4, "mid_mass": 32},
            "16": {"torso_length": 4, "back_mass": 32},
            "17": {"torso_length": 4, "mid_mass": 25},
            "18": {"torso_length": 10, "mid_mass": 28},
            "19": {"torso_length": 10, "mid_mass": 25},
        }
    )

    def default_params(self, params: Mapping[str, float]) -> dict[str, float]:
        """Lengths 1 and density-derived masses at the lengths, ``params`` replacing some."""
        lengths = {name: params.get(name, 1.0) for name in self._length_names}
        masses = {
            param: round(mass, _DEFAULT_DECIMALS)
            for param, mass in self._builder.density_masses(lengths).items()
        }
        return {**lengths, **masses, **params}

    def density_masses(self, params: Mapping[str, float]) -> dict[str, float]:
        """Mass parameter -> the segment's mass at the stock density (1000 kg/m^3) and the
        lengths in ``params`` (1 where not given), unrounded."""
        lengths = {name: params.get(name, 1.0) for name in self._length_names}
        return self._builder.density_masses(lengths)

    def bounds(self, params: Mapping[str, float]) -> Mapping[str, tuple[float, float]]:
        """The length bounds and each mass's bounds relative to its density-derived mass."""
        low, high = self.density_ratio_bounds
        masses = self.density_masses(params)
        return {
            **self.parameter_bounds,
            **{param: (low * mass, high * mass) for param, mass in masses.items()},
        }

    def _geometry_params(self, context: Context) -> dict[str, float]:
        return {name: context[name] for name in self._length_names}


def build_context_model(
    context: Context, physics: str = "faithful", *, family: MujocoContextFamily | None = None
) -> mujoco.MjModel:
    """The compiled MuJoCo model of a HalfCheetah or Swimmer context."""
    if family is None:
        family = _family_for(context.domain)
    return family.build_model(context, physics)


def _family_for(domain: str) -> MujocoContextFamily:
    families = {"HalfCheetah": HalfCheetahContextFamily, "Swimmer": SwimmerContextFamily}
    try:
        return families[domain]()
    except KeyError:
        raise ValueError(f"no MuJoCo context family for domain {domain!r}") from None
