"""The HalfCheetah and Swimmer domains and their batched env."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.error import ResetNeeded

from envs.domains import get_domain
from envs.mujoco_envs import SwimmerContextEnv


@pytest.mark.parametrize(
    ("name", "obs_dim", "act_dim"), [("HalfCheetah", 17, 6), ("Swimmer", 8, 2)]
)
def test_domains_are_registered_with_their_dimensions(name, obs_dim, act_dim):
    domain = get_domain(name)
    assert (domain.observation_dim, domain.action_dim, domain.horizon) == (obs_dim, act_dim, 1000)
    assert get_domain(name, time_feature=True).observation_dim == obs_dim + 1
    env = domain.make_env(domain.family.get_context("5"))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (obs_dim,)
    with pytest.raises(ValueError, match="physics must be one of"):
        get_domain(name, physics="exact")


def test_batched_env_matches_single_envs_and_truncates():
    domain = get_domain("Swimmer", physics="consistent")
    contexts = [domain.family.get_context(label) for label in ("0", "4", "9")]
    batched = domain.make_batched_env(contexts, horizon=5)
    obs = batched.reset([0, 1, 2])
    assert obs.shape == (3, 8) and obs.dtype == np.float64
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, (3, 2)) for _ in range(5)]
    outputs = [batched.step(a) for a in actions]
    for row, context in enumerate(contexts):
        env = SwimmerContextEnv(context=context, physics="consistent")
        single, _ = env.reset(seed=row)
        np.testing.assert_array_equal(single, obs[row])
        for t in range(5):
            single, reward, *_ = env.step(actions[t][row])
            np.testing.assert_array_equal(single, outputs[t][0][row])
            assert outputs[t][1][row] == reward
    assert [bool(out[3].all()) for out in outputs] == [False] * 4 + [True]
    assert not any(out[2].any() for out in outputs)  # these envs never terminate
    with pytest.raises(ResetNeeded, match="truncated at the horizon"):
        batched.step(actions[0])
    np.testing.assert_array_equal(batched.reset([0, 1, 2]), obs)  # a reset starts again


def test_batched_env_rejects_bad_input():
    domain = get_domain("HalfCheetah")
    batched = domain.make_batched_env(["0", "1"])
    with pytest.raises(ResetNeeded, match="before step"):
        batched.step(np.zeros((2, 6)))
    with pytest.raises(ValueError, match=r"one seed per row \(2\)"):
        batched.reset([0])
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*63 - 1\]"):
        batched.reset([0, -1])
    with pytest.raises(TypeError, match="seed must be a non-negative integer"):
        batched.reset([0, True])
    batched.reset([0, 1])
    with pytest.raises(ValueError, match="shape"):
        batched.step(np.zeros((2, 5)))
    with pytest.raises(ValueError, match="NaN"):
        batched.step(np.full((2, 6), np.nan))
    with pytest.raises(ValueError, match="at least one context"):
        domain.make_batched_env([])
