"""Demonstrations: collection (incl. the original's start grid), npz/Parquet round trips, Minari."""

import os

import minari  # the "datasets" extra
import numpy as np
import pytest

from envs import (
    build_window_dataset,
    collect_demonstrations,
    export_minari_dataset,
    load_episodes,
    load_episodes_parquet,
    save_episodes,
    save_episodes_parquet,
)
from envs.domains import get_domain
from envs.furuta import FurutaDomain
from envs.sliding_block import SlidingBlockDomain, get_thakur2019_grid_initial_states

DOMAIN = SlidingBlockDomain()
MASS_65 = DOMAIN.family.make_context(mass=65)


def test_thakur2019_grid_gives_720_windows_per_mass():
    episodes = collect_demonstrations(DOMAIN, MASS_65, initial_states="thakur2019-grid")
    assert len(episodes) == 36 and all(ep.num_steps == 20 for ep in episodes)
    np.testing.assert_array_equal(
        np.stack([ep.observations[0] for ep in episodes]), get_thakur2019_grid_initial_states()
    )
    assert {ep.context_id for ep in episodes} == {"SlidingBlock[mass=65]"}
    expert = DOMAIN.make_expert(MASS_65)
    np.testing.assert_array_equal(
        episodes[7].actions,
        np.concatenate([expert(o[None], step=0) for o in episodes[7].observations[:-1]]),
    )
    data = build_window_dataset(episodes, 5)
    assert data.inputs.shape == (720, 18)


def test_seeded_collection_is_deterministic_and_uses_the_given_expert():
    first = collect_demonstrations(DOMAIN, MASS_65, None, 4, 11)
    again = collect_demonstrations(DOMAIN, MASS_65, None, 4, 11)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.observations, b.observations)
        assert a.seed == b.seed
    finite = DOMAIN.make_expert(MASS_65, gains="finite_horizon")
    optimal = collect_demonstrations(DOMAIN, MASS_65, finite, 4, 11)
    assert sum(ep.total_reward for ep in optimal) >= sum(ep.total_reward for ep in first)
    with pytest.raises(ValueError, match="give num_episodes"):
        collect_demonstrations(DOMAIN, MASS_65)
    with pytest.raises(ValueError, match="but 36 initial states"):
        collect_demonstrations(DOMAIN, MASS_65, None, 5, initial_states="thakur2019-grid")
    with pytest.raises(ValueError, match="unknown initial-state set"):
        collect_demonstrations(DOMAIN, MASS_65, None, initial_states="grid")
    with pytest.raises(ValueError, match="has no named initial states"):
        furuta = FurutaDomain()
        collect_demonstrations(
            furuta, furuta.family.contexts()[0], initial_states="thakur2019-grid"
        )


def test_noise_injected_demonstrations_label_the_expert_action_at_visited_states():
    expert = DOMAIN.make_expert(MASS_65)
    clean = collect_demonstrations(DOMAIN, MASS_65, None, 3, 4)
    noisy = collect_demonstrations(DOMAIN, MASS_65, None, 3, 4, action_noise=0.05)
    again = collect_demonstrations(DOMAIN, MASS_65, None, 3, 4, action_noise=0.05)
    assert all(ep.expert_actions is None for ep in clean)
    for ep, twin, ref in zip(noisy, again, clean, strict=True):
        np.testing.assert_array_equal(ep.actions, twin.actions)  # seeded noise
        np.testing.assert_array_equal(ep.observations[0], ref.observations[0])  # same starts
        # Labels are the expert's action in the state actually visited...
        np.testing.assert_allclose(
            ep.expert_actions, expert(ep.observations[:-1], step=0), rtol=0, atol=1e-15
        )
        # ...while the executed actions carry the clipped noise.
        residual = ep.actions - ep.expert_actions
        assert 0.02 < residual.std() < 0.08 and (np.abs(ep.actions) <= 1).all()
        np.testing.assert_array_equal(ep.targets, ep.expert_actions)
    # The windows' history holds executed actions; the targets are the labels.
    data = build_window_dataset(noisy, 2)
    np.testing.assert_array_equal(data.targets, np.concatenate([ep.expert_actions for ep in noisy]))
    np.testing.assert_array_equal(data.inputs[1, 2:3], noisy[0].actions[0])
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="action_noise must be"):
            collect_demonstrations(DOMAIN, MASS_65, None, 1, 0, action_noise=bad)
    for bad in (True, "0.1"):
        with pytest.raises(TypeError, match="action_noise must be a number"):
            collect_demonstrations(DOMAIN, MASS_65, None, 1, 0, action_noise=bad)


