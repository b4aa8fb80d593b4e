"""MuJoCo context families: the original's listed contexts, building, bounds, distance."""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from envs.contexts import Context
from envs.domains import get_domain
from envs.mujoco_families import HalfCheetahContextFamily, SwimmerContextFamily
from envs.mujoco_models import PHYSICS_MODES


@pytest.fixture(scope="module")
def cheetah() -> HalfCheetahContextFamily:
    return HalfCheetahContextFamily()


@pytest.fixture(scope="module")
def swimmer() -> SwimmerContextFamily:
    return SwimmerContextFamily()


def test_families_list_the_original_twenty_contexts(cheetah, swimmer):
    for family in (cheetah, swimmer):
        labels = [c.label for c in family.contexts()]
        assert labels == [str(i) for i in range(20)]
        assert len({c.id for c in family.contexts()}) == 20  # all distinct
    assert cheetah.get_context("1")["torso_mass"] == 10.0
    assert cheetah.get_context("1")["bthigh_mass"] == 5.0
    assert cheetah.get_context("19")["bshin_mass"] == 0.7
    assert swimmer.get_context("4")["torso_length"] == 10.0
    assert swimmer.get_context("9")["back_mass"] == 32.0
    assert swimmer.get_context("2")["mid_length"] == 1.5


def test_default_context_ids_are_readable(cheetah, swimmer):
    assert cheetah.get_context("0").id == (
        "HalfCheetah[bshin_mass=1.5874,bthigh_mass=1.5435,fthigh_mass=1.4381,torso_mass=6.2502]"
    )
    assert swimmer.get_context("3").id == (
        "Swimmer[back_length=1,back_mass=35.6047,mid_length=1,mid_mass=35.6047,"
        "torso_length=4,torso_mass=129.8525]"
    )


def test_make_context_equals_listed_one_and_validates(cheetah, swimmer):
    assert cheetah.make_context(torso_mass=10, bthigh_mass=5) == cheetah.get_context("1")
    assert swimmer.make_context(torso_length=4) == swimmer.get_context("3")
    assert cheetah.label_of(cheetah.make_context(bthigh_mass=4.5)) == "3"
    with pytest.raises(ValueError, match="unknown context parameters"):
        cheetah.make_context(head_mass=1.0)
    with pytest.raises(ValueError, match=r"torso_length must be in \[0.1, 20\]"):
        swimmer.make_context(torso_length=-1.0)
    with pytest.raises(ValueError, match="finite"):
        cheetah.make_context(torso_mass=float("nan"))
    with pytest.raises(TypeError, match="number"):
        cheetah.make_context(torso_mass="heavy")
    with pytest.raises(ValueError, match="no listed context"):
        cheetah.get_context("20")
    with pytest.raises(ValueError, match="belongs to"):
        cheetah.resolve(swimmer.get_context("0"))
    with pytest.raises(ValueError, match="lacks parameters"):
        cheetah.resolve(Context.from_mapping("HalfCheetah", {"torso_mass": 3.0}))
    with pytest.raises(TypeError, match="context must be a Context, an int"):
        cheetah.resolve(3.5)


def test_distance_is_max_abs_log_ratio_min_over_training(cheetah, swimmer):
    c0, c1, c2 = (cheetah.get_context(s) for s in "012")
    assert cheetah.distance(c1, [c0, c1]) == 0.0
    expected_c1 = max(abs(math.log(10 / 6.2502)), abs(math.log(5 / 1.5435)))
    assert cheetah.distance(c1, [c0]) == pytest.approx(expected_c1, abs=1e-12)
    # Nearest of several training contexts.
    expected_c2 = abs(math.log(0.5 / 6.2502))
    assert cheetah.distance(c2, [c0, c1]) == pytest.approx(expected_c2, abs=1e-12)
    # Swimmer: a length change also changes the (density-derived) mass parameter; here the
    # length ratio (4) is the larger one.
    s0, s3 = swimmer.get_context("0"), swimmer.get_context("3")
    assert math.log(129.8525 / 35.6047) < math.log(4.0)
    assert swimmer.distance(s3, [s0]) == pytest.approx(math.log(4.0), abs=1e-12)
    s7 = swimmer.get_context("7")  # back mass 32
    assert swimmer.distance(s7, [s0]) == pytest.approx(abs(math.log(32 / 35.6047)), abs=1e-12)
    with pytest.raises(ValueError, match="at least one"):
        cheetah.distance(c0, [])


