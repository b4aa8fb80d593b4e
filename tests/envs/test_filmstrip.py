"""``record_filmstrip``: real frames of a policy's episode on all four domains, the same episode
the batched rollout runs, and one-line errors for a bad policy or count."""

from __future__ import annotations

import numpy as np
import pytest

import envs  # noqa: F401  (registers the domains)
from envs.domains import get_domain
from envs.filmstrip import record_filmstrip
from envs.rollouts import ExpertPolicy, rollout
from tests.envs.test_render import needs_gl

# Short horizons: the test compares a closed loop run twice on one machine, and a MuJoCo frame is
# the costly part (a few per episode).
CASES = {
    "SlidingBlock": ("65", {}, {}),
    "Furuta": ("3", {"horizon": 60}, {}),
    "HalfCheetah": ("8", {"horizon": 40}, {"width": 64, "height": 48, "camera_name": "track"}),
    "Swimmer": ("3", {"horizon": 40}, {"width": 64, "height": 48, "camera_name": "track"}),
}
ENV_IDS = {
    "SlidingBlock": "unsure/SlidingBlock-v0",
    "Furuta": "unsure/Furuta-v1",
    "HalfCheetah": "unsure/HalfCheetah-v5",
    "Swimmer": "unsure/Swimmer-v5",
}


def expert_window_policy(domain, context, std: float = 0.1):
    """The context's expert on the newest state of a k = 1 window, with a constant std."""
    expert = domain.make_expert(context)
    step = {"t": 0}

    def policy(windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        actions = expert(windows[:, : domain.observation_dim], step=step["t"])
        step["t"] += 1
        return actions, np.full_like(actions, std)

    return policy


@pytest.mark.parametrize("name", list(CASES))
def test_a_filmstrip_holds_real_frames_of_the_rollouts_episode(name):
    needs_gl(ENV_IDS[name])
    context, domain_options, env_options = CASES[name]
    domain = get_domain(name, **domain_options)
    strip = record_filmstrip(
        domain,
        context,
        expert_window_policy(domain, context),
        window=1,
        seed=7,
        num_frames=4,
        env_options=env_options,
    )
    reference = rollout(
        domain,
        [context],
        ExpertPolicy(domain.make_expert(context)),
        num_episodes=1,
        seed=7,
        window=1,
    )
    assert strip.num_steps == int(reference.num_steps[0]) == domain.horizon
    # The same episode as the batched rollout's episode 0 (same start, same dynamics).
    np.testing.assert_allclose(
        strip.rewards, reference.rewards[0, : strip.num_steps], rtol=1e-7, atol=1e-9
    )
    np.testing.assert_allclose(strip.uncertainty, np.full(strip.num_steps, 0.1), rtol=1e-12)
    assert strip.frames.dtype == np.uint8 and strip.frames.ndim == 4
    assert strip.frames.shape[-1] == 3 and len(strip.frames) == len(strip.frame_steps) == 4
    assert strip.frame_steps[0] == 0 and strip.frame_steps[-1] == strip.num_steps
    assert (np.diff(strip.frame_steps) > 0).all()
    for frame in strip.frames:
        assert frame.std() > 0  # not blank
    # The episode moves: its first and last frames differ.
    assert np.abs(strip.frames[0].astype(int) - strip.frames[-1].astype(int)).sum() > 0
    assert strip.context_label == context and strip.context_id == domain.family.resolve(context).id


def test_a_frame_per_step_ends_with_the_frame_after_the_last_step():
    domain = get_domain("SlidingBlock")
    strip = record_filmstrip(
        domain, "65", expert_window_policy(domain, "65"), window=2, seed=0, num_frames=21
    )
    # 21 frames over a 20-step episode: every step, then the frame after the last one.
    assert list(strip.frame_steps) == list(range(21))


def test_bad_policies_and_counts_are_refused():
    domain = get_domain("SlidingBlock")
    expert = domain.make_expert("65")
    with pytest.raises(ValueError, match=r"must return \(actions, std\)"):
        record_filmstrip(
            domain, "65", lambda w: expert(w[:, :2], step=0), window=1, seed=0, num_frames=3
        )
    with pytest.raises(ValueError, match="num_frames"):
        record_filmstrip(
            domain, "65", expert_window_policy(domain, "65"), window=1, seed=0, num_frames=1
        )
    with pytest.raises(ValueError, match="no listed context labelled"):
        record_filmstrip(domain, "no-such", expert_window_policy(domain, "65"), window=1, seed=0)