@pytest.mark.parametrize("suffix", [".npz", ".parquet"])
def test_round_trip_without_pickle(tmp_path, suffix):
    episodes = collect_demonstrations(DOMAIN, MASS_65, None, 3, 0, observe_context=True)
    episodes.append(
        collect_demonstrations(DOMAIN, MASS_65, None, 1, 5, horizon=4, observe_context=True)[0]
    )
    episodes += collect_demonstrations(
        DOMAIN, MASS_65, None, 2, 9, action_noise=0.1, observe_context=True
    )
    path = tmp_path / f"demos{suffix}"
    if suffix == ".npz":
        loaded = load_episodes(save_episodes(episodes, path))
    else:
        loaded = load_episodes_parquet(save_episodes_parquet(episodes, path))
    assert len(loaded) == 6
    for got, want in zip(loaded, episodes, strict=True):
        np.testing.assert_array_equal(got.observations, want.observations)
        np.testing.assert_array_equal(got.actions, want.actions)
        np.testing.assert_array_equal(got.rewards, want.rewards)
        if want.expert_actions is None:
            assert got.expert_actions is None
        else:
            np.testing.assert_array_equal(got.expert_actions, want.expert_actions)
        assert (got.context_id, got.seed, got.terminated) == (want.context_id, want.seed, False)


def test_parquet_is_a_plain_table(tmp_path):
    import pyarrow.parquet as pq

    episodes = collect_demonstrations(DOMAIN, MASS_65, None, 2, 0, horizon=3)
    table = pq.read_table(save_episodes_parquet(episodes, tmp_path / "d.parquet"))
    assert table.num_rows == 2 * 4
    assert table.column_names[:5] == ["episode", "step", "context_id", "seed", "terminated"]
    assert table.column("reward").null_count == 2  # the final observation of each episode
    with pytest.raises(ValueError, match="not an unsure episode file"):
        pq.write_table(table.replace_schema_metadata({}), tmp_path / "bare.parquet")
        load_episodes_parquet(tmp_path / "bare.parquet")
    with pytest.raises(ValueError, match=r"must end in \.parquet"):
        save_episodes_parquet(episodes, tmp_path / "d.csv")


def test_minari_export_in_a_given_directory(tmp_path, monkeypatch):
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    episodes = collect_demonstrations(DOMAIN, MASS_65, None, 3, 1, horizon=5)
    dataset = export_minari_dataset(
        episodes,
        tmp_path / "datasets",
        "unsure/sliding-block-mass65/expert-v0",
        domain=DOMAIN,
        context=MASS_65,
        env_options={"horizon": 5},
    )
    assert dataset.total_episodes == 3 and dataset.total_steps == 15
    for got, want in zip(dataset.iterate_episodes(), episodes, strict=True):
        np.testing.assert_array_equal(got.observations, want.observations)
        np.testing.assert_array_equal(got.actions, want.actions)
        np.testing.assert_array_equal(got.rewards, want.rewards)
        assert got.truncations[-1] and not got.terminations.any()
    env = dataset.recover_environment()
    obs, _ = env.reset(seed=episodes[0].seed)
    np.testing.assert_array_equal(obs, episodes[0].observations[0])
    assert env.unwrapped.context == MASS_65 and env.unwrapped.config.horizon == 5
    env.close()
    assert not any(home.iterdir())  # nothing written to the user's home
    assert (tmp_path / "datasets" / "unsure/sliding-block-mass65/expert-v0" / "data").is_dir()
    with pytest.raises(ValueError, match="already exists"):
        export_minari_dataset(
            episodes,
            tmp_path / "datasets",
            "unsure/sliding-block-mass65/expert-v0",
            domain=DOMAIN,
            context=MASS_65,
        )
    other = DOMAIN.family.make_context(mass=5)
    with pytest.raises(ValueError, match="every episode must come from"):
        export_minari_dataset(episodes, tmp_path / "x", "a/b-v0", domain=DOMAIN, context=other)
    assert os.environ.get("MINARI_DATASETS_PATH") is None


@pytest.mark.parametrize(
    ("name", "options"),
    [
        ("SlidingBlock", {"observe_context": True}),
        ("Furuta", {"observation": "state"}),
        ("HalfCheetah", {"physics": "faithful", "time_feature": True}),
        ("Swimmer", {}),
    ],
)
def test_minari_export_recovers_the_env_on_every_domain(name, options, tmp_path, monkeypatch):
    """The export builds its env spec through the domain, so every domain's dataset rebuilds the
    env of its context with the recorded options (datasets in a tmp dir only)."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    domain = get_domain(name)
    context = domain.family.contexts()[1]
    episodes = collect_demonstrations(domain, context, None, 2, 4, horizon=3, **options)
    dataset_id = f"unsure/{name.lower()}-context1/expert-v0"
    dataset = export_minari_dataset(
        episodes,
        tmp_path / "datasets",
        dataset_id,
        domain=domain,
        context=context.label,  # any form of the resolver
        env_options={"horizon": 3, **options},
    )
    assert dataset.total_episodes == 2 and dataset.total_steps == 6
    env = dataset.recover_environment()
    assert env.unwrapped.context == context
    obs, _ = env.reset(seed=episodes[1].seed)
    np.testing.assert_array_equal(obs, episodes[1].observations[0])
    rewards = [env.step(action)[1] for action in episodes[1].actions]
    np.testing.assert_allclose(rewards, episodes[1].rewards, rtol=1e-12, atol=0)
    env.close()
    assert minari.load_dataset(dataset_id).total_steps == 6