# -- bounds -----------------------------------------------------------------------------------


def test_half_cheetah_mass_bounds(cheetah):
    """Masses 0.05 .. 50 kg, values between the listed ones included; just outside is refused."""
    for mass in (0.05, 0.75, 3.3, 50.0):
        assert cheetah.make_context(torso_mass=mass, bshin_mass=mass)["bshin_mass"] == mass
    for name in cheetah.parameter_names:
        for mass in (0.0499, 50.01, 1e-300, 0.0):
            with pytest.raises(ValueError, match=rf"{name} must be in \[0.05, 50\]"):
                cheetah.make_context(**{name: mass})
            with pytest.raises(ValueError, match=rf"{name} must be in \[0.05, 50\]"):
                gym.make("unsure/HalfCheetah-v5", context={name: mass})


def test_swimmer_length_and_relative_mass_bounds(swimmer):
    """Lengths 0.1 .. 20 m; a mass 0.5 .. 4 times the segment's stock-density mass at its length."""
    for length in (0.1, 2.5, 7.0, 20.0):
        context = swimmer.make_context(torso_length=length)
        assert context["torso_length"] == length
    with pytest.raises(ValueError, match=r"torso_length must be in \[0.1, 20\]"):
        swimmer.make_context(torso_length=0.0999)
    with pytest.raises(ValueError, match=r"mid_length must be in \[0.1, 20\]"):
        swimmer.make_context(mid_length=20.01)
    stock = swimmer.density_masses({})["mid_mass"]  # 35.6047 kg at length 1
    assert swimmer.make_context(mid_mass=0.5 * stock + 1e-3)["mid_mass"] > 0
    assert swimmer.make_context(mid_mass=4 * stock - 1e-3)["mid_mass"] > 0
    for mass in (0.5 * stock - 1e-3, 4 * stock + 1e-3):
        with pytest.raises(ValueError, match=r"mid_mass must be in \[17.80\d*, 142.4\d*\]"):
            swimmer.make_context(mid_mass=mass)
    # The bound follows the length: 400 kg is too heavy for a 1 m torso, fine for a 10 m one.
    with pytest.raises(ValueError, match="torso_mass must be in"):
        swimmer.make_context(torso_mass=400.0)
    assert swimmer.make_context(torso_length=10.0, torso_mass=400.0)["torso_mass"] == 400.0


def _corner_contexts(family):
    """The corners of a family's bounds (Swimmer: lengths x relative masses)."""
    if family.domain == "HalfCheetah":
        names = family.parameter_names
        return [
            family.make_context(**dict(zip(names, values, strict=True)))
            for values in itertools.product(*(family.parameter_bounds[n] for n in names))
        ]
    lengths = sorted(family.parameter_bounds)
    masses = [name.replace("_length", "_mass") for name in lengths]
    contexts = []
    for length_values in itertools.product(*(family.parameter_bounds[n] for n in lengths)):
        geometry = dict(zip(lengths, length_values, strict=True))
        stock = family.density_masses(geometry)
        for ratios in itertools.product(family.density_ratio_bounds, repeat=len(masses)):
            params = {m: stock[m] * r for m, r in zip(masses, ratios, strict=True)}
            contexts.append(family.make_context(**geometry, **params))
    return contexts


@pytest.mark.slow
@pytest.mark.parametrize("name", ["HalfCheetah", "Swimmer"])
def test_every_corner_of_the_bounds_simulates_stably(name):
    """Every corner of the bounds, in both physics modes, runs 60 steps of random actions with
    finite rewards and without a MuJoCo instability warning (Swimmer corners a little outside the
    bounds, density ratio 0.25 or lengths 0.05 and 40 m, warn within these steps)."""
    domain = get_domain(name)
    corners = _corner_contexts(domain.family)
    assert len(corners) == (16 if name == "HalfCheetah" else 64)
    rng = np.random.default_rng(0)
    for physics in PHYSICS_MODES:
        batched = domain.make_batched_env(corners, physics=physics, horizon=60)
        batched.reset(list(range(len(corners))))
        for _ in range(60):
            _, rewards, *_ = batched.step(rng.uniform(-1, 1, (len(corners), domain.action_dim)))
            assert np.isfinite(rewards).all()
        warnings = [
            env.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number for env in batched.envs
        ]
        assert not any(warnings), [str(c) for c, w in zip(corners, warnings, strict=True) if w]
