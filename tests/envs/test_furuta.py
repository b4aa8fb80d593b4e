"""The Furuta pendulum: physics, env API, single/batched identity, contexts and the expert."""

import itertools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import envs  # registers the domains and Gymnasium ids
from envs.domains import get_domain
from envs.furuta import (
    FurutaBatchedEnv,
    FurutaConfig,
    FurutaContextFamily,
    FurutaDomain,
    FurutaDynamics,
    FurutaEnv,
    FurutaSwingUpExpert,
    compute_furuta_energy,
    compute_furuta_linearisation,
    compute_pendulum_inertia,
    compute_swing_up_success,
    evaluate_furuta_derivatives,
)
from envs.lqr import compute_dare_residual
from envs.rollouts import ExpertPolicy, rollout

FAMILY = FurutaContextFamily()


@pytest.mark.parametrize(
    "options",
    [{}, {"observation": "state"}, {"observe_context": True, "horizon": 5}],
)
def test_check_env_passes(options):
    env = gym.make("unsure/Furuta-v1", context={"tip_mass": 0.009}, **options)
    check_env(env.unwrapped)  # warnings are errors (pyproject)
    env.close()


def test_listed_contexts_span_over_ten_times_the_inertia():
    contexts = FAMILY.contexts()
    assert len(contexts) == 7 and [c.label for c in contexts] == [str(i) for i in range(7)]
    inertias = np.array([compute_pendulum_inertia(c) for c in contexts])
    # The table in the module docstring.
    table = [1.3313e-4, 2.9954e-4, 4.6595e-4, 7.1557e-4, 9.6518e-4, 1.2980e-3, 1.7972e-3]
    np.testing.assert_allclose(inertias, table, rtol=5e-5)
    assert inertias.max() / inertias.min() >= 13.0
    assert all(set(c.as_dict()) == set(FAMILY.parameter_names) for c in contexts)
    assert contexts[2] == FAMILY.make_context(tip_mass=0.02)
    assert all(c["voltage_limit"] == 48.0 for c in contexts)
    assert FAMILY.distance(contexts[2], [contexts[2], contexts[5]]) == 0.0
    expected = np.log(inertias[3] / inertias[2])
    assert FAMILY.distance(contexts[3], [contexts[0], contexts[2]]) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"tip_mass": -0.001}, r"tip_mass must be in \[0, 1\], got -0.001"),
        ({"pendulum_mass": 0.0}, r"pendulum_mass must be in \[0.005, 0.25\]"),
        ({"arm_mass": -1.0}, r"arm_mass must be in \[0.04, 1\]"),
        ({"mass": 0.01}, "unknown context parameters"),
        ({"tip_mass": float("inf")}, "tip_mass must be a finite number"),
    ],
)
def test_bad_context_values_raise_value_error(params, match):
    with pytest.raises(ValueError, match=match):
        FAMILY.make_context(**params)
    with pytest.raises(ValueError, match=match):
        FAMILY.resolve(params)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"tip_mass": "big"}, "must be a number"),
        ({"tip_mass": True}, r"Furuta: tip_mass must be a number, got True \(bool\)"),
        ({"tip_mass": False}, r"Furuta: tip_mass must be a number, got False \(bool\)"),
        ({"arm_mass": "0.1"}, r"Furuta: arm_mass must be a number, got '0.1' \(str\)"),
    ],
)
def test_bad_context_types_raise_type_error(params, match):
    with pytest.raises(TypeError, match=match):
        FAMILY.make_context(**params)
    with pytest.raises(TypeError, match=match):
        FAMILY.resolve(params)


