"""The runtime expert format, and every committed MuJoCo expert replaying its recorded episode."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from envs.domains import Expert, get_domain
from envs.experts import (
    ExpertLayerConfig,
    MlpExpert,
    MlpExpertConfig,
    expert_directory,
    find_expert_path,
    list_expert_paths,
    load_expert,
    save_expert,
)

DOMAINS = ("HalfCheetah", "Swimmer")
TRAINED_LABELS = [str(i) for i in range(10)]  # the contexts the paper used
QUALITY_BARS = {"HalfCheetah": 3000.0, "Swimmer": 250.0}  # the bars


def make_synthetic_expert(rng: np.random.Generator, *, log_std: bool = True):
    """A 3 -> 4 -> 2 tanh MLP with observation normalisation (config, tensors)."""
    family = get_domain("Swimmer").family
    context = family.get_context("3")
    tensors = {
        "layers.0.weight": rng.normal(size=(4, 3)).astype(np.float32),
        "layers.0.bias": rng.normal(size=4).astype(np.float32),
        "layers.1.weight": rng.normal(size=(2, 4)).astype(np.float32),
        "layers.1.bias": rng.normal(size=2).astype(np.float32),
        "obs.mean": rng.normal(size=3),
        "obs.var": rng.uniform(0.5, 2.0, size=3),
    }
    if log_std:
        tensors["log_std"] = np.array([-1.0, -2.0], dtype=np.float32)
    config = MlpExpertConfig(
        domain="Swimmer",
        context_id=context.id,
        context_label=context.label,
        context_params=context.as_dict(),
        physics="faithful",
        observation_dim=3,
        action_dim=2,
        layers=(
            ExpertLayerConfig("layers.0.weight", "layers.0.bias", "tanh"),
            ExpertLayerConfig("layers.1.weight", "layers.1.bias", "identity"),
        ),
        observation_mean="obs.mean",
        observation_var="obs.var",
        observation_epsilon=1e-8,
        observation_clip=10.0,
        action_low=(-1.0, -1.0),
        action_high=(1.0, 1.0),
        log_std="log_std" if log_std else None,
        algorithm="PPO" if log_std else "ARS",
    )
    return config, tensors


def reference_mean_actions(tensors, obs):
    """The forward pass written out in float64 (SB3's order of operations)."""
    z = np.clip((obs - tensors["obs.mean"]) / np.sqrt(tensors["obs.var"] + 1e-8), -10, 10)
    h = np.tanh(z @ tensors["layers.0.weight"].T.astype(np.float64) + tensors["layers.0.bias"])
    return h @ tensors["layers.1.weight"].T.astype(np.float64) + tensors["layers.1.bias"]


def test_save_load_round_trip_and_forward_pass(tmp_path):
    rng = np.random.default_rng(0)
    config, tensors = make_synthetic_expert(rng)
    path = save_expert(config, tensors, tmp_path / "context-3")
    assert path.suffix == ".json" and path.with_suffix(".safetensors").is_file()
    expert = load_expert(path)
    assert isinstance(expert, Expert)
    assert expert.config == config and expert.context.label == "3"
    obs = rng.normal(size=(64, 3)) * 3
    want = reference_mean_actions(tensors, obs)
    # float32 network against the float64 reference: analytic tier for float32 arithmetic.
    np.testing.assert_allclose(expert.mean_actions(obs), want, atol=1e-5)
    np.testing.assert_allclose(expert(obs, step=0), np.clip(want, -1, 1), atol=1e-5)
    assert expert(obs, step=5).dtype == np.float64
    # Observation normalisation clips at +-10 standard deviations.
    far = np.full((1, 3), 1e6)
    np.testing.assert_allclose(
        expert.mean_actions(far), reference_mean_actions(tensors, far), atol=1e-5
    )


def test_actions_do_not_depend_on_the_batch(tmp_path):
    """Exact: a row's action is the same alone, in a small batch or in a large one."""
    rng = np.random.default_rng(6)
    config, tensors = make_synthetic_expert(rng)
    wide = dict(tensors)  # a wider hidden layer, where BLAS blocking would differ by batch size
    wide["layers.0.weight"] = rng.normal(size=(256, 3)).astype(np.float32)
    wide["layers.0.bias"] = rng.normal(size=256).astype(np.float32)
    wide["layers.1.weight"] = (rng.normal(size=(2, 256)) / 16).astype(np.float32)
    expert = MlpExpert(config, wide)
    obs = rng.normal(size=(100, 3))
    full = expert.mean_actions(obs)
    np.testing.assert_array_equal(full[:7], expert.mean_actions(obs[:7]))
    np.testing.assert_array_equal(
        full, np.concatenate([expert.mean_actions(obs[i : i + 1]) for i in range(100)])
    )


def test_stochastic_actions_are_seeded_and_use_the_learned_std(tmp_path):
    rng = np.random.default_rng(1)
    config, tensors = make_synthetic_expert(rng)
    path = save_expert(config, tensors, tmp_path / "context-3")
    obs = np.zeros((4000, 3))
    a = load_expert(path, stochastic=True, seed=7, clip_actions=False)(obs, step=0)
    b = load_expert(path, stochastic=True, seed=7, clip_actions=False)(obs, step=0)
    c = load_expert(path, stochastic=True, seed=8, clip_actions=False)(obs, step=0)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    mean = load_expert(path).mean_actions(obs[:1])[0]
    # Monte Carlo tier: 4000 samples of N(mean, exp(log_std)).
    np.testing.assert_allclose(a.mean(axis=0), mean, atol=0.1)
    np.testing.assert_allclose(a.std(axis=0), np.exp([-1.0, -2.0]), rtol=0.1)
    clipped = load_expert(path, stochastic=True, seed=7, action_std=5.0)(obs, step=0)
    assert clipped.min() >= -1 and clipped.max() <= 1


def test_experts_without_learned_std_need_one_for_sampling(tmp_path):
    config, tensors = make_synthetic_expert(np.random.default_rng(2), log_std=False)
    path = save_expert(config, tensors, tmp_path / "context-3")
    with pytest.raises(ValueError, match="pass action_std"):
        load_expert(path, stochastic=True, seed=0)
    expert = load_expert(path, stochastic=True, seed=0, action_std=0.2)
    assert expert(np.zeros((2, 3)), step=0).shape == (2, 2)
    with pytest.raises(ValueError, match="stochastic experts only"):
        load_expert(path, seed=0)


def test_time_feature_column_is_dropped(tmp_path):
    rng = np.random.default_rng(3)
    config, tensors = make_synthetic_expert(rng)
    path = save_expert(config, tensors, tmp_path / "context-3")
    plain, timed = load_expert(path), load_expert(path, time_feature=True)
    obs = rng.normal(size=(5, 3))
    with_time = np.column_stack([obs, np.full(5, 0.123)])
    np.testing.assert_array_equal(timed(with_time, step=123), plain(obs, step=123))
    assert timed.observation_dim == 4


def test_bad_inputs_raise_clear_errors(tmp_path):
    rng = np.random.default_rng(4)
    config, tensors = make_synthetic_expert(rng)
    path = save_expert(config, tensors, tmp_path / "context-3")
    expert = load_expert(path)
    with pytest.raises(ValueError, match="B x 3"):
        expert(np.zeros(3), step=0)
    with pytest.raises(ValueError, match="NaN"):
        expert(np.full((1, 3), np.nan), step=0)
    with pytest.raises(ValueError, match="step"):
        expert(np.zeros((1, 3)), step=-1)
    with pytest.raises(ValueError, match="lack tensor"):
        save_expert(config, {k: v for k, v in tensors.items() if k != "obs.var"}, tmp_path / "x")
    bad = dict(tensors, **{"layers.1.weight": np.zeros((2, 5), dtype=np.float32)})
    with pytest.raises(ValueError, match="shape"):
        save_expert(config, bad, tmp_path / "y")
    with pytest.raises(ValueError, match="need"):
        load_expert(tmp_path / "missing.json")
    data = json.loads(path.read_text())
    data["format_version"] = 99
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="format version"):
        load_expert(path)
    with pytest.raises(ValueError, match="unknown activation"):
        ExpertLayerConfig("w", None, "gelu")


