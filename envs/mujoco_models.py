"""MuJoCo models of HalfCheetah and Swimmer contexts, built in code from the stock Gymnasium XML.

Every model is built with MuJoCo's model-editing API (:class:`mujoco.MjSpec`) from the stock XML
that ships with Gymnasium; there are no copied XML files and nothing is patched.

Physics modes (``physics=``):

* ``"faithful"``: what the original did. A mass context writes the body's absolute mass while its
  inertia (and centre of mass) stay those of the unedited body; length contexts change geometry, so
  mass and inertia follow from the geom density, as the original's edited XML files did. The mass
  is compiled in (an explicit inertial), so MuJoCo's derived constants (subtree masses, the
  constraint solver's inverse weights) follow it; the original's in-place ``body_mass`` write left
  them at their default-mass values, a difference this mode does not reproduce.
* ``"consistent"``: a mass context scales the body's geom densities, so mass and inertia change
  together (a physically consistent rigid body); lengths change mass through density as above.

Length-only contexts and the default context compile to the same model in both modes.

HalfCheetah's XML asks the compiler for ``settotalmass="14"``, which rescales every body so that the
total is 14 kg and would silently undo any mass edit (and MuJoCo 4 deprecates it). It is handled
explicitly: the attribute is removed from the XML text and its scale factor, computed from the stock
geometry, is written into the geom densities, so the default masses and inertias stay exactly those
of the stock model, and edited masses are what the context says.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from checks import check_choice

__all__ = [
    "PHYSICS_MODES",
    "HalfCheetahModelBuilder",
    "MujocoModelBuilder",
    "SwimmerModelBuilder",
    "check_physics",
]

PHYSICS_MODES = ("faithful", "consistent")


def check_physics(physics: str) -> str:
    """``physics`` must be one of :data:`PHYSICS_MODES` (a non-string is a ``TypeError``)."""
    return check_choice("physics", "physics", physics, PHYSICS_MODES)


def _stock_xml_path(file_name: str) -> Path:
    """Path of a stock Gymnasium MuJoCo asset (read, never modified)."""
    return Path(gym.__file__).resolve().parent / "envs" / "mujoco" / "assets" / file_name


def _load_spec_without_totalmass(xml_path: Path) -> tuple[mujoco.MjSpec, float | None]:
    """Parse the stock XML into a spec, removing ``settotalmass`` and returning its value.

    Why an XML transform: ``settotalmass`` is applied by the compiler after every edit, so it would
    rescale edited masses back to the total; MuJoCo 4 also warns about it on every parse.
    """
    root = ET.fromstring(xml_path.read_text())
    total_mass = None
    for compiler in root.iter("compiler"):
        if "settotalmass" in compiler.attrib:
            value = float(compiler.attrib.pop("settotalmass"))
            total_mass = value if value > 0 else None  # MuJoCo ignores non-positive values
    return mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode")), total_mass


def _scale_densities(spec: mujoco.MjSpec, body_names: Iterable[str] | None, factor: float) -> None:
    """Multiply the density of every geom of the named bodies (all bodies if ``None``)."""
    names = None if body_names is None else set(body_names)
    for body in spec.bodies:
        if names is not None and body.name not in names:
            continue
        for geom in body.geoms:
            if geom.mass > 0:  # not in the stock models; density edits would not reach it
                raise ValueError(f"geom {geom.name!r} of body {body.name!r} has an explicit mass")
            geom.density = geom.density * factor


def _set_capsule_length(geom: mujoco.MjsGeom, length: float, *, keep: str) -> np.ndarray:
    """Give a ``fromto`` capsule a new length, keeping its ``"from"`` or ``"to"`` end fixed.

    Returns the position of the moved end (where a child body attaches).
    """
    fromto = np.array(geom.fromto, dtype=np.float64)
    start, end = fromto[:3], fromto[3:]
    old = float(np.linalg.norm(end - start))
    if not np.isfinite(old) or old <= 0:
        raise ValueError(f"geom {geom.name!r} is not a fromto capsule")
    if keep == "to":
        start = end + (start - end) * (length / old)
        moved = start
    else:
        end = start + (end - start) * (length / old)
        moved = end
    geom.fromto = np.concatenate([start, end])
    return moved


@dataclass(frozen=True)
class _BodyInertial:
    """Compiled inertial properties of one body (body frame)."""

    mass: float
    ipos: np.ndarray
    iquat: np.ndarray
    inertia: np.ndarray


def _read_inertials(model: mujoco.MjModel, body_names: Iterable[str]) -> dict[str, _BodyInertial]:
    out = {}
    for name in body_names:
        body = model.body(name)
        out[name] = _BodyInertial(
            mass=float(body.mass[0]),
            ipos=body.ipos.copy(),
            iquat=body.iquat.copy(),
            inertia=body.inertia.copy(),
        )
    return out


class MujocoModelBuilder:
    """Builds compiled models of one domain from its stock XML (per-domain edit rules)."""

    xml_file: ClassVar[str]
    mass_bodies: ClassVar[dict[str, str]]  # parameter name -> body name

    def apply_geometry(self, spec: mujoco.MjSpec, params: Mapping[str, float]) -> None:
        """Edit geometry in place (no-op for domains whose contexts change masses only)."""

    def base_spec(self, params: Mapping[str, float]) -> mujoco.MjSpec:
        """Stock spec with ``settotalmass`` baked into densities and the geometry edits applied."""
        spec, total_mass = _load_spec_without_totalmass(_stock_xml_path(self.xml_file))
        if total_mass is not None:
            # Scale factor of the stock geometry (what settotalmass would apply to the stock model).
            raw_total = float(spec.compile().body_mass.sum())
            _scale_densities(spec, None, total_mass / raw_total)
        self.apply_geometry(spec, params)
        return spec

    def density_inertials(self, params: Mapping[str, float]) -> dict[str, _BodyInertial]:
        """Inertials of the mass-context bodies at the context's geometry and default density."""
        return _read_inertials(self.base_spec(params).compile(), self.mass_bodies.values())

    def density_masses(self, params: Mapping[str, float]) -> dict[str, float]:
        """Mass parameter name -> density-derived mass at the context's geometry (memoised)."""
        return dict(_memoised_density_masses(self, tuple(sorted(params.items()))))

    def build(
        self,
        params: Mapping[str, float],
        mass_overrides: Mapping[str, float],
        physics: str,
    ) -> mujoco.MjModel:
        """Compile the context's model; ``mass_overrides`` maps body name to absolute mass."""
        check_physics(physics)
        spec = self.base_spec(params)
        if not mass_overrides:
            return spec.compile()
        base = _read_inertials(spec.compile(), mass_overrides)
        if physics == "consistent":
            for name, mass in mass_overrides.items():
                _scale_densities(spec, [name], mass / base[name].mass)
        else:
            # An explicit inertial with the density-derived frame and inertia but the new mass:
            # exactly the original's body_mass overwrite, compiled into a self-consistent model
            # (derived constants such as subtree masses follow the new mass).
            spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO
            for name, mass in mass_overrides.items():
                body = spec.body(name)
                body.explicitinertial = True
                body.mass = mass
                body.ipos = base[name].ipos
                body.iquat = base[name].iquat
                body.inertia = base[name].inertia
                body.fullinertia = np.full(6, np.nan)
        return spec.compile()