def test_bounds_admit_a_continuum_and_refuse_just_outside():
    """Every parameter at both bounds and between listed tips is a context; just outside is not
    (a 1e6 kg tip would overflow the integration at the first step)."""
    for tip in (0.0, 0.015, 0.0425, 0.5, 1.0):
        assert FAMILY.make_context(tip_mass=tip)["tip_mass"] == tip
    for name, (low, high) in FAMILY.parameter_bounds.items():
        assert FAMILY.make_context(**{name: low})[name] == low
        assert FAMILY.make_context(**{name: high})[name] == high
        for outside in (low - max(abs(low), 1e-9) * 0.01 - 1e-12, high * 1.01):
            with pytest.raises(ValueError, match=rf"{name} must be in \["):
                FAMILY.make_context(**{name: outside})
    for tip in (1.0001, 1e6):
        with pytest.raises(ValueError, match=r"tip_mass must be in \[0, 1\]"):
            gym.make("unsure/Furuta-v1", context={"tip_mass": tip})


@pytest.mark.slow
def test_every_corner_of_the_bounds_integrates_finitely():
    """All 2,048 corners of the parameter box, each pumped by alternating full-voltage pushes
    (a different switching period per row), stay finite for 200 steps (2 s): the bounds keep the
    arm slow enough for the 1 ms RK4 step."""
    names = sorted(FAMILY.parameter_bounds)
    corners = [
        FAMILY.make_context(**dict(zip(names, values, strict=True)))
        for values in itertools.product(*(FAMILY.parameter_bounds[n] for n in names))
    ]
    env = FurutaBatchedEnv(corners, FurutaConfig(horizon=200))
    env.reset(list(range(len(corners))))
    period = 5 + np.arange(len(corners)) % 45
    with np.errstate(all="raise"):
        for step in range(env.horizon):
            _, rewards, *_ = env.step(np.where((step // period) % 2 == 0, 1.0, -1.0)[:, None])
            assert np.isfinite(rewards).all()
    assert np.isfinite(env.states).all()


def test_heaviest_allowed_tip_runs_the_expert_with_finite_rewards():
    env = gym.make("unsure/Furuta-v1", context={"tip_mass": 1.0}, horizon=50)
    expert = get_domain("Furuta").make_expert({"tip_mass": 1.0})
    obs, _ = env.reset(seed=0)
    for step in range(50):
        obs, reward, *_ = env.step(expert(obs[None], step=step)[0])
        assert np.isfinite(reward) and np.isfinite(obs).all()


def test_bad_options_raise():
    with pytest.raises(ValueError, match="observation must be one of"):
        FurutaConfig(observation="pixels")
    with pytest.raises(TypeError, match="observation must be one of"):
        FurutaConfig(observation=1)
    with pytest.raises(TypeError, match="horizon must be an integer"):
        FurutaConfig(horizon=1.0)
    with pytest.raises(TypeError, match="unknown options"):
        get_domain("Furuta", friction=1.0)
    env = FurutaEnv()
    with pytest.raises(ValueError, match="initial speeds must be at most"):
        env.reset(options={"initial_state": [0.0, 0.0, 50.0, 0.0]})
    with pytest.raises(ValueError, match="no motor"):
        FurutaSwingUpExpert(FAMILY.make_context(motor_constant=0.0))


def _frictionless_unactuated_env(horizon):
    context = FAMILY.make_context(
        tip_mass=0.012, arm_damping=0.0, pendulum_damping=0.0, motor_constant=0.0
    )
    return FurutaBatchedEnv([context] * 3, FurutaConfig(horizon=horizon))


def test_frictionless_unactuated_pendulum_conserves_energy():
    """Relative drift |E(t) - E(0)| / (M g l) below 1e-6 over 10 s with RK4 at 1 ms sub-steps, for
    large swings with the arm spinning."""
    env = _frictionless_unactuated_env(horizon=1000)
    starts = np.array([[0.0, 0.3, 2.0, 0.0], [1.0, 2.5, -5.0, 8.0], [0.0, np.pi - 0.01, 0.0, 19.0]])
    env.reset_to(starts)
    energy0 = compute_furuta_energy(env.states, env.dynamics)
    drift = np.zeros(3)
    for _ in range(1000):
        env.step(np.full((3, 1), 1.0))  # full voltage: no effect without a motor constant
        drift = np.maximum(drift, np.abs(compute_furuta_energy(env.states, env.dynamics) - energy0))
    relative = drift / env.dynamics.g_c
    assert relative.max() < 1e-6
    assert np.abs(env.states[:, 1] - starts[:, 1]).max() > 1.0  # it really moved


def test_damping_only_dissipates_energy():
    context = FAMILY.make_context(motor_constant=0.0)  # default damping, no motor current
    env = FurutaBatchedEnv([context], FurutaConfig(horizon=200))
    env.reset_to(np.array([[0.0, 0.5, 3.0, -2.0]]))
    energy = [compute_furuta_energy(env.states, env.dynamics)[0]]
    for _ in range(200):
        env.step(np.zeros((1, 1)))
        energy.append(compute_furuta_energy(env.states, env.dynamics)[0])
    assert (np.diff(energy) <= 1e-12).all() and energy[-1] < energy[0]


def test_linearisation_matches_finite_differences():
    context = FAMILY.contexts()[4]
    a_c, b_c = compute_furuta_linearisation(context)
    dyn = FurutaDynamics.from_contexts([context])

    def f(x, volts):
        torque = dyn.torque_per_volt * volts
        tdd, add = evaluate_furuta_derivatives(x[2:3], x[1:2], x[3:4], torque, dyn)
        return np.array([x[2], x[3], tdd[0], add[0]])

    eps = 1e-6
    jac = np.column_stack([(f(eps * e, 0.0) - f(-eps * e, 0.0)) / (2 * eps) for e in np.eye(4)])
    np.testing.assert_allclose(a_c, jac, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b_c[:, 0], (f(np.zeros(4), eps) - f(np.zeros(4), -eps)) / (2 * eps),
                               rtol=1e-6, atol=1e-8)  # fmt: skip
    assert np.linalg.eigvals(a_c).real.max() > 0  # upright is unstable open loop


def test_expert_lqr_satisfies_riccati_and_stabilises_every_context():
    domain = FurutaDomain()
    for context in domain.family.contexts():
        expert = domain.make_expert(context)
        ec = expert.expert_config
        q, r = np.diag(ec.lqr_state_cost), np.array([[ec.lqr_voltage_cost]])
        residual = compute_dare_residual(expert.a, expert.b, q, r, expert.lqr.dare_solution)
        assert np.abs(residual).max() < 1e-8
        assert np.abs(np.linalg.eigvals(expert.a - expert.b @ expert.lqr.gain)).max() < 1.0


def test_single_and_batched_stepping_are_identical():
    contexts = [FAMILY.contexts()[i] for i in (0, 3, 6)]
    for options in (
        {"horizon": 30},
        {"horizon": 30, "observation": "state", "observe_context": True},
    ):
        config = FurutaConfig(**options)
        batched = FurutaBatchedEnv(contexts, config)
        seeds = [7, 8, 9]
        obs = batched.reset(seeds)
        singles = [FurutaEnv(context=c, **options) for c in contexts]
        starts = [env.reset(seed=s)[0] for env, s in zip(singles, seeds, strict=True)]
        np.testing.assert_array_equal(obs, np.stack(starts))
        rng = np.random.default_rng(0)
        for _ in range(config.horizon):
            actions = rng.uniform(-1.1, 1.1, size=(3, 1))
            obs, rewards, terminated, truncated = batched.step(actions)
            for i, env in enumerate(singles):
                o, r, te, tr, _ = env.step(actions[i])
                np.testing.assert_array_equal(o, obs[i])
                assert r == rewards[i] and te == terminated[i] and tr == truncated[i]
        assert truncated.all()


def test_same_seed_same_rollout_and_step_after_truncation_raises():
    def run(seed):
        env = gym.make("unsure/Furuta-v1", context={"tip_mass": 0.015}, horizon=25)
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        trace = [np.append(obs, 0.0)]
        for _ in range(25):
            obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            trace.append(np.append(obs, reward))
        assert truncated and not terminated
        with pytest.raises(ResetNeeded):
            env.step(env.action_space.sample())
        return np.stack(trace)

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))
    start, _ = FurutaEnv(observation="state").reset(seed=3)
    assert abs(abs(start[1]) - np.pi) < 0.05 and np.abs(start[[0, 2, 3]]).max() < 0.05


def test_reward_is_zero_upright_and_about_two_hanging():
    env = FurutaEnv(horizon=2)
    env.reset(options={"initial_state": [0.0, 0.0, 0.0, 0.0]})
    assert env.step(np.zeros(1))[1] == 0.0
    env.reset(options={"initial_state": [0.0, np.pi, 0.0, 0.0]})
    assert env.step(np.zeros(1))[1] == pytest.approx(-2.0, abs=1e-9)


def test_expert_swings_up_and_balances_on_every_listed_context():
    """At least 95% of seeded episodes per context: |alpha| < 0.2 rad over the last 2 s of 4 s.
    (benchmarks/bench_low_dim_envs.py runs the same check with 1,000 episodes per context.)"""
    domain = FurutaDomain()
    contexts = domain.family.contexts()
    experts = ExpertPolicy({c: domain.make_expert(c) for c in contexts})
    result = rollout(domain, contexts, experts, num_episodes=20, seed=2024, window=1)
    success = compute_swing_up_success(result.observations, domain.config).reshape(7, 20)
    assert (success.mean(axis=1) >= 0.95).all(), success.mean(axis=1)
    # Balanced episodes earn far more than hanging still (about -2 per step, -800 per episode);
    # the 100 g tip takes about 1.4 s to swing up, the others about 0.5 s.
    rewards = result.total_rewards.reshape(7, 20)
    assert (rewards[:6][success[:6]] > -150).all() and (rewards[6][success[6]] > -400).all()


def test_an_expert_built_for_a_light_tip_fails_on_heavy_ones():
    """The contexts differ: the 0 g expert's gains and computed torques swing up the 10 g pendulum
    but not the 70 g or 100 g one, while the 100 g expert swings up the bare pendulum (heavy-tip
    experts transfer to lighter tips more easily than the other way round)."""
    domain = FurutaDomain()
    contexts = domain.family.contexts()
    light, heavy = domain.make_expert(contexts[0]), domain.make_expert(contexts[6])
    targets = [contexts[1], contexts[5], contexts[6]]
    result = rollout(domain, targets, ExpertPolicy(light), num_episodes=10, seed=5, window=1)
    success = compute_swing_up_success(result.observations, domain.config).reshape(3, 10)
    assert success[0].all() and success[1].mean() <= 0.3 and not success[2].any()
    result = rollout(domain, [contexts[0]], ExpertPolicy(heavy), num_episodes=10, seed=5, window=1)
    assert compute_swing_up_success(result.observations, domain.config).mean() >= 0.8


def test_observations_stay_within_the_declared_bounds():
    context = FAMILY.contexts()[6]
    env = FurutaEnv(context=context, observation="state")
    expert = FurutaSwingUpExpert(context, env.config)
    for policy in ("expert", "bang"):
        obs, _ = env.reset(seed=1)
        for t in range(env.config.horizon):
            if policy == "expert":
                action = expert(obs[None], step=t)[0]
            else:
                action = np.array([1.0 if (t // 40) % 2 else -1.0])
            obs, *_ = env.step(action)
            assert env.observation_space.contains(obs)


def test_registered_domain():
    domain = get_domain("Furuta")
    assert (domain.observation_dim, domain.action_dim, domain.horizon) == (6, 1, 400)
    assert domain.env_id == "unsure/Furuta-v1" and "unsure/Furuta-v1" in gym.registry
    assert envs.Context.from_mapping("Furuta", {"tip_mass": 0.0}).domain == domain.name
