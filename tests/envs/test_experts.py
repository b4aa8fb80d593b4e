"""The runtime expert format; every committed MuJoCo expert checked open loop and statistically."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from envs.domains import Expert, get_domain
from envs.errors import LoadError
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
from envs.experts.check_data import (
    CHECK_SEED,
    check_data_path,
    closed_loop_returns,
    load_check_data,
    record_check_data,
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


# Relative bands within which the mean and the median return of an expert's recorded episodes
# (the seeds of its own-context score) must come back on any machine. The closed loop amplifies
# float32 rounding, which differs between CPUs, so the episodes diverge from the recorded ones and
# the statistics move by the spread of the returns. Measure the spread (fresh seeds; a row per
# expert):
#   OMP_NUM_THREADS=1 .venv/bin/python -c "from envs.experts.check_data import \
#       measure_return_spread as m; [print(r) for r in m(range(20000, 20060))]"
# Swimmer (a linear policy) has a narrow unimodal spread: its band is many standard deviations of
# a ten-episode mean and still inside the gap to the bar. HalfCheetah returns are wider, and some
# experts now and then flip over (a return near zero), which costs a ten-episode mean up to a
# tenth: the mean's band leaves room for two such falls plus twice the standard deviation of a
# ten-episode mean of the other returns (with three falls the weakest expert is below the bar
# anyway); the median ignores a few falls, so its band is tighter, about twice the largest
# deviation of a ten-episode median from the recorded one in that measurement.
RETURN_BANDS = {
    "HalfCheetah": {"mean": 0.25, "median": 0.10},
    "Swimmer": {"mean": 0.05, "median": 0.05},
}
# Open-loop tolerance of the float32 network on recorded inputs. Another CPU sums the float32
# products in another order, which moves an output by a few float32 roundings; the tolerance is
# over ten times the distance between the float32 outputs and a float64 evaluation of the same
# weights (written out in reference_mean_actions above), and a whole layer scaled by 1 + 1e-4
# moves the outputs by more than it.
ACTION_RTOL = ACTION_ATOL = 1e-5


@pytest.mark.parametrize(
    ("domain_name", "path"), COMMITTED, ids=[f"{d}-{p.stem}" for d, p in COMMITTED]
)
def test_committed_expert_reproduces_its_recorded_actions_open_loop(domain_name, path):
    """The network's actions on the recorded observations (its check-seed episode) are the
    recorded ones to a float32 tolerance; the clip to the action bounds applies on top."""
    domain = get_domain(domain_name)
    expert = load_expert(path)
    assert expert.config.domain == domain_name and expert.physics == "faithful"
    context = domain.family.resolve(expert.context)
    assert domain.family.label_of(context) == path.stem.removeprefix("context-")
    recorded = load_check_data(path)
    actions = expert.mean_actions(recorded.observations)
    np.testing.assert_allclose(actions, recorded.mean_actions, rtol=ACTION_RTOL, atol=ACTION_ATOL)
    low, high = np.array(expert.config.action_low), np.array(expert.config.action_high)
    np.testing.assert_allclose(
        expert(recorded.observations, step=0),
        np.clip(recorded.mean_actions, low, high),
        rtol=ACTION_RTOL,
        atol=ACTION_ATOL,
    )


@pytest.mark.slow  # ten 1000-step episodes per expert
@pytest.mark.parametrize(
    ("domain_name", "path"), COMMITTED, ids=[f"{d}-{p.stem}" for d, p in COMMITTED]
)
def test_committed_expert_closed_loop_returns_match_the_recorded_score(domain_name, path):
    """The ten seeded deterministic 1000-step episodes of the recorded own-context score, run
    again: their mean meets the issue's bar, and their mean and median lie within
    ``RETURN_BANDS`` of the recorded ones (statistics: the episodes diverge across CPUs)."""
    evaluation = load_expert(path).config.evaluation
    bar = QUALITY_BARS[domain_name]
    assert evaluation["quality_bar"] == bar
    own = evaluation["own_context"]
    assert own["num_steps"] == 1000 and len(own["returns"]) == len(own["seeds"]) == 10
    assert own["mean_return"] == pytest.approx(np.mean(own["returns"]))
    assert own["mean_return"] >= bar and evaluation["passed"]
    returns = closed_loop_returns(path, own["seeds"], num_steps=own["num_steps"])
    bands = RETURN_BANDS[domain_name]
    assert np.mean(returns) >= bar, returns
    assert np.mean(returns) == pytest.approx(own["mean_return"], rel=bands["mean"]), returns
    recorded_median = np.median(own["returns"])
    assert np.median(returns) == pytest.approx(recorded_median, rel=bands["median"]), returns


def test_check_data_records_the_network_on_its_episode_and_refuses_damaged_files(tmp_path):
    """Recording again on one machine gives the committed observations' layout and the network's
    own outputs on them; a damaged, foreign or mis-shaped file is refused naming the file."""
    source = list_expert_paths("Swimmer")[0]
    path = tmp_path / source.name
    shutil.copy(source, path)
    shutil.copy(source.with_suffix(".safetensors"), path.with_suffix(".safetensors"))
    npz = record_check_data(path)
    assert npz == check_data_path(path) and npz.name == f"{source.stem}.check.npz"
    data = load_check_data(path)
    committed = load_check_data(source)
    assert data.observations.shape == committed.observations.shape
    assert data.mean_actions.dtype == np.float32
    np.testing.assert_array_equal(
        data.mean_actions, load_expert(path).mean_actions(data.observations).astype(np.float32)
    )
    # Its first row is the reset observation of the check seed.
    first = get_domain("Swimmer").make_batched_env([load_expert(path).context]).reset([CHECK_SEED])
    np.testing.assert_array_equal(data.observations[0], first[0])

    good = {"observations": data.observations, "mean_actions": data.mean_actions}
    damaged = {  # what is written in place of the file -> what the error says
        "missing": (None, "is missing"),
        "truncated": (npz.read_bytes()[:100], "is not a readable .npz"),
        "foreign": (b"not a zip file at all", "is not a readable .npz"),
        "one array": (data.observations, "single array"),
        "pickled": (dict(good, observations=np.array([{}], dtype=object)), "not a readable"),
        "keys": ({"observations": data.observations}, r"holds \['observations'\]"),
        "dtype": (dict(good, mean_actions=data.mean_actions.astype(np.float64)), "float32"),
        "shape": (dict(good, observations=data.observations[:, :3]), "do not fit"),
        "nan": (dict(good, observations=np.full_like(data.observations, np.nan)), "NaN"),
    }
    for content, problem in damaged.values():
        npz.unlink(missing_ok=True)
        if isinstance(content, bytes):
            npz.write_bytes(content)
        elif isinstance(content, dict):
            with open(npz, "wb") as fh:  # a file object: numpy would append ".npz" to a name
                np.savez(fh, **content)
        elif content is not None:
            with open(npz, "wb") as fh:
                np.save(fh, content)
        with pytest.raises(LoadError, match=f"load_check_data: {re.escape(str(npz))} .*{problem}"):
            load_check_data(path)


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
    row for every committed expert and a column for every paper context, its diagonal runs the
    seeds of each expert's recorded own-context score, and the diagonal's mean and median lie
    within ``RETURN_BANDS`` of the recorded ones (the report may come from another CPU than the
    training run, where the same seeds give other episodes) and meet the bar."""
    report = json.loads(REPORT.read_text())
    transfer = report["domains"][domain_name]["transfer"]
    committed = {p.stem.removeprefix("context-"): p for p in list_expert_paths(domain_name)}
    assert sorted(transfer, key=int) == sorted(committed, key=int)
    bands = RETURN_BANDS[domain_name]
    for label, path in committed.items():
        assert sorted(transfer[label], key=int) == TRAINED_LABELS
        recorded = load_expert(path).config.evaluation["own_context"]
        assert report["seeds"] == recorded["seeds"] and report["num_steps"] == 1000
        own = transfer[label][label]
        assert len(own) == len(recorded["seeds"]) and np.mean(own) >= QUALITY_BARS[domain_name]
        assert np.mean(own) == pytest.approx(recorded["mean_return"], rel=bands["mean"])
        assert np.median(own) == pytest.approx(np.median(recorded["returns"]), rel=bands["median"])