@functools.lru_cache(maxsize=1024)
def _memoised_density_masses(
    builder: MujocoModelBuilder, params: tuple[tuple[str, float], ...]
) -> tuple[tuple[str, float], ...]:
    # Why a cache: every family and env fills in defaults from these masses, and each needs a
    # compile; the result depends only on the stock XML and the geometry parameters.
    inertials = builder.density_inertials(dict(params))
    return tuple((param, inertials[body].mass) for param, body in builder.mass_bodies.items())


class HalfCheetahModelBuilder(MujocoModelBuilder):
    xml_file = "half_cheetah.xml"
    mass_bodies: ClassVar[dict[str, str]] = {
        "torso_mass": "torso",
        "bthigh_mass": "bthigh",
        "bshin_mass": "bshin",
        "fthigh_mass": "fthigh",
    }


class SwimmerModelBuilder(MujocoModelBuilder):
    xml_file = "swimmer.xml"
    mass_bodies: ClassVar[dict[str, str]] = {
        "torso_mass": "torso",
        "mid_mass": "mid",
        "back_mass": "back",
    }

    def apply_geometry(self, spec: mujoco.MjSpec, params: Mapping[str, float]) -> None:
        # As the original swimmer_1..4.xml: the torso capsule grows forward from its joint with
        # the mid segment; the mid and back capsules grow backwards and the back segment moves to
        # the end of the mid segment.
        _set_capsule_length(spec.body("torso").first_geom(), params["torso_length"], keep="to")
        mid_end = _set_capsule_length(
            spec.body("mid").first_geom(), params["mid_length"], keep="from"
        )
        spec.body("back").pos = mid_end
        _set_capsule_length(spec.body("back").first_geom(), params["back_length"], keep="from")
