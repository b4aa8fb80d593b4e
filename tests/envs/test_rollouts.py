"""Batched rollouts: seeding, uncertainty records, the monitor, summaries and bad policies."""

import numpy as np
import pytest

from envs import ExpertPolicy, rollout
from envs.rollouts import derive_episode_seeds
from envs.sliding_block import SlidingBlockDomain, SlidingBlockEnv

DOMAIN = SlidingBlockDomain()
CONTEXTS = [DOMAIN.family.make_context(mass=m) for m in (5.0, 65.0, 90.0)]


class _LinearGaussianPolicy:
    """Acts on the newest state of the window; its std grows with |x| (known in closed form)."""

    def __call__(self, windows):
        state = windows[:, -2:]
        actions = -0.01 * state[:, :1] - 0.05 * state[:, 1:]
        return actions, 0.1 + np.abs(state[:, :1])


def test_seeds_are_deterministic_shared_across_contexts_and_prefix_stable():
    seeds = derive_episode_seeds(7, 5)
    np.testing.assert_array_equal(seeds, derive_episode_seeds(7, 5))
    np.testing.assert_array_equal(seeds[:3], derive_episode_seeds(7, 3))
    assert len(set(seeds.tolist())) == 5 and not np.array_equal(seeds, derive_episode_seeds(8, 5))
    result = rollout(DOMAIN, CONTEXTS, _LinearGaussianPolicy(), num_episodes=5, seed=7, window=2)
    np.testing.assert_array_equal(result.episode_seeds, np.tile(seeds, 3))
    np.testing.assert_array_equal(result.episode_indices, np.tile(np.arange(5), 3))
    # Common random numbers: episode e starts in the same state in every context.
    starts = result.observations[:, 0].reshape(3, 5, 2)
    np.testing.assert_array_equal(starts[0], starts[1])
    # ...which is the single env's start under that seed.
    np.testing.assert_array_equal(starts[0, 2], SlidingBlockEnv().reset(seed=int(seeds[2]))[0])
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*63 - 1\]"):
        derive_episode_seeds(-1, 2)
    # A wrong type is a TypeError, as everywhere (a bool would run as seed 1).
    for bad in (True, 1.0, "1", None):
        with pytest.raises(TypeError, match="seed must be a non-negative integer"):
            derive_episode_seeds(bad, 2)


def test_same_seed_same_result_and_records():
    first = rollout(DOMAIN, CONTEXTS, _LinearGaussianPolicy(), num_episodes=4, seed=1, window=2)
    again = rollout(DOMAIN, CONTEXTS, _LinearGaussianPolicy(), num_episodes=4, seed=1, window=2)
    for name in ("observations", "actions", "rewards", "std", "uncertainty"):
        np.testing.assert_array_equal(getattr(first, name), getattr(again, name))
    assert first.observations.shape == (12, 21, 2) and first.std.shape == (12, 20, 1)
    assert first.active.all() and (first.num_steps == 20).all()
    # sigma_t is the mean std over action dims of the window's newest state.
    expected = 0.1 + np.abs(first.observations[:, :20, 0])
    np.testing.assert_allclose(first.uncertainty, expected, rtol=1e-15)
    np.testing.assert_allclose(first.total_rewards, first.rewards.sum(axis=1))
    np.testing.assert_allclose(first.uncertainty_sums, expected.sum(axis=1))
    np.testing.assert_allclose(first.uncertainty_means, expected.mean(axis=1))
    assert list(first.context_ids[:4]) == ["SlidingBlock[mass=5]"] * 4
    episodes = first.episodes()
    assert len(episodes) == 12 and episodes[5].context_id == "SlidingBlock[mass=65]"
    assert episodes[5].total_reward == pytest.approx(first.total_rewards[5])
    columns = first.to_columns(include_observations=True)
    assert set(columns) >= {"context_id", "episode", "seed", "step", "reward", "uncertainty"}
    assert all(len(v) == 12 * 20 for v in columns.values())
    assert {"action_0", "std_0", "observation_0", "observation_1"} <= set(columns)
    summaries = first.summaries()
    np.testing.assert_array_equal(summaries["total_reward"], first.total_rewards)


