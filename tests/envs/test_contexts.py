"""Contexts and the one resolver that every family, env, domain, batched env and expert uses."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import load_env_creator

from envs import Context, Episode, load_episodes, save_episodes
from envs.contexts import CONTEXT_FORMS, format_param, param_value
from envs.domains import get_domain

DOMAIN_NAMES = ("SlidingBlock", "Furuta", "HalfCheetah", "Swimmer")


def test_context_id_is_stable_and_order_independent():
    a = Context.from_mapping("Block", {"mass": 65, "length": 0.5}, label="3")
    b = Context.from_mapping("Block", {"length": 0.5, "mass": 65.0})
    assert a == b and hash(a) == hash(b)
    assert a.id == b.id == "Block[length=0.5,mass=65]"
    assert a["mass"] == 65.0
    assert str(a) == "3:Block[length=0.5,mass=65]"


def test_context_rejects_bad_parameters():
    with pytest.raises(ValueError, match="finite"):
        Context.from_mapping("Block", {"mass": float("nan")})
    with pytest.raises(
        TypeError, match=r"Context Block: parameter mass must be a number, got 'heavy'"
    ):
        Context.from_mapping("Block", {"mass": "heavy"})
    with pytest.raises(KeyError, match="no parameter"):
        Context.from_mapping("Block", {"mass": 1})["length"]


@pytest.mark.parametrize(("value", "text"), [(65.0, "65"), (0.1, "0.1"), (1e-3, "0.001")])
def test_format_param_round_trips(value, text):
    assert format_param(value) == text
    assert float(text) == value


def test_episodes_round_trip_without_pickle(tmp_path):
    episodes = [
        Episode(
            observations=[[0.0, 1.0], [1.0, 2.0], [2.0, 3.0]],
            actions=[[0.5], [0.25]],
            rewards=[-1.0, -2.0],
            context_id="Block[mass=65]",
            seed=3,
        ),
        Episode(
            observations=[[5.0, 5.0], [4.0, 4.0]],
            actions=[[1.0]],
            rewards=[-3.0],
            context_id="Block[mass=5]",
            terminated=True,
        ),
    ]
    path = save_episodes(episodes, tmp_path / "demos.npz")
    loaded = load_episodes(path)
    assert len(loaded) == 2
    for got, want in zip(loaded, episodes, strict=True):
        assert got.context_id == want.context_id and got.seed == want.seed
        assert got.terminated == want.terminated
        assert (got.observations == want.observations).all()
        assert (got.actions == want.actions).all() and (got.rewards == want.rewards).all()
    assert loaded[0].total_reward == -3.0


def test_episode_shape_and_nan_checks():
    with pytest.raises(ValueError, match="2 actions need 3 observations"):
        Episode(observations=[[0.0]] * 2, actions=[[0.0]] * 2, rewards=[0.0] * 2, context_id="x")
    with pytest.raises(ValueError, match="NaN or inf"):
        Episode(
            observations=[[0.0], [float("inf")]], actions=[[0.0]], rewards=[0.0], context_id="x"
        )


def test_load_episodes_reports_missing_file(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        load_episodes(tmp_path / "missing.npz")


@pytest.mark.parametrize(
    ("value", "shown"),
    [
        (True, r"True \(bool\)"),
        (False, r"False \(bool\)"),
        (np.bool_(True), r"np.True_ \(bool\)"),
        ("65", r"'65' \(str\)"),
        (None, r"None \(NoneType\)"),
        ([65.0], r"\[65.0\] \(list\)"),
        (np.array(65.0), r"array\(65.\) \(ndarray\)"),
    ],
)
def test_context_parameters_must_be_real_numbers_not_bools(value, shown):
    """``float(True)`` is 1.0 and ``float("65")`` is 65, so a bool or a string would silently be a
    mass: the shared check refuses anything that is not a real number with a TypeError naming the
    parameter and the value."""
    with pytest.raises(TypeError, match=rf"owner: mass must be a number, got {shown}"):
        param_value("owner", "mass", value)
    with pytest.raises(
        TypeError, match=rf"Context Block: parameter mass must be a number, got {shown}"
    ):
        Context.from_mapping("Block", {"mass": value})


def test_context_parameters_accept_python_and_numpy_numbers():
    for value in (65, 65.0, np.float64(65.0), np.float32(65.0), np.int64(65)):
        assert param_value("owner", "mass", value) == 65.0
        assert type(param_value("owner", "mass", value)) is float
        assert Context.from_mapping("Block", {"mass": value}).id == "Block[mass=65]"
    with pytest.raises(ValueError, match="mass is too large for a float"):
        param_value("owner", "mass", 10**400)


# -- one way to name a context ------------------------------------------------------------------


def _entry_points(domain):
    """Every place that takes a context: the family, gym.make, the env class, the domain's env,
    batched env and expert factories."""
    env_class = load_env_creator(gym.spec(domain.env_id).entry_point)
    return {
        "family.resolve": domain.family.resolve,
        "gym.make": lambda c: gym.make(domain.env_id, context=c).unwrapped.context,
        "env class": lambda c: env_class(context=c).context,
        "domain.make_env": lambda c: domain.make_env(c).unwrapped.context,
        "domain.make_batched_env": lambda c: domain.make_batched_env([c]).contexts[0],
        "domain.make_expert": lambda c: domain.make_expert(c).context,
    }


@pytest.mark.parametrize("name", DOMAIN_NAMES)
def test_every_entry_point_accepts_the_same_forms(name):
    """A Context, an index (Python or NumPy int), a label, a mapping of parameters and None name
    the same context everywhere; the result carries the listed label."""
    domain = get_domain(name)
    listed = domain.family.contexts()[3]
    forms = {
        "Context": listed,
        "int": 3,
        "numpy int": np.int64(3),
        "label": listed.label,
        "mapping": listed.as_dict(),
    }
    for entry, resolve in _entry_points(domain).items():
        for form_name, form in forms.items():
            got = resolve(form)
            assert got == listed and got.label == listed.label, (entry, form_name)
        default = resolve(None)
        assert default == domain.family.default_context(), entry
        assert default.label == domain.family.default_label, entry


def test_labels_indices_and_parameter_sets_name_the_same_contexts():
    """Furuta's contexts are labelled "0".."6", so 3 and "3" are its 35 g tip; a valid parameter
    set is a context of HalfCheetah and Swimmer too."""
    furuta = gym.make("unsure/Furuta-v1", context=3).unwrapped.context
    assert furuta["tip_mass"] == 0.035 and furuta.label == "3"
    assert gym.make("unsure/Furuta-v1", context="3").unwrapped.context == furuta
    cheetah = gym.make("unsure/HalfCheetah-v5", context={"torso_mass": 10, "bthigh_mass": 5})
    assert cheetah.unwrapped.context.label == "1"
    swimmer = gym.make("unsure/Swimmer-v5", context={"torso_length": 2.5})  # between listed ones
    assert swimmer.unwrapped.context["torso_length"] == 2.5
    assert swimmer.unwrapped.context.label is None
    # An int is an index, never a mass: index 64 is the 65 kg block, label "65" as well.
    block = get_domain("SlidingBlock").family
    assert block.resolve(64) == block.resolve("65") == block.make_context(mass=65)


@pytest.mark.parametrize("name", DOMAIN_NAMES)
@pytest.mark.parametrize(
    "bad",
    [3.0, True, np.bool_(False), [3], (3,), b"3", object(), {1: 2.0}],
    ids=["float", "bool", "numpy bool", "list", "tuple", "bytes", "object", "int key"],
)
def test_other_types_are_a_type_error_naming_the_forms(name, bad):
    domain = get_domain(name)
    match = "must be a Context, an int" if not isinstance(bad, dict) else "names must be strings"
    for resolve in _entry_points(domain).values():
        with pytest.raises(TypeError, match=match):
            resolve(bad)
    assert "a mapping of parameters" in CONTEXT_FORMS


@pytest.mark.parametrize("name", DOMAIN_NAMES)
def test_wrong_values_are_a_value_error_naming_what_is_allowed(name):
    domain = get_domain(name)
    family = domain.family
    count = len(family.contexts())
    other = get_domain("Furuta" if name == "SlidingBlock" else "SlidingBlock").family
    cases = [
        ("no such label", "no listed context labelled 'no such label'; labels: '"),
        (" 3", "no listed context labelled"),
        (-1, rf"context index must be an integer in \[0, {count - 1}\], got -1"),
        (count, rf"context index must be an integer in \[0, {count - 1}\], got {count}"),
        ({"no_such_parameter": 1.0}, "unknown context parameters"),
        (other.default_context(), "belongs to another domain"),
        ({family.parameter_names[0]: 1e9}, "must be in"),
    ]
    if len(family.parameter_names) > 1:  # a hand-built context without the defaults
        first = family.parameter_names[0]
        partial = Context.from_mapping(name, {first: family.default_context()[first]})
        cases.append((partial, "lacks parameters"))
    for resolve in _entry_points(domain).values():
        for bad, match in cases:
            with pytest.raises(ValueError, match=match):
                resolve(bad)


def test_find_unlisted_labels_names_each_domain_and_label_without_a_listed_context():
    from envs.domains import find_unlisted_labels

    assert find_unlisted_labels(["HalfCheetah", "Swimmer"], ["0", "9"]) == []
    assert find_unlisted_labels(["HalfCheetah", "SlidingBlock"], ["0", "65"]) == [
        ("HalfCheetah", "65"),
        ("SlidingBlock", "0"),
    ]
