"""``render_mode="rgb_array"`` on all four envs: real frames, checked by Gymnasium's env checker.

MuJoCo renders offscreen through a headless OpenGL (EGL, or OSMesa where EGL is missing). On a
machine with neither the MuJoCo cases skip with the reason; where ``CI`` is set they fail
instead, so CI cannot pass without rendering them.
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import load_env_creator
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker

import envs  # noqa: F401  (registers the env ids)
from envs.mujoco_envs import find_headless_gl
from tests.envs.mujoco_stock import INFINITE_BOUNDS

NUMPY_ENVS = ["unsure/SlidingBlock-v0", "unsure/Furuta-v1"]
MUJOCO_ENVS = ["unsure/HalfCheetah-v5", "unsure/Swimmer-v5"]
OFFSCREEN_MODES = ("rgb_array", "depth_array", "rgbd_tuple")
ALL_ENVS = NUMPY_ENVS + MUJOCO_ENVS


def needs_gl(env_id: str) -> None:
    """Skip (fail under CI) a MuJoCo case when no headless OpenGL is installed."""
    if env_id in MUJOCO_ENVS and not os.environ.get("MUJOCO_GL") and find_headless_gl() is None:
        message = (
            "MuJoCo rendering needs libEGL or libOSMesa (apt-get install libegl1), "
            "or MUJOCO_GL set; neither is available"
        )
        if os.environ.get("CI"):
            pytest.fail(message + " (CI must render the MuJoCo envs)")
        pytest.skip(message)


def make(env_id: str, **kwargs) -> gym.Env:
    needs_gl(env_id)
    # Small MuJoCo frames: the checks below do not need the stock 480 x 480.
    size = {"width": 96, "height": 80} if env_id in MUJOCO_ENVS else {}
    return gym.make(env_id, render_mode="rgb_array", **size, **kwargs)


@pytest.mark.parametrize("env_id", ALL_ENVS)
def test_rgb_array_is_declared_with_a_frame_rate(env_id):
    env = make(env_id)
    try:
        assert "rgb_array" in env.unwrapped.metadata["render_modes"]
        assert env.unwrapped.metadata["render_fps"] > 0
        assert env.unwrapped.render_mode == "rgb_array"
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ALL_ENVS)
def test_frames_are_coloured_images_that_follow_the_state(env_id):
    env = make(env_id)
    try:
        env.reset(seed=3)
        frames = [env.render()]
        rng = np.random.default_rng(0)
        # Full pushes: enough for every env to move visibly within a few steps.
        for _ in range(5):
            env.step(np.sign(rng.uniform(-1, 1, env.action_space.shape)))
        frames.append(env.render())
    finally:
        env.close()
    for frame in frames:
        assert isinstance(frame, np.ndarray)
        assert frame.dtype == np.uint8
        assert frame.ndim == 3
        assert frame.shape[2] == 3
        assert frame.shape[0] >= 64 and frame.shape[1] >= 64
        colours = np.unique(frame.reshape(-1, 3), axis=0)
        assert len(colours) > 1, "blank frame"
    assert not np.array_equal(frames[0], frames[1]), "the frame did not change with the state"


@pytest.mark.filterwarnings(INFINITE_BOUNDS)
@pytest.mark.parametrize("env_id", NUMPY_ENVS)
def test_check_env_passes_with_the_render_mode(env_id):
    """The whole checker, render checks included (it also remakes the env in every declared
    mode through its spec)."""
    env = make(env_id)
    try:
        check_env(env.unwrapped)
    finally:
        env.close()


@pytest.mark.filterwarnings(INFINITE_BOUNDS)
@pytest.mark.parametrize("env_id", MUJOCO_ENVS)
def test_check_env_passes_with_the_offscreen_render_modes(env_id):
    """The checker on the rgb_array env, then its render checks on every offscreen mode. The
    checker's own loop would also open the stock "human" mode, a GLFW window that needs a
    display, which the machines that run this suite do not have."""
    env = make(env_id)
    try:
        check_env(env.unwrapped, skip_render_check=True)
        env_render_passive_checker(env.unwrapped)
    finally:
        env.close()
    for mode in OFFSCREEN_MODES:
        other = env.spec.make(render_mode=mode)
        try:
            other.reset(seed=0)
            env_render_passive_checker(other.unwrapped)
        finally:
            other.close()


@pytest.mark.parametrize("env_id", ALL_ENVS)
def test_an_unknown_render_mode_is_refused(env_id):
    env_class = load_env_creator(gym.spec(env_id).entry_point)
    with pytest.raises(ValueError, match=r"unknown render_mode 'ansi'.*'rgb_array'"):
        env_class(render_mode="ansi")
    # Through gym.make too, which warns about the mode before the env refuses it.
    with (
        pytest.warns(UserWarning, match="not in the possible render_modes"),
        pytest.raises(ValueError, match="unknown render_mode 'ansi'"),
    ):
        gym.make(env_id, render_mode="ansi")


@pytest.mark.parametrize("env_id", NUMPY_ENVS)
def test_render_without_a_mode_returns_none_and_before_reset_refuses(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    assert env.render() is None
    fresh = gym.make(env_id, render_mode="rgb_array").unwrapped
    with pytest.raises(gym.error.ResetNeeded):
        fresh.render()


def test_sliding_block_outside_the_view_is_drawn_at_the_edge():
    """A block beyond twice the start box stays in the picture (at the edge, in another colour)."""
    env = gym.make("unsure/SlidingBlock-v0", render_mode="rgb_array").unwrapped
    env.reset(seed=0, options={"initial_state": [0.0, 0.0]})
    centred = env.render()
    env._batch._states[0] = [1e6, 0.0]  # far outside the view, unreachable from a reset
    edge = env.render()
    assert not np.array_equal(centred, edge)
    assert len(np.unique(edge.reshape(-1, 3), axis=0)) > 1


def test_furuta_frames_differ_between_upright_and_hanging():
    env = gym.make("unsure/Furuta-v1", render_mode="rgb_array").unwrapped
    env.reset(options={"initial_state": [0.0, 0.0, 0.0, 0.0]})
    upright = env.render()
    env.reset(options={"initial_state": [0.0, np.pi, 0.0, 0.0]})
    hanging = env.render()
    height = upright.shape[0]
    # The along-the-arm view (right half): upright draws above the pivot, hanging below it.
    right_top, right_bottom = (
        (slice(0, height // 2 - 10), slice(upright.shape[1] // 2, None)),
        (
            slice(height // 2 + 10, None),
            slice(upright.shape[1] // 2, None),
        ),
    )
    white = np.array([255, 255, 255])
    assert (upright[right_top] != white).any(axis=-1).sum() > (hanging[right_top] != white).any(
        axis=-1
    ).sum()
    assert (hanging[right_bottom] != white).any(axis=-1).sum() > (
        upright[right_bottom] != white
    ).any(axis=-1).sum()
