"""Env specs rebuild their env: Gymnasium's JSON round trip and Minari's DataCollector."""

from __future__ import annotations

import gc
import json

import gymnasium as gym
import minari  # the "datasets" extra (make installs it); DataCollector also needs jax and h5py
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec

import envs  # noqa: F401  (registers the domains and Gymnasium ids)
from envs.domains import get_domain

# Options that differ from the defaults, so that the round trip has to carry them.
OPTIONS = {
    "SlidingBlock": {"horizon": 5, "discretisation": "thakur2019"},
    "Furuta": {"horizon": 5, "observation": "state"},
    "HalfCheetah": {"horizon": 5, "physics": "consistent", "time_feature": True},
    "Swimmer": {"horizon": 5, "physics": "consistent"},
}


@pytest.mark.parametrize("name", list(OPTIONS))
@pytest.mark.parametrize("form", ["Context", "int", "label", "mapping"])
def test_gymnasium_spec_json_round_trip_rebuilds_the_same_env(name, form):
    domain = get_domain(name)
    listed = domain.family.contexts()[2]
    given = {"Context": listed, "int": 2, "label": listed.label, "mapping": listed.as_dict()}[form]
    env = gym.make(domain.env_id, context=given)
    text = env.spec.to_json()
    assert json.loads(text)["kwargs"]["context"] == listed.as_dict()  # the parameters, as JSON
    again = gym.make(EnvSpec.from_json(text))
    assert again.unwrapped.context == listed and again.unwrapped.context.label == listed.label
    # Through the domain, with options: they travel with the context.
    env = domain.make_env(given, **OPTIONS[name])
    again = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert again.unwrapped.context == listed
    assert again.spec.to_json() == env.spec.to_json()
    first, _ = env.reset(seed=3)
    second, _ = again.reset(seed=3)
    np.testing.assert_array_equal(first, second)
    env.close()
    again.close()


def test_a_context_between_listed_ones_round_trips():
    domain = get_domain("SlidingBlock")
    env = domain.make_env({"mass": 12.5})
    again = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert again.unwrapped.context["mass"] == 12.5 and again.unwrapped.context.label is None


# minari 0.5.4's DataCollector.close() deletes its temporary directory with shutil.rmtree and
# leaves the TemporaryDirectory object to warn when it is garbage collected; the test collects it
# while this filter is active, so that nothing warns later in another test.
@pytest.mark.filterwarnings("ignore:Implicitly cleaning up <TemporaryDirectory:ResourceWarning")
@pytest.mark.parametrize("name", list(OPTIONS))
def test_minari_data_collector_dataset_recovers_the_env(name, tmp_path, monkeypatch):
    """``minari.DataCollector`` on an env built from a Context object writes a dataset whose
    ``recover_environment`` rebuilds the env of that context (datasets go to a tmp dir)."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    domain = get_domain(name)
    context = domain.family.contexts()[1]
    collector = minari.DataCollector(domain.make_env(context, **OPTIONS[name]))
    collector.action_space.seed(0)
    for seed in (0, 1):
        collector.reset(seed=seed)
        truncated = False
        while not truncated:
            *_, truncated, _ = collector.step(collector.action_space.sample())
    dataset = collector.create_dataset(
        dataset_id=f"unsure/{name.lower()}-test/random-v0",
        algorithm_name="random",
        # Minari warns (an error here) about each metadata field left out.
        code_permalink="tests/envs/test_specs.py",
        author="unsure",
        author_email="unsure@localhost",
        description=f"random actions in {context}",
        eval_env=collector.spec,
    )
    collector.close()
    del collector
    gc.collect()
    assert dataset.total_episodes == 2 and dataset.total_steps == 10
    recovered = dataset.recover_environment()
    assert recovered.unwrapped.context == context
    episode = next(dataset.iterate_episodes())
    obs, _ = recovered.reset(seed=0)
    np.testing.assert_array_equal(obs, episode.observations[0])
    num_steps, truncated = 0, False
    while not truncated:  # the recovered env keeps the 5-step horizon
        *_, truncated, _ = recovered.step(recovered.action_space.sample())
        num_steps += 1
    assert num_steps == 5
    recovered.close()
    assert minari.load_dataset(f"unsure/{name.lower()}-test/random-v0").total_episodes == 2
