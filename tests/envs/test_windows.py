"""Temporal windows: the paper's layout, and identical inputs from all three builders."""

import gymnasium as gym
import numpy as np
import pytest

from envs import (
    Episode,
    TemporalWindowWrapper,
    WindowBuffer,
    WindowConfig,
    build_window_dataset,
    compute_window_dim,
    rollout,
)
from envs.furuta import FurutaDomain
from envs.sliding_block import SlidingBlockDomain


def _toy_episode():
    # States s_t = [10 t, 10 t + 1], actions a_t = [100 + t], rewards r_t = -t.
    observations = np.array([[10.0 * t, 10.0 * t + 1] for t in range(5)])
    actions = np.array([[100.0 + t] for t in range(4)])
    return Episode(observations, actions, -np.arange(4.0), context_id="Toy[x=1]", seed=3)


def test_layout_is_oldest_first_and_zero_padded():
    data = build_window_dataset([_toy_episode()], 3)
    assert data.inputs.shape == (4, compute_window_dim(2, 1, 3)) == (4, 10)
    # [s_{t-2}, a_{t-2}, r_{t-2}, s_{t-1}, a_{t-1}, r_{t-1}, s_t]
    np.testing.assert_array_equal(data.inputs[0], [0, 0, 0, 0, 0, 0, 0, 0, 0, 1])
    np.testing.assert_array_equal(data.inputs[1], [0, 0, 0, 0, 0, 1, 100, 0, 10, 11])
    np.testing.assert_array_equal(data.inputs[3], [10, 11, 101, -1, 20, 21, 102, -2, 30, 31])
    np.testing.assert_array_equal(data.targets[:, 0], [100, 101, 102, 103])
    assert list(data.steps) == [0, 1, 2, 3] and set(data.episode_indices) == {0}
    assert list(data.context_ids) == ["Toy[x=1]"] * 4


def test_time_feature_enters_every_state_slot():
    data = build_window_dataset([_toy_episode()], WindowConfig(size=2, time_feature=True))
    assert data.inputs.shape[1] == compute_window_dim(2, 1, WindowConfig(size=2, time_feature=True))
    # [s_{t-1}, t-1 scaled, a_{t-1}, r_{t-1}, s_t, t scaled]; the padded slot is all zeros.
    np.testing.assert_array_equal(data.inputs[0], [0, 0, 0, 0, 0, 0, 1, 0.0])
    np.testing.assert_allclose(data.inputs[2], [10, 11, 1e-3, 101, -1, 20, 21, 2e-3], rtol=0)


def test_paper_input_dimensions():
    # Sliding block: "6 and 18" input dimensions for windows 2 and 5 (Fig. 2 caption).
    assert compute_window_dim(2, 1, 2) == 6 and compute_window_dim(2, 1, 5) == 18
    # MuJoCo with the time feature, window 2: Swimmer 21, HalfCheetah 43.
    config = WindowConfig(size=2, time_feature=True)
    assert compute_window_dim(8, 2, config) == 21 and compute_window_dim(17, 6, config) == 43
    assert compute_window_dim(2, 1, 1) == 2


def test_bad_window_configs():
    with pytest.raises(ValueError, match="window size must be an integer >= 1"):
        WindowConfig(size=0)
    with pytest.raises(TypeError, match="window size must be an integer"):
        WindowConfig(size=2.0)
    with pytest.raises(TypeError, match="window must be an integer"):
        WindowConfig.coerce("2")
    with pytest.raises(TypeError, match="time_feature must be True or False"):
        WindowConfig(time_feature=1)
    with pytest.raises(ValueError, match="no episodes"):
        build_window_dataset([], 2)
    with pytest.raises(ValueError, match="call reset"):
        WindowBuffer(2, 2, 1, 2).windows  # noqa: B018


class _RecordingPolicy:
    """A random window policy that keeps every input it was given (the online windows)."""

    def __init__(self, action_dim, seed):
        self.inputs, self.rng, self.action_dim = [], np.random.default_rng(seed), action_dim

    def __call__(self, windows):
        self.inputs.append(windows.copy())
        return self.rng.uniform(-1, 1, size=(windows.shape[0], self.action_dim))


@pytest.mark.parametrize(
    ("domain", "window"),
    [
        (SlidingBlockDomain(), WindowConfig(size=1)),
        (SlidingBlockDomain(), WindowConfig(size=2)),
        (SlidingBlockDomain(discretisation="thakur2019"), WindowConfig(size=5, time_feature=True)),
        (FurutaDomain(horizon=30), WindowConfig(size=3, time_feature=True)),
    ],
)
def test_dataset_wrapper_and_batched_buffer_agree(domain, window):
    """The same history gives bit-identical inputs offline (dataset), online in the Gymnasium
    wrapper, and online in rollout's batched buffer."""
    contexts = domain.family.contexts()[:2]
    policy = _RecordingPolicy(domain.action_dim, seed=0)
    result = rollout(domain, contexts, policy, num_episodes=2, seed=9, window=window)
    online = np.stack(policy.inputs, axis=1)  # B x T x D
    episodes = result.episodes()
    data = build_window_dataset(episodes, window)
    num_steps = domain.horizon
    np.testing.assert_array_equal(data.inputs.reshape(4, num_steps, -1), online)
    np.testing.assert_array_equal(data.targets.reshape(4, num_steps, -1), result.actions)
    for b, episode in enumerate(episodes):
        env = TemporalWindowWrapper(domain.make_env(result.contexts[b]), window)
        obs, _ = env.reset(seed=int(result.episode_seeds[b]))
        for t in range(num_steps):
            np.testing.assert_array_equal(obs, online[b, t])
            assert env.observation_space.contains(obs)
            obs, reward, *_ = env.step(episode.actions[t])
            assert reward == episode.rewards[t]


def test_wrapper_space_and_zero_padding():
    env = TemporalWindowWrapper(gym.make("unsure/SlidingBlock-v0"), 3)
    assert env.observation_space.shape == (10,)
    obs, _ = env.reset(seed=0)
    assert (obs[:8] == 0).all() and env.observation_space.contains(obs)
    obs2, reward, *_ = env.step(np.array([0.5]))
    np.testing.assert_array_equal(obs2[4:8], [*obs[8:], 0.5, reward])
    with pytest.raises(ValueError, match="1-D Box"):
        TemporalWindowWrapper(gym.make("CartPole-v1"), 2)