def test_find_expert_path_reports_what_is_available(tmp_path):
    config, tensors = make_synthetic_expert(np.random.default_rng(5))
    save_expert(config, tensors, tmp_path / "context-3")
    family = get_domain("Swimmer").family
    assert find_expert_path("Swimmer", family.get_context("3"), tmp_path).name == "context-3.json"
    with pytest.raises(ValueError, match="available: context-3"):
        find_expert_path("Swimmer", family.get_context("4"), tmp_path)


# -- the committed experts ----------------------------------------------------------------------

COMMITTED = [(d, p) for d in DOMAINS for p in list_expert_paths(d)]


@pytest.mark.parametrize("domain_name", DOMAINS)
def test_every_paper_context_has_a_committed_expert(domain_name):
    labels = [p.stem.removeprefix("context-") for p in list_expert_paths(domain_name)]
    assert labels == TRAINED_LABELS, f"missing experts in {expert_directory(domain_name)}"


@pytest.mark.parametrize(
    ("domain_name", "path"), COMMITTED, ids=[f"{d}-{p.stem}" for d, p in COMMITTED]
)
def test_committed_expert_replays_its_recorded_check_episode(domain_name, path):
    """One short seeded deterministic episode against the return recorded at export.

    Tolerance: MuJoCo and the float32 MLP are deterministic on one machine (here the match is
    exact), but other CPUs / BLAS builds may round differently and 100 steps of contact dynamics
    amplify that, so the check allows 1e-4 relative (plus 1e-3 absolute).
    """
    domain = get_domain(domain_name)
    expert = load_expert(path)
    assert expert.config.domain == domain_name and expert.physics == "faithful"
    context = domain.family.resolve(expert.context)
    assert domain.family.label_of(context) == path.stem.removeprefix("context-")
    recorded = expert.config.evaluation["check_episode"]
    batched = domain.make_batched_env([context], horizon=recorded["num_steps"])
    obs = batched.reset([recorded["seed"]])
    total = 0.0
    for t in range(recorded["num_steps"]):
        obs, rewards, _, truncated = batched.step(expert(obs, step=t))
        total += float(rewards[0])
    assert truncated.all()
    assert total == pytest.approx(recorded["return"], rel=1e-4, abs=1e-3)
    # The recorded own-context score (10 seeded deterministic 1000-step episodes) meets the
    # issue's bar; reports/experts/ re-measures every score from the committed weights.
    evaluation = expert.config.evaluation
    assert evaluation["quality_bar"] == QUALITY_BARS[domain_name]
    own = evaluation["own_context"]
    assert own["num_steps"] == 1000 and len(own["returns"]) == 10
    assert own["mean_return"] == pytest.approx(np.mean(own["returns"]))
    assert own["mean_return"] >= QUALITY_BARS[domain_name] and evaluation["passed"]


