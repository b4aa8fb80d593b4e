"""MuJoCo models of the contexts: compiled masses, inertias and lengths in both physics modes."""

from __future__ import annotations

import numpy as np
import pytest

from envs.mujoco_envs import HalfCheetahContextEnv
from envs.mujoco_families import HalfCheetahContextFamily, SwimmerContextFamily
from envs.mujoco_models import PHYSICS_MODES
from tests.envs.mujoco_stock import (
    HALF_CHEETAH_BODIES,
    capsule_mass,
    stock_half_cheetah,
    stock_swimmer,
)


@pytest.fixture(scope="module")
def cheetah() -> HalfCheetahContextFamily:
    return HalfCheetahContextFamily()


@pytest.fixture(scope="module")
def swimmer() -> SwimmerContextFamily:
    return SwimmerContextFamily()


@pytest.mark.parametrize("physics", PHYSICS_MODES)
def test_default_contexts_compile_to_the_stock_models(cheetah, swimmer, physics):
    for family, stock in ((cheetah, stock_half_cheetah()), (swimmer, stock_swimmer())):
        model = family.build_model(family.get_context("0"), physics)
        np.testing.assert_allclose(model.body_mass, stock.body_mass, rtol=1e-12, atol=0)
        np.testing.assert_allclose(model.body_inertia, stock.body_inertia, rtol=1e-12, atol=0)
        np.testing.assert_allclose(model.body_ipos, stock.body_ipos, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(model.geom_size, stock.geom_size)
        assert model.opt.timestep == stock.opt.timestep
        assert model.nq == stock.nq and model.nu == stock.nu
    # The documented default masses (facts file, MuJoCo 4.0.1), and the 14 kg total.
    model = cheetah.build_model(cheetah.get_context("0"), physics)
    np.testing.assert_allclose(
        model.body_mass[1:], [6.2502, 1.5435, 1.5874, 1.0954, 1.4381, 1.2008, 0.8845], atol=6e-5
    )
    assert model.body_mass.sum() == pytest.approx(14.0, abs=1e-12)


@pytest.mark.parametrize("label", [str(i) for i in range(20)])
def test_half_cheetah_masses_and_inertias_per_physics_mode(cheetah, label):
    context = cheetah.get_context(label)
    stock = stock_half_cheetah()
    faithful = cheetah.build_model(context, "faithful")
    consistent = cheetah.build_model(context, "consistent")
    for param, body in HALF_CHEETAH_BODIES.items():
        b = stock.body(body).id
        factor = (
            context[param] / stock.body_mass[b] if param in _overridden(cheetah, context) else 1
        )
        for model in (faithful, consistent):
            # settotalmass does not redistribute: every body has the mass the context says.
            assert model.body_mass[b] == pytest.approx(stock.body_mass[b] * factor, rel=1e-12)
            np.testing.assert_allclose(model.body_ipos[b], stock.body_ipos[b], atol=1e-12)
        np.testing.assert_allclose(faithful.body_inertia[b], stock.body_inertia[b], rtol=1e-12)
        np.testing.assert_allclose(
            consistent.body_inertia[b], stock.body_inertia[b] * factor, rtol=1e-10
        )
    for body in ("bfoot", "fshin", "ffoot"):  # never varied
        b = stock.body(body).id
        for model in (faithful, consistent):
            assert model.body_mass[b] == pytest.approx(stock.body_mass[b], rel=1e-12)
            np.testing.assert_allclose(model.body_inertia[b], stock.body_inertia[b], rtol=1e-12)


def _overridden(family, context) -> set[str]:
    bodies = family.mass_overrides(context)
    return {param for param, body in HALF_CHEETAH_BODIES.items() if body in bodies}


def test_half_cheetah_listed_masses_match_the_original_table(cheetah):
    model = cheetah.build_model(cheetah.get_context("9"), "faithful")
    assert model.body("torso").mass[0] == 10.0 and model.body("bthigh").mass[0] == 6.0
    model = cheetah.build_model(cheetah.get_context("12"), "consistent")
    assert model.body("bthigh").mass[0] == pytest.approx(1.0, rel=1e-12)
    assert model.body("fthigh").mass[0] == pytest.approx(0.2, rel=1e-12)


@pytest.mark.parametrize("label", [str(i) for i in range(20)])
def test_swimmer_lengths_masses_and_inertias(swimmer, label):
    context = swimmer.get_context(label)
    stock = stock_swimmer()
    overrides = swimmer.mass_overrides(context)
    for physics in PHYSICS_MODES:
        model = swimmer.build_model(context, physics)
        for segment in ("torso", "mid", "back"):
            b = model.body(segment).id
            geom = model.geom(model.body_geomadr[b])
            length = context[f"{segment}_length"]
            # A fromto capsule compiles to size = (radius, half length).
            assert geom.size[1] == pytest.approx(length / 2, rel=1e-12)
            assert geom.size[0] == pytest.approx(0.1, rel=1e-12)
            density_mass = capsule_mass(length)
            if segment in overrides:
                assert model.body_mass[b] == pytest.approx(context[f"{segment}_mass"], rel=1e-12)
            else:
                assert model.body_mass[b] == pytest.approx(density_mass, rel=1e-9)
                assert context[f"{segment}_mass"] == pytest.approx(density_mass, abs=5e-5)
        # The back segment hangs at the end of the mid segment; the torso keeps its joint.
        np.testing.assert_allclose(model.body("back").pos, [-context["mid_length"], 0, 0])
        np.testing.assert_allclose(model.body("mid").pos, stock.body("mid").pos)
        torso_geom = model.geom(model.body_geomadr[model.body("torso").id])
        np.testing.assert_allclose(torso_geom.pos, [0.5 + context["torso_length"] / 2, 0, 0])


def test_swimmer_mass_contexts_differ_between_modes_only_in_inertia(swimmer):
    context = swimmer.get_context("9")  # torso length 10, back mass 32
    faithful = swimmer.build_model(context, "faithful")
    consistent = swimmer.build_model(context, "consistent")
    lengthened = swimmer.build_model(swimmer.get_context("4"), "faithful")  # same geometry
    back = faithful.body("back").id
    assert faithful.body_mass[back] == consistent.body_mass[back] == 32.0
    np.testing.assert_allclose(faithful.body_inertia[back], lengthened.body_inertia[back])
    factor = 32.0 / lengthened.body_mass[back]
    np.testing.assert_allclose(
        consistent.body_inertia[back], lengthened.body_inertia[back] * factor, rtol=1e-10
    )
    torso = faithful.body("torso").id
    assert faithful.body_mass[torso] == pytest.approx(capsule_mass(10.0), rel=1e-9)
    # Length-only contexts are identical in both modes.
    assert not swimmer.has_mass_overrides(swimmer.get_context("4"))
    np.testing.assert_array_equal(
        swimmer.build_model(swimmer.get_context("4"), "consistent").body_inertia,
        lengthened.body_inertia,
    )


def test_unknown_physics_mode_is_rejected(cheetah):
    with pytest.raises(ValueError, match="physics must be one of"):
        cheetah.build_model(cheetah.get_context("1"), "realistic")
    with pytest.raises(ValueError, match="physics must be one of"):
        HalfCheetahContextEnv(context="1", physics="realistic")
