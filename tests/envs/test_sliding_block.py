"""The sliding-block domain: env API, dynamics, batched/single identity, contexts, expert bounds."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import envs  # registers the domains and Gymnasium ids
from envs.domains import get_domain
from envs.sliding_block import (
    SlidingBlockBatchedEnv,
    SlidingBlockConfig,
    SlidingBlockContextFamily,
    SlidingBlockDomain,
    SlidingBlockEnv,
    get_thakur2019_grid_initial_states,
    get_thakur2019_training_contexts,
    get_thakur2019_validation_initial_states,
    make_sliding_block_matrices,
)

FAMILY = SlidingBlockContextFamily()


@pytest.mark.parametrize(
    "options",
    [{}, {"discretisation": "thakur2019"}, {"observe_context": True}, {"horizon": 3}],
)
def test_check_env_passes(options):
    env = gym.make("unsure/SlidingBlock-v0", context={"mass": 10.0}, **options)
    check_env(env.unwrapped)  # warnings are errors (pyproject), so this is a strict check
    env.close()


def test_registered_domain_and_env_id():
    domain = get_domain("SlidingBlock", observe_context=True)
    assert isinstance(domain, SlidingBlockDomain)
    assert (domain.observation_dim, domain.action_dim, domain.horizon) == (3, 1, 20)
    env = domain.make_env(FAMILY.make_context(mass=5))
    assert env.spec.id == "unsure/SlidingBlock-v0"
    obs, info = env.reset(seed=1)
    assert obs.shape == (3,) and obs[2] == 5.0 and info["context_id"] == "SlidingBlock[mass=5]"


def test_contexts_ids_and_distance():
    contexts = FAMILY.contexts()
    assert [c["mass"] for c in contexts] == list(range(1, 101))
    assert contexts[64].id == "SlidingBlock[mass=65]" and contexts[64].label == "65"
    assert FAMILY.make_context(mass=65) == contexts[64]
    training = get_thakur2019_training_contexts(7)
    assert [c["mass"] for c in training] == [40.0, 60.0]
    assert [c["mass"] for c in get_thakur2019_training_contexts(3)] == [65.0]
    assert FAMILY.distance(FAMILY.make_context(mass=60), training) == 0.0
    assert FAMILY.distance(FAMILY.make_context(mass=120), training) == pytest.approx(np.log(2.0))
    assert FAMILY.distance(FAMILY.make_context(mass=20), training) == pytest.approx(np.log(2.0))


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"mass": 0.0}, r"mass must be in \[0.1, 1000\], got 0.0"),
        ({"mass": -3.0}, r"mass must be in \[0.1, 1000\]"),
        ({"mass": float("nan")}, "mass must be a finite number"),
        ({"mass": 5.0, "length": 1.0}, "unknown context parameters"),
        ({}, "needs mass"),
    ],
)
def test_bad_context_values_raise_value_error(params, match):
    with pytest.raises(ValueError, match=match):
        FAMILY.make_context(**params)
    with pytest.raises(ValueError, match=match):
        FAMILY.resolve(params)


@pytest.mark.parametrize(
    ("value", "shown"),
    [
        ("heavy", r"'heavy' \(str\)"),
        (True, r"True \(bool\)"),
        ("65", r"'65' \(str\)"),
        (None, r"None \(NoneType\)"),
    ],
)
def test_bad_context_types_raise_type_error(value, shown):
    """A bool is not mass 1 and a string is not parsed: a wrong type is a TypeError."""
    match = rf"SlidingBlock: mass must be a number, got {shown}"
    with pytest.raises(TypeError, match=match):
        FAMILY.make_context(mass=value)
    with pytest.raises(TypeError, match=match):
        SlidingBlockEnv(context={"mass": value})
    assert FAMILY.make_context(mass=np.float64(1.0)) == FAMILY.make_context(mass=1)


def test_mass_bounds_admit_a_continuum_and_refuse_just_outside():
    """Masses 0.1 .. 1000 kg are contexts, between the listed ones too; just outside is not."""
    for mass in (0.1, 0.5, 64.5, 65.25, 999.9, 1000.0):
        assert FAMILY.make_context(mass=mass)["mass"] == mass
    for mass in (0.0999, 1000.01, 1e-300, 1e300):
        with pytest.raises(ValueError, match=r"mass must be in \[0.1, 1000\]"):
            FAMILY.make_context(mass=mass)
        with pytest.raises(ValueError, match=r"mass must be in \[0.1, 1000\]"):
            gym.make("unsure/SlidingBlock-v0", context={"mass": mass})


@pytest.mark.parametrize("mass", [0.1, 1000.0])
@pytest.mark.parametrize("gains", ["infinite_horizon", "finite_horizon"])
def test_extreme_masses_run_with_finite_rewards(mass, gains):
    """The expert and the dynamics stay finite at both ends of the bounds, whole episodes."""
    domain = get_domain("SlidingBlock")
    context = FAMILY.make_context(mass=mass)
    expert = domain.make_expert(context, gains=gains)
    env = domain.make_env(context)
    obs, _ = env.reset(seed=0)
    rewards = []
    for step in range(domain.horizon):
        obs, reward, *_ = env.step(expert(obs[None], step=step)[0])
        rewards.append(reward)
    assert np.isfinite(rewards).all() and np.isfinite(obs).all()


def test_bad_options_and_states_raise():
    with pytest.raises(ValueError, match="discretisation must be one of"):
        SlidingBlockConfig(discretisation="euler")
    with pytest.raises(ValueError, match="horizon must be an integer >= 1"):
        SlidingBlockConfig(horizon=0)
    with pytest.raises(TypeError, match="horizon must be an integer >= 1"):
        SlidingBlockConfig(horizon=True)
    with pytest.raises(TypeError, match="observe_context must be True or False"):
        SlidingBlockConfig(observe_context=1)
    with pytest.raises(TypeError, match="unknown options"):
        SlidingBlockDomain(friction=0.1)
    with pytest.raises(ValueError, match="belongs to another domain"):
        SlidingBlockEnv(context=envs.Context.from_mapping("Furuta", {"mass": 1}))
    env = SlidingBlockEnv(context={"mass": 2})
    with pytest.raises(ValueError, match=r"initial states must lie in \[-5.0, 5.0\]"):
        env.reset(options={"initial_state": [6.0, 0.0]})
    with pytest.raises(ValueError, match="unknown options"):
        env.reset(options={"start": [0.0, 0.0]})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([np.nan]))
    with pytest.raises(ValueError, match=r"action must have shape \(1,\)"):
        env.step(np.zeros(2))


@pytest.mark.parametrize("discretisation", ["zoh", "thakur2019"])
def test_step_is_the_discrete_linear_system(discretisation):
    config = SlidingBlockConfig(discretisation=discretisation)
    env = SlidingBlockEnv(context={"mass": 7.0}, discretisation=discretisation)
    a, b = make_sliding_block_matrices(7.0, config)
    state, _ = env.reset(options={"initial_state": [1.5, -2.0]})
    for action in (0.3, -0.7, 1.5, -4.0):  # the last two saturate at +-1
        obs, reward, terminated, truncated, _ = env.step(np.array([action]))
        force = np.clip(action, -1, 1) * config.force_limit
        expected = a @ state + b[:, 0] * force
        np.testing.assert_allclose(obs, expected, rtol=1e-14, atol=1e-12)
        cost = 10 * expected[0] ** 2 + expected[1] ** 2 + 0.1 * force**2
        assert reward == pytest.approx(-cost, rel=1e-13)
        assert not terminated and not truncated
        state = obs


def test_single_and_batched_stepping_are_identical():
    masses = [1.0, 3.5, 65.0, 100.0]
    for options in ({}, {"discretisation": "thakur2019", "observe_context": True}):
        config = SlidingBlockConfig(**options)
        contexts = [FAMILY.make_context(mass=m) for m in masses]
        batched = SlidingBlockBatchedEnv(contexts, config)
        seeds = [11, 12, 13, 14]
        batch_obs = batched.reset(seeds)
        singles = [SlidingBlockEnv(context=c, **options) for c in contexts]
        single_obs = [env.reset(seed=s)[0] for env, s in zip(singles, seeds, strict=True)]
        np.testing.assert_array_equal(batch_obs, np.stack(single_obs))
        rng = np.random.default_rng(3)
        for _ in range(config.horizon):
            actions = rng.uniform(-1.2, 1.2, size=(4, 1))
            obs, rewards, terminated, truncated = batched.step(actions)
            for i, env in enumerate(singles):
                o, r, te, tr, _ = env.step(actions[i])
                np.testing.assert_array_equal(o, obs[i])
                assert r == rewards[i] and te == terminated[i] and tr == truncated[i]
        assert truncated.all() and not terminated.any()


def test_same_seed_same_rollout_and_reset_semantics():
    def run(seed):
        env = gym.make("unsure/SlidingBlock-v0", context={"mass": 30})
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        trace = [obs]
        for _ in range(20):
            obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            trace.append(np.append(obs, reward))
        assert truncated and not terminated
        with pytest.raises(ResetNeeded):
            env.step(env.action_space.sample())
        return trace

    first, second, other = run(5), run(5), run(6)
    for x, y in zip(first, second, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(first[0], other[0])
    start, _ = SlidingBlockEnv().reset(seed=5)
    assert np.abs(start).max() <= 5.0


def test_batched_env_order_and_truncation():
    env = SlidingBlockBatchedEnv([FAMILY.make_context(mass=1)] * 2, SlidingBlockConfig(horizon=2))
    with pytest.raises(ResetNeeded):
        env.step(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="one seed per row"):
        env.reset([1])
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*63 - 1\]"):
        env.reset([1, -2])
    with pytest.raises(TypeError, match="seed must be a non-negative integer"):
        env.reset([1, 2.0])
    env.reset([1, 2])
    assert not env.step(np.zeros((2, 1)))[3].any()
    assert env.step(np.zeros((2, 1)))[3].all()
    with pytest.raises(ResetNeeded, match="truncated at the horizon"):
        env.step(np.zeros((2, 1)))
    env.reset([1, 2])
    with pytest.raises(ValueError, match=r"actions must be 2 x 1"):
        env.step(np.zeros((2,)))


def test_thakur2019_start_states():
    grid = get_thakur2019_grid_initial_states()
    assert grid.shape == (36, 2)
    assert set(grid[:, 0]) == set(np.linspace(-5, 5, 6)) == set(grid[:, 1])
    assert len({tuple(s) for s in grid}) == 36
    assert get_thakur2019_validation_initial_states().shape == (6, 2)


@pytest.mark.parametrize("discretisation", ["zoh", "thakur2019"])
@pytest.mark.parametrize("gains", ["infinite_horizon", "finite_horizon"])
def test_expert_never_saturates_and_observations_stay_in_bounds(discretisation, gains):
    """Over all listed masses and the corners of the start box (the extreme starts, since the
    closed loop is linear), the LQR force stays well below the force limit."""
    domain = SlidingBlockDomain(discretisation=discretisation)
    corners = np.array([[5.0, 5.0], [5.0, -5.0], [-5.0, 5.0], [-5.0, -5.0]])
    contexts = [c for c in domain.family.contexts() for _ in range(4)]
    env = domain.make_batched_env(contexts)
    obs = env.reset_to(np.tile(corners, (100, 1)))
    experts = [domain.make_expert(c, gains=gains) for c in domain.family.contexts()]
    largest = 0.0
    observation_bounds = [
        SlidingBlockEnv(c, discretisation=discretisation).observation_space.high
        for c in domain.family.contexts()
    ]
    high = np.repeat(np.stack(observation_bounds), 4, axis=0)
    for t in range(domain.horizon):
        actions = np.concatenate([e(obs[4 * i : 4 * i + 4], step=t) for i, e in enumerate(experts)])
        largest = max(largest, np.abs(actions).max())
        obs, *_ = env.step(actions)
        assert (np.abs(obs) <= high).all()
    assert largest * domain.config.force_limit < 800.0  # 753 N at worst (thakur2019), 729 N (zoh)
    assert largest < 0.5


def test_random_actions_stay_in_the_observation_space():
    env = SlidingBlockEnv(context={"mass": 1.0}, discretisation="thakur2019")
    env.reset(options={"initial_state": [5.0, 5.0]})
    for _ in range(20):
        obs, *_ = env.step(np.array([1.0]))  # the fastest divergence there is
        assert env.observation_space.contains(obs)


def test_expert_rejects_bad_input():
    domain = SlidingBlockDomain()
    expert = domain.make_expert(FAMILY.make_context(mass=3), gains="finite_horizon")
    with pytest.raises(ValueError, match="outside the finite horizon"):
        expert(np.zeros((1, 2)), step=20)
    with pytest.raises(ValueError, match="observations must be B x 2"):
        expert(np.zeros((1, 3)), step=0)
    with pytest.raises(ValueError, match="gains must be"):
        domain.make_expert(FAMILY.make_context(mass=3), gains="optimal")
    # The expert acts on [x, v] even when the env shows the mass too.
    full = SlidingBlockDomain(observe_context=True).make_expert(FAMILY.make_context(mass=3))
    np.testing.assert_array_equal(
        full(np.array([[1.0, 2.0, 3.0]]), step=0),
        domain.make_expert(FAMILY.make_context(mass=3))(np.array([[1.0, 2.0]]), step=0),
    )
