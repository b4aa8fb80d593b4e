import numpy as np
import pytest

from envs import Context, Episode, load_episodes, save_episodes
from envs.contexts import format_param, param_value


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
        ValueError, match=r"Context Block: parameter mass must be a number, got 'heavy'"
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
    """Finding: ``float(True)`` is 1.0, so ``make_context(mass=True)`` was the mass-1 context
    (and a string such as "65" was parsed). The shared check refuses anything that is not a
    real number, naming the parameter and the value."""
    with pytest.raises(ValueError, match=rf"owner: mass must be a number, got {shown}"):
        param_value("owner", "mass", value)
    with pytest.raises(
        ValueError, match=rf"Context Block: parameter mass must be a number, got {shown}"
    ):
        Context.from_mapping("Block", {"mass": value})


def test_context_parameters_accept_python_and_numpy_numbers():
    for value in (65, 65.0, np.float64(65.0), np.float32(65.0), np.int64(65)):
        assert param_value("owner", "mass", value) == 65.0
        assert type(param_value("owner", "mass", value)) is float
        assert Context.from_mapping("Block", {"mass": value}).id == "Block[mass=65]"
    with pytest.raises(ValueError, match="mass is too large for a float"):
        param_value("owner", "mass", 10**400)
