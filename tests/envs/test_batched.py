"""Lock-step bookkeeping of the batched envs, with a toy env whose rows terminate early."""

from types import MappingProxyType

import numpy as np
import pytest
from gymnasium.error import ResetNeeded

from envs import Context, rollout
from envs.batched import LockstepBatchedEnv
from envs.contexts import ListedContextFamily


class _CountdownBatchedEnv(LockstepBatchedEnv):
    """State: steps left; each step adds the action to a running total; a row terminates when its
    countdown reaches zero. Reward = the action."""

    state_dim = 2
    action_dim = 1

    def __init__(self, contexts, horizon=6):
        super().__init__(contexts, horizon=horizon)

    def _sample_initial_state(self, row, rng):
        return np.array([float(self.contexts[row]["steps"]), rng.uniform()])

    def _check_initial_states(self, states):
        if (states[:, 0] < 1).any():
            raise ValueError("countdown must start at >= 1")

    def _advance(self, states, actions):
        next_states = states.copy()
        next_states[:, 0] -= 1
        next_states[:, 1] += actions[:, 0]
        return next_states, actions[:, 0].copy(), next_states[:, 0] <= 0

    def _observe(self, states):
        return states.copy()


class _CountdownFamily(ListedContextFamily):
    """Countdowns of 1 to 9 steps."""

    domain = "Countdown"
    parameter_names = ("steps",)
    parameter_bounds = MappingProxyType({"steps": (1.0, 9.0)})
    default_label = "1"

    def _listed_params(self):
        return ((str(s), {"steps": float(s)}) for s in range(1, 10))

    def default_params(self, params):
        return dict(params)

    def distance(self, context, training):
        return min(abs(context["steps"] - c["steps"]) for c in training)


class _CountdownDomain:
    name, env_id, observation_dim, action_dim, horizon = "Countdown", "-", 2, 1, 6
    family = _CountdownFamily()

    def make_batched_env(self, contexts, **options):
        return _CountdownBatchedEnv(contexts, **options)


def _contexts(*steps):
    return [Context.from_mapping("Countdown", {"steps": s}) for s in steps]


def test_terminated_rows_stand_still_with_zero_reward():
    env = _CountdownBatchedEnv(_contexts(2, 4, 9))
    env.reset([0, 1, 2])
    history = [env.step(np.ones((3, 1))) for _ in range(4)]
    terminated = np.stack([h[2] for h in history])
    rewards = np.stack([h[1] for h in history])
    # Row 0 ends at step 2 (index 1), row 1 at step 4; terminated is true only on that step.
    np.testing.assert_array_equal(terminated[:, 0], [False, True, False, False])
    np.testing.assert_array_equal(terminated[:, 1], [False, False, False, True])
    np.testing.assert_array_equal(rewards[:, 0], [1, 1, 0, 0])
    np.testing.assert_array_equal(history[-1][0][0], history[1][0][0])  # stood still
    assert not any(h[3].any() for h in history)
    _, rewards, terminated, _ = env.step(np.ones((3, 1)))
    assert rewards.tolist() == [0.0, 0.0, 1.0] and not terminated.any()
    assert env.step(np.ones((3, 1)))[3].tolist() == [False, False, True]  # the horizon
    with pytest.raises(ResetNeeded):
        env.step(np.ones((3, 1)))


def test_all_rows_terminated_needs_reset():
    env = _CountdownBatchedEnv(_contexts(1, 2))
    env.reset([0, 0])
    assert env.step(np.zeros((2, 1)))[2].tolist() == [True, False]
    assert env.step(np.zeros((2, 1)))[2].tolist() == [False, True]
    with pytest.raises(ResetNeeded):
        env.step(np.zeros((2, 1)))
    obs = env.reset([3, 4])
    assert obs[:, 0].tolist() == [1.0, 2.0] and env.num_steps == 0


def test_truncation_marks_only_running_rows():
    env = _CountdownBatchedEnv(_contexts(1, 9), horizon=3)
    env.reset([0, 0])
    env.step(np.zeros((2, 1)))
    env.step(np.zeros((2, 1)))
    _, _, terminated, truncated = env.step(np.zeros((2, 1)))
    assert truncated.tolist() == [False, True] and not terminated.any()


def test_rollout_stops_terminated_rows():
    result = rollout(
        _CountdownDomain(),
        _contexts(2, 5),
        lambda w: np.full((w.shape[0], 1), 0.5),
        num_episodes=2,
        seed=0,
        window=1,
    )
    np.testing.assert_array_equal(result.num_steps, [2, 2, 5, 5])
    np.testing.assert_array_equal(result.terminated, [True, True, True, True])
    np.testing.assert_array_equal(result.total_rewards, [1.0, 1.0, 2.5, 2.5])
    assert [ep.terminated for ep in result.episodes()] == [True] * 4
    assert np.isnan(result.rewards[0, 2:]).all() and np.isnan(result.observations[0, 3:]).all()


def test_reset_validation():
    env = _CountdownBatchedEnv(_contexts(2))
    with pytest.raises(ValueError, match="countdown must start"):
        env.reset_to(np.array([[0.0, 0.0]]))
    with pytest.raises(ValueError, match=r"initial states must be 1 x 2"):
        env.reset_to(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="NaN or inf"):
        env.reset_to(np.array([[1.0, np.nan]]))
    with pytest.raises(TypeError, match="seed must be a non-negative integer"):
        env.reset([True])
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*63 - 1\]"):
        env.reset([-1])
    with pytest.raises(TypeError, match="Context objects"):
        _CountdownBatchedEnv(["a"])