@pytest.mark.parametrize("domain_name", DOMAINS)
def test_domain_make_expert_returns_the_committed_expert(domain_name):
    domain = get_domain(domain_name)
    paths = list_expert_paths(domain_name)
    if not paths:
        pytest.fail(f"no committed {domain_name} experts")
    expert = domain.make_expert(domain.family.get_context("0"))
    assert expert.context == domain.family.get_context("0")
    obs = domain.make_batched_env(["0", "0"]).reset([0, 1])
    actions = expert(obs, step=0)
    assert actions.shape == (2, domain.action_dim)
    assert np.all(np.abs(actions) <= 1)
    # Time-feature domains hand the expert one more column, which it drops.
    timed = get_domain(domain_name, time_feature=True)
    timed_obs = timed.make_batched_env(["0"]).reset([0])
    np.testing.assert_array_equal(
        timed.make_expert("0")(timed_obs, step=0), expert(timed_obs[:, :-1], step=0)
    )
    with pytest.raises(ValueError, match="no committed"):
        domain.make_expert(domain.family.get_context("15"))


def test_physics_mismatch_is_refused_where_the_modes_differ():
    consistent = get_domain("HalfCheetah", physics="consistent")
    consistent.make_expert("0")  # the modes agree on the default context
    with pytest.raises(ValueError, match="allow_physics_mismatch"):
        consistent.make_expert("1")
    assert consistent.make_expert("1", allow_physics_mismatch=True).physics == "faithful"


REPORT = Path(__file__).resolve().parents[2] / "reports" / "experts" / "experts.json"


@pytest.mark.parametrize("domain_name", DOMAINS)
def test_committed_transfer_matrix_matches_the_committed_experts(domain_name):
    """reports/experts/ (scripts/evaluate_experts.py) is regenerated with the experts: it has a
    row for every committed expert and a column for every paper context, and its diagonal
    reproduces the own-context returns recorded in each expert's JSON at export (same seeds, same
    weights; the tolerance allows another CPU's rounding)."""
    report = json.loads(REPORT.read_text())
    transfer = report["domains"][domain_name]["transfer"]
    committed = {p.stem.removeprefix("context-"): p for p in list_expert_paths(domain_name)}
    assert sorted(transfer, key=int) == sorted(committed, key=int)
    for label, path in committed.items():
        assert sorted(transfer[label], key=int) == TRAINED_LABELS
        recorded = load_expert(path).config.evaluation["own_context"]
        assert report["seeds"] == recorded["seeds"] and report["num_steps"] == 1000
        np.testing.assert_allclose(transfer[label][label], recorded["returns"], rtol=1e-4)
