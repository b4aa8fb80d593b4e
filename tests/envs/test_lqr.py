"""LQR: discretisation, Riccati equations, and optimality of the finite-horizon gains in the env."""

import numpy as np
import pytest
from scipy.signal import cont2discrete

from envs.lqr import (
    compute_dare_residual,
    discretise_zero_order_hold,
    solve_finite_horizon_lqr,
    solve_infinite_horizon_lqr,
)
from envs.sliding_block import (
    SlidingBlockBatchedEnv,
    SlidingBlockConfig,
    SlidingBlockContextFamily,
    SlidingBlockLQRExpert,
    compute_linear_policy_cost_to_go,
    make_sliding_block_matrices,
)

MASSES = np.arange(1.0, 101.0)
DISCRETISATIONS = ("zoh", "thakur2019")


@pytest.mark.parametrize("mass", [1.0, 7.5, 65.0, 100.0])
def test_zero_order_hold_matches_scipy_and_closed_form(mass):
    for config in (SlidingBlockConfig(), SlidingBlockConfig(dt=0.1, force_gain=1.0)):
        dt, gain = config.dt, config.force_gain
        a_c = np.array([[0.0, 1.0], [0.0, 0.0]])
        b_c = np.array([[0.0], [gain / mass]])
        a, b = discretise_zero_order_hold(a_c, b_c, dt)
        a_ref, b_ref, *_ = cont2discrete((a_c, b_c, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
        np.testing.assert_allclose(a, a_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b, b_ref, rtol=0, atol=1e-12)
        # The env's closed form x' = x + dt v + g dt^2/(2m) u, v' = v + g dt/m u.
        a_env, b_env = make_sliding_block_matrices(mass, config)
        np.testing.assert_allclose(a_env, a, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b_env, b, rtol=0, atol=1e-12)


def test_thakur2019_matrices_are_the_original_update():
    a, b = make_sliding_block_matrices(65.0, SlidingBlockConfig(discretisation="thakur2019"))
    np.testing.assert_array_equal(a, [[1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_array_equal(b, [[0.0], [0.1 / 65.0]])


@pytest.mark.parametrize("discretisation", DISCRETISATIONS)
def test_dare_gains_satisfy_riccati_and_stabilise_every_mass(discretisation):
    config = SlidingBlockConfig(discretisation=discretisation)
    q, r = config.state_cost_matrix, config.force_cost_matrix
    worst_residual, worst_radius = 0.0, 0.0
    for mass in MASSES:
        a, b = make_sliding_block_matrices(mass, config)
        solution = solve_infinite_horizon_lqr(a, b, q, r)
        worst_residual = max(
            worst_residual, np.abs(compute_dare_residual(a, b, q, r, solution.dare_solution)).max()
        )
        gain = np.linalg.solve(
            r + b.T @ solution.dare_solution @ b, b.T @ solution.dare_solution @ a
        )
        np.testing.assert_allclose(solution.gain, gain, rtol=1e-12)
        worst_radius = max(worst_radius, np.abs(np.linalg.eigvals(a - b @ solution.gain)).max())
    assert worst_residual < 1e-8
    assert worst_radius < 1.0


@pytest.mark.parametrize("discretisation", DISCRETISATIONS)
def test_finite_horizon_gains_satisfy_their_recursion(discretisation):
    config = SlidingBlockConfig(discretisation=discretisation)
    q, r = config.state_cost_matrix, config.force_cost_matrix
    for mass in (1.0, 65.0, 100.0):
        a, b = make_sliding_block_matrices(mass, config)
        sol = solve_finite_horizon_lqr(a, b, q, r, 20)
        assert sol.horizon == 20 and np.all(sol.cost_to_go[-1] == 0)
        for t in range(20):
            m = q + sol.cost_to_go[t + 1]
            # Stationarity of the one-step problem and the (non-Joseph) Riccati update.
            np.testing.assert_allclose(
                (r + b.T @ m @ b) @ sol.gains[t], b.T @ m @ a, rtol=1e-10, atol=1e-8
            )
            p = a.T @ m @ a - a.T @ m @ b @ sol.gains[t]
            np.testing.assert_allclose(sol.cost_to_go[t], p, rtol=1e-10, atol=1e-8)
        # The last gain is the one-step-greedy gain for the post-step cost.
        np.testing.assert_allclose(sol.gains[-1], np.linalg.solve(r + b.T @ q @ b, b.T @ q @ a))


def _simulated_episode_rewards(mass, config, gains, initial_states):
    """Summed env rewards of the linear policy ``u_t = -gains[t] s`` (forces in newtons)."""
    env = SlidingBlockBatchedEnv(
        [SlidingBlockContextFamily().make_context(mass=mass)] * len(initial_states), config
    )
    obs = env.reset_to(initial_states)
    total = np.zeros(len(initial_states))
    for t in range(config.horizon):
        actions = -(obs @ gains[t].T) / config.force_limit
        assert np.abs(actions).max() < 1.0  # the force limit never binds here
        obs, rewards, _, _ = env.step(actions)
        total += rewards
    return total


@pytest.mark.parametrize("discretisation", DISCRETISATIONS)
def test_finite_horizon_expert_is_optimal_for_the_episode(discretisation):
    """In the env itself: the finite-horizon gains' summed reward equals -s0' P0 s0 and is at least
    that of the DARE gain and of perturbed gains, for every listed mass."""
    config = SlidingBlockConfig(discretisation=discretisation)
    q, r = config.state_cost_matrix, config.force_cost_matrix
    rng = np.random.default_rng(0)
    starts = np.vstack([rng.uniform(-5, 5, size=(6, 2)), [[5.0, 5.0], [-5.0, 2.0]]])
    family = SlidingBlockContextFamily()
    strict_gaps = []
    for mass in MASSES:
        context = family.make_context(mass=mass)
        finite = SlidingBlockLQRExpert(context, config, gains="finite_horizon")
        infinite = SlidingBlockLQRExpert(context, config)
        a, b = finite.a, finite.b
        finite_gains = finite.solution.gains
        best = _simulated_episode_rewards(mass, config, finite_gains, starts)
        value = -np.einsum("bi,ij,bj->b", starts, finite.solution.cost_to_go[0], starts)
        np.testing.assert_allclose(best, value, rtol=1e-10, atol=1e-8)
        np.testing.assert_allclose(finite.episode_cost_matrix(), finite.solution.cost_to_go[0])
        stationary = np.repeat(infinite.solution.gain[None], config.horizon, axis=0)
        competitors = [stationary]
        for scale in (0.9, 1.1):
            competitors.append(finite_gains * scale)
        competitors.append(
            finite_gains + rng.normal(0, 0.05, size=finite_gains.shape) * np.abs(finite_gains)
        )
        for gains in competitors:
            rewards = _simulated_episode_rewards(mass, config, gains, starts)
            assert (best >= rewards - 1e-9 * np.abs(rewards)).all()
            # ...and as matrices: P_other - P_0 is positive semi-definite.
            gap = (
                compute_linear_policy_cost_to_go(a, b, q, r, gains) - finite.solution.cost_to_go[0]
            )
            assert np.linalg.eigvalsh(gap).min() >= -1e-9 * np.abs(gap).max()
        strict_gaps.append(
            (
                _simulated_episode_rewards(mass, config, finite_gains, starts)
                - _simulated_episode_rewards(mass, config, stationary, starts)
            ).max()
        )
    # The DARE gain is not optimal for the 20-step episode (the reason the finite one exists).
    assert max(strict_gaps) > 1.0


def test_lqr_rejects_bad_systems():
    a, b = np.eye(2), np.array([[0.0], [1.0]])
    with pytest.raises(ValueError, match="R must be positive definite"):
        solve_infinite_horizon_lqr(a, b, np.eye(2), np.array([[0.0]]))
    with pytest.raises(ValueError, match="A must be 2 x 2"):
        solve_infinite_horizon_lqr(np.eye(3), b, np.eye(2), np.eye(1))
    with pytest.raises(ValueError, match="horizon must be an integer >= 1"):
        solve_finite_horizon_lqr(a, b, np.eye(2), np.eye(1), 0)
    with pytest.raises(TypeError, match="horizon must be an integer >= 1"):
        solve_finite_horizon_lqr(a, b, np.eye(2), np.eye(1), 2.0)
    with pytest.raises(ValueError, match="NaN or inf"):
        solve_finite_horizon_lqr(a * np.nan, b, np.eye(2), np.eye(1), 3)
    with pytest.raises(ValueError, match="dt must be a positive number"):
        discretise_zero_order_hold(np.zeros((2, 2)), b, 0.0)
