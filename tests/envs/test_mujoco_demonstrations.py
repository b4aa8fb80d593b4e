"""``collect_demonstrations`` with the committed MuJoCo experts, as with the LQR experts."""

from __future__ import annotations

import numpy as np
import pytest

from envs.demonstrations import collect_demonstrations
from envs.domains import get_domain
from envs.experts import list_expert_paths


@pytest.mark.parametrize("domain_name", ["HalfCheetah", "Swimmer"])
def test_demonstrations_of_the_committed_experts(domain_name):
    if not list_expert_paths(domain_name):
        pytest.fail(f"no committed {domain_name} experts")
    domain = get_domain(domain_name)
    context = domain.family.get_context("0")
    episodes = collect_demonstrations(domain, context, num_episodes=2, seed=3, horizon=40)
    again = collect_demonstrations(domain, context, num_episodes=2, seed=3, horizon=40)
    expert = domain.make_expert(context)
    assert len(episodes) == 2
    for episode, repeat in zip(episodes, again, strict=True):
        assert episode.context_id == context.id and episode.num_steps == 40
        assert episode.observations.shape == (41, domain.observation_dim)
        np.testing.assert_array_equal(episode.observations, repeat.observations)
        # The recorded actions are the deterministic expert's actions on the recorded states.
        np.testing.assert_array_equal(episode.actions, expert(episode.observations[:-1], step=0))
    # Replaying the actions in a single env seeded like the episode gives the same rewards.
    env = domain.make_env(context)
    obs, _ = env.reset(seed=episodes[0].seed)
    np.testing.assert_array_equal(obs, episodes[0].observations[0])
    rewards = [env.step(a)[1] for a in episodes[0].actions]
    np.testing.assert_allclose(rewards, episodes[0].rewards, rtol=0, atol=0)


def test_stochastic_demonstrations_are_seeded():
    """The original demonstrations were samples of the Gaussian PPO policy."""
    domain = get_domain("HalfCheetah")
    if not list_expert_paths("HalfCheetah"):
        pytest.fail("no committed HalfCheetah experts")
    context = domain.family.get_context("0")

    def collect(seed: int):
        expert = domain.make_expert(context, stochastic=True, seed=seed)
        return collect_demonstrations(domain, context, expert, num_episodes=2, seed=0, horizon=20)

    first, second, other = collect(1), collect(1), collect(2)
    np.testing.assert_array_equal(first[0].actions, second[0].actions)
    assert not np.array_equal(first[0].actions, other[0].actions)
    mean = domain.make_expert(context)(first[0].observations[:-1], step=0)
    assert not np.allclose(first[0].actions, mean)
