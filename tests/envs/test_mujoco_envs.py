"""The HalfCheetah and Swimmer context envs: check_env, determinism, the stock dynamics."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from envs.mujoco_envs import HalfCheetahContextEnv, SwimmerContextEnv
from envs.mujoco_models import PHYSICS_MODES
from tests.envs.mujoco_stock import INFINITE_BOUNDS, stock_half_cheetah


@pytest.mark.filterwarnings(INFINITE_BOUNDS)
@pytest.mark.parametrize("env_id", ["unsure/HalfCheetah-v5", "unsure/Swimmer-v5"])
@pytest.mark.parametrize("label", [str(i) for i in range(20)])
def test_every_context_env_passes_check_env(env_id, label):
    physics = PHYSICS_MODES[int(label) % 2]
    env = gym.make(env_id, context=label, physics=physics, time_feature=int(label) % 3 == 0)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_class", [HalfCheetahContextEnv, SwimmerContextEnv])
def test_context_envs_are_deterministic_under_a_seed(env_class):
    def run(seed: int) -> tuple[np.ndarray, np.ndarray]:
        env = env_class(context="9", physics="consistent")
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        trajectory, rewards = [obs], []
        for _ in range(50):
            obs, reward, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape))
            trajectory.append(obs)
            rewards.append(reward)
        return np.array(trajectory), np.array(rewards)

    first, second, other = run(3), run(3), run(4)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    assert not np.array_equal(first[0], other[0])


def test_default_context_env_matches_the_stock_env_step_for_step():
    """Context 0 is the stock HalfCheetah-v5 dynamics (same XML, same masses)."""
    ours = HalfCheetahContextEnv(context="0")
    stock_model = stock_half_cheetah()
    data = mujoco.MjData(stock_model)
    obs, _ = ours.reset(seed=1)
    # Copy the full integration state (including the solver warm start) into the stock data.
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(ours.model, spec))
    mujoco.mj_getState(ours.model, ours.data, state, spec)
    mujoco.mj_setState(stock_model, data, state, spec)
    rng = np.random.default_rng(0)
    for _ in range(20):
        action = rng.uniform(-1, 1, 6)
        obs, *_ = ours.step(action)
        data.ctrl[:] = action
        mujoco.mj_step(stock_model, data, nstep=5)
    np.testing.assert_allclose(obs, np.concatenate([data.qpos[1:], data.qvel]), atol=1e-9)


def test_mass_contexts_change_the_dynamics():
    def final_obs(label: str, physics: str) -> np.ndarray:
        env = HalfCheetahContextEnv(context=label, physics=physics)
        env.reset(seed=0)
        for _ in range(30):
            obs, *_ = env.step(np.full(6, 0.5))
        return obs

    base = final_obs("0", "faithful")
    assert not np.allclose(base, final_obs("1", "faithful"))
    assert not np.allclose(final_obs("1", "faithful"), final_obs("1", "consistent"))


def test_time_feature_is_appended_and_counts_steps():
    env = SwimmerContextEnv(context="3", time_feature=True)
    assert env.observation_space.shape == (9,)
    obs, _ = env.reset(seed=0)
    assert obs[-1] == 0.0
    for t in range(1, 4):
        obs, *_ = env.step(np.zeros(2))
        assert obs[-1] == pytest.approx(t * 1e-3, abs=1e-15)
    obs, _ = env.reset(seed=0)
    assert obs[-1] == 0.0
    plain = SwimmerContextEnv(context="3")
    np.testing.assert_array_equal(plain.reset(seed=0)[0], obs[:-1])


def test_env_arguments_are_validated():
    with pytest.raises(TypeError, match="xml_file is fixed"):
        SwimmerContextEnv(xml_file="swimmer.xml")
    with pytest.raises(TypeError, match="time_feature must be True or False"):
        SwimmerContextEnv(time_feature=1)
    env = gym.make("unsure/HalfCheetah-v5", context="2", ctrl_cost_weight=0.5)
    assert env.unwrapped._ctrl_cost_weight == 0.5
    assert env.spec.max_episode_steps == 1000