def test_monitor_stops_rows_before_they_act():
    stop_at = np.array([3, 20, 0, 7, 20, 12])

    def monitor(step, uncertainty):
        assert uncertainty.shape == (6,)
        return stop_at == step

    result = rollout(
        DOMAIN,
        CONTEXTS[:2],
        _LinearGaussianPolicy(),
        num_episodes=3,
        seed=0,
        window=2,
        monitor=monitor,
    )
    expected_steps = np.minimum(stop_at, 20)
    np.testing.assert_array_equal(result.num_steps, expected_steps)
    np.testing.assert_array_equal(result.stopped_by_monitor, stop_at < 20)
    np.testing.assert_array_equal(result.active.sum(axis=1), expected_steps)
    for b, n in enumerate(expected_steps):
        assert np.isnan(result.rewards[b, n:]).all() and np.isfinite(result.rewards[b, :n]).all()
        assert np.isfinite(result.observations[b, : n + 1]).all()
        assert np.isnan(result.observations[b, n + 1 :]).all()
        if n < 20:  # the triggering uncertainty is kept
            assert (
                np.isfinite(result.uncertainty[b, n])
                and np.isnan(result.uncertainty[b, n + 1 :]).all()
            )
    lengths = [ep.num_steps for ep in result.episodes()]
    assert lengths == expected_steps.tolist()
    # Stopped rows do not change the others: same as an unmonitored run on the running rows.
    free = rollout(DOMAIN, CONTEXTS[:2], _LinearGaussianPolicy(), num_episodes=3, seed=0, window=2)
    np.testing.assert_array_equal(result.rewards[1], free.rewards[1])
    np.testing.assert_allclose(result.uncertainty_sums[0], free.uncertainty[0, :3].sum())


def test_experts_roll_out_through_the_adapter():
    experts = {c: DOMAIN.make_expert(c) for c in CONTEXTS}
    result = rollout(DOMAIN, CONTEXTS, ExpertPolicy(experts), num_episodes=2, seed=4, window=3)
    assert result.std is None and result.uncertainty is None and result.uncertainty_sums is None
    for b in range(6):
        expert = experts[result.contexts[b]]
        for t in (0, 7):
            np.testing.assert_array_equal(
                result.actions[b, t], expert(result.observations[b, t][None], step=t)[0]
            )
    # A bare Expert is wrapped automatically and used for every row (transfer).
    transfer = rollout(DOMAIN, CONTEXTS, experts[CONTEXTS[1]], num_episodes=2, seed=4, window=1)
    np.testing.assert_array_equal(transfer.actions[2:4], result.actions[2:4])
    assert not np.array_equal(transfer.actions[:2], result.actions[:2])
    with pytest.raises(ValueError, match="no expert for contexts"):
        rollout(
            DOMAIN,
            CONTEXTS,
            ExpertPolicy({CONTEXTS[0]: experts[CONTEXTS[0]]}),
            num_episodes=1,
            seed=0,
            window=1,
        )
    with pytest.raises(ValueError, match="monitor needs a policy that returns a std"):
        rollout(
            DOMAIN,
            CONTEXTS,
            ExpertPolicy(experts),
            num_episodes=1,
            seed=0,
            window=1,
            monitor=lambda t, u: np.zeros(3, bool),
        )


def test_horizon_and_initial_states():
    starts = np.array([[1.0, -1.0], [0.0, 2.0]])
    result = rollout(
        DOMAIN,
        CONTEXTS[:1],
        _LinearGaussianPolicy(),
        num_episodes=2,
        seed=0,
        window=2,
        horizon=5,
        initial_states=starts,
    )
    assert result.rewards.shape == (2, 5)
    np.testing.assert_array_equal(result.observations[:, 0], starts)
    with pytest.raises(ValueError, match="conflicts with env_options"):
        rollout(
            DOMAIN,
            CONTEXTS,
            _LinearGaussianPolicy(),
            num_episodes=1,
            seed=0,
            window=2,
            horizon=5,
            env_options={"horizon": 6},
        )


@pytest.mark.parametrize(
    ("policy", "match"),
    [
        (lambda w: np.zeros((w.shape[0], 2)), r"actions of shape \(3, 1\)"),
        (lambda w: np.full((w.shape[0], 1), np.nan), "NaN or inf actions"),
        (lambda w: (np.zeros((w.shape[0], 1)), -np.ones((w.shape[0], 1))), "std is negative"),
        (lambda w: (np.zeros((w.shape[0], 1)),) * 3, r"must be \(actions, std\)"),
    ],
)
def test_bad_policies_raise_value_error(policy, match):
    with pytest.raises(ValueError, match=match):
        rollout(DOMAIN, CONTEXTS, policy, num_episodes=1, seed=0, window=2)


def test_bad_arguments():
    with pytest.raises(ValueError, match="num_episodes must be an integer >= 1"):
        rollout(DOMAIN, CONTEXTS, _LinearGaussianPolicy(), num_episodes=0, seed=0, window=2)
    with pytest.raises(TypeError, match="num_episodes must be an integer >= 1"):
        rollout(DOMAIN, CONTEXTS, _LinearGaussianPolicy(), num_episodes=True, seed=0, window=2)
    with pytest.raises(ValueError, match="no contexts"):
        rollout(DOMAIN, [], _LinearGaussianPolicy(), num_episodes=1, seed=0, window=2)
    with pytest.raises(ValueError, match="window must be an integer >= 1"):
        rollout(DOMAIN, CONTEXTS, _LinearGaussianPolicy(), num_episodes=1, seed=0, window=0)
    with pytest.raises(ValueError, match="monitor must return a bool array"):
        rollout(
            DOMAIN,
            CONTEXTS,
            _LinearGaussianPolicy(),
            num_episodes=1,
            seed=0,
            window=2,
            monitor=lambda t, u: np.zeros(2, bool),
        )
