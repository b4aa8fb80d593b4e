"""The uncertainty-versus-reward study: its smoke profile through the runner, a ground truth for
its statistics, and its config (every domain reachable)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from studies.config import ConfigError, field_docs, resolve_config
from studies.registry import get_study
from studies.runner import run_study
from studies.store import load_run
from studies.uncertainty_reward import aggregate, detection_settings
from studies.uncertainty_reward.analysis import correlation_table, detection_table
from studies.uncertainty_reward.config import (
    DOMAIN_SECTIONS,
    FAMILIES,
    DomainSettings,
    FurutaSettings,
    SlidingBlockSettings,
    UncertaintyRewardConfig,
)
from studies.uncertainty_reward.trial import (
    EvaluationContext,
    build_episode_rows,
    evaluation_contexts,
    expert_reference,
    failure_flags,
    make_domain,
    run_policy,
    run_trial,
    summarise_uncertainty,
    training_contexts,
    trial_keys,
)

STUDY = get_study("uncertainty_reward")
SMOKE = resolve_config(STUDY.config_class, profile=STUDY.profiles["smoke"])


def config_with(*sets: tuple[str, object], profile: str = "smoke") -> UncertaintyRewardConfig:
    return resolve_config(STUDY.config_class, profile=STUDY.profiles[profile], sets=list(sets))


# -- the smoke profile through the runner ---------------------------------------------------------


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    root = tmp_path_factory.mktemp("uncertainty_reward")
    summary = run_study(
        STUDY, SMOKE, profile="smoke", out=root / "run", cache_dir=root / "cache", progress=False
    )
    assert summary.complete and not summary.failed, summary.line()
    return root, load_run(root / "run")


@pytest.mark.slow
def test_the_smoke_profile_writes_every_table_one_row_per_key(smoke):
    _, run = smoke
    assert set(run.tables) == {s.name for s in STUDY.schemas}
    for schema in STUDY.schemas:
        frame = run.tables[schema.name]
        assert len(frame), schema.name
        assert not frame.duplicated(list(schema.keys)).any(), schema.name
    episodes = run.tables["episodes"]
    trials = trial_keys(SMOKE, {})
    assert len(run.tables["fits"]) == len(trials)
    # The exact GP gives way to the sparse GP where the data outgrow it, and says so.
    models = run.tables["fits"].set_index(["family", "setting"])["model"]
    assert models[("exact_gp", "single")] == "exact_gp"
    assert models[("exact_gp", "set")] == "sparse_gp"
    assert (
        episodes.loc[episodes["family"] == "exact_gp"].groupby("setting")["model"].first()
        == pd.Series({"set": "sparse_gp", "single": "exact_gp"})
    ).all()
    for key in trials:
        section = SMOKE.section(key["domain"])
        domain = make_domain(key["domain"], section)
        expected = len(evaluation_contexts(domain, section)) * section.num_eval_episodes
        rows = episodes[
            (episodes["domain"] == key["domain"])
            & (episodes["family"] == key["family"])
            & (episodes["setting"] == key["setting"])
        ]
        assert len(rows) == expected
    # Aggregates: every group of the episodes has its rows, the headline numbers are finite.
    groups = episodes.groupby(["domain", "family", "setting"]).ngroups
    assert len(run.tables["correlation"]) == 4 * groups
    assert len(run.tables["signals"]) == 6 * groups
    correlation = run.tables["correlation"]
    assert np.isfinite(correlation[["pearson", "spearman"]].to_numpy()).all()
    inside = correlation.dropna(subset=["spearman_low"])
    assert (inside["spearman_low"] <= inside["spearman"] + 1e-12).all()
    assert (inside["spearman"] <= inside["spearman_high"] + 1e-12).all()
    detection = run.tables["detection"]
    assert set(detection["score"]) == {"sigma_d", "distance", "expert_cost"}
    sliding = detection[detection["domain"] == "SlidingBlock"]
    assert set(sliding["failure_rule"]) == {"optimum_shortfall", "expert_shortfall"}
    assert set(detection.loc[detection["domain"] == "Furuta", "failure_rule"]) == {
        "no_swing_up",
        "expert_shortfall",
    }


@pytest.mark.slow
def test_the_smoke_episodes_are_paired_and_referenced(smoke):
    _, run = smoke
    episodes = run.tables["episodes"]
    where = ["domain", "seed_index", "context_id", "episode"]
    # Every family and setting met the same start states, with the same expert reference.
    spread = episodes.groupby(where)[["start_seed", "expert_reward"]].nunique()
    assert (spread == 1).all().all()
    sliding = episodes[episodes["domain"] == "SlidingBlock"]
    # The finite-horizon LQR is the exact optimum: never beaten by the demonstrator.
    assert (sliding["optimal_reward"] >= sliding["expert_reward"] - 1e-9).all()
    assert np.isclose(sliding["regret"], sliding["expert_reward"] - sliding["reward"]).all()
    training = episodes[episodes["is_training_context"]]
    assert len(training) and (training["distance"] == 0).all()
    assert (episodes.loc[~episodes["is_training_context"], "distance"] > 0).all()
    furuta = episodes[episodes["domain"] == "Furuta"]
    assert furuta["success"].notna().all() and sliding["success"].isna().all()
    assert (furuta["failed"] == ~furuta["success"].astype(bool)).all()
    fired = episodes[episodes["detector_fired"]]
    assert (fired["detector_step"] >= 0).all()
    assert (episodes.loc[~episodes["detector_fired"], "detector_step"] == -1).all()


@pytest.mark.slow
def test_the_smoke_artifacts_hold_posterior_predictive_draws(smoke):
    _, run = smoke
    paths = sorted((run.path / "trials").glob("trial/*/artifacts/posterior_predictive.npz"))
    assert len(paths) == len(trial_keys(SMOKE, {}))
    with np.load(paths[0], allow_pickle=False) as data:
        samples, truth = data["samples"], data["expert_action"]
        assert samples.shape == (SMOKE.artifact_draws, SMOKE.artifact_states, truth.shape[1])
        assert np.isfinite(samples).all() and len(data["context_id"]) == SMOKE.artifact_states
    calibration = run.tables["calibration"]
    coverage = calibration[["coverage_50", "coverage_80", "coverage_90", "coverage_95"]]
    assert ((coverage >= 0) & (coverage <= 1)).all().all()
    # Wider central intervals cover at least as much.
    assert (coverage.diff(axis=1).iloc[:, 1:] >= 0).all().all()


@pytest.mark.slow
def test_seed_0s_single_trials_keep_filmstrips_whose_detector_matches_the_episodes(smoke):
    from lfd.detector import DetectorConfig, replay_detector

    _, run = smoke
    keys = [k for k in trial_keys(SMOKE, {}) if k["setting"] == "single" and k["seed_index"] == 0]
    paths = sorted((run.path / "trials").glob("trial/*/artifacts/filmstrip.npz"))
    assert len(paths) == len(keys) > 0
    for path in paths:
        key = json.loads((path.parent.parent / "trial.json").read_text())["key"]
        section = SMOKE.section(key["domain"])
        with np.load(path, allow_pickle=False) as data:
            assert str(data["trained_context"]) == section.train_single
            assert str(data["untrained_context"]) == section.filmstrip_context
            for role in ("trained", "untrained"):
                frames, sigma = data[f"{role}_frames"], data[f"{role}_sigma"]
                assert frames.dtype == np.uint8 and len(frames) == len(data[f"{role}_frame_steps"])
                assert len(frames) >= SMOKE.filmstrip_frames and frames.std() > 0
                assert np.isfinite(sigma).all() and (sigma > 0).all()
                # The stored decision is the detector's own on the stored trace, at the
                # trial's threshold c * Omega.
                detector = DetectorConfig(
                    c=section.detector_c,
                    m=section.detector_m,
                    t_start=section.detector_t_start,
                    omega_rule=section.detector_omega_rule,
                )
                replay = replay_detector(sigma, detector, omega=float(data["omega"]))
                assert int(data[f"{role}_fire_step"]) == int(replay.fire_step[0])
                assert float(data[f"{role}_threshold"]) == section.detector_c * float(data["omega"])
        fits = run.tables["fits"]
        omega = fits[
            (fits["domain"] == key["domain"])
            & (fits["family"] == key["family"])
            & (fits["setting"] == "single")
            & (fits["seed_index"] == 0)
        ]["omega"]
        assert float(omega.iloc[0]) == float(np.load(path, allow_pickle=False)["omega"])


@pytest.mark.slow
def test_a_second_run_takes_its_fits_from_the_cache_and_gives_the_same_rows(smoke):
    root, run = smoke
    config = config_with(("domains", ["SlidingBlock"]), ("sliding_block.families", ["bbb"]))
    summary = run_study(
        STUDY, config, profile="smoke", out=root / "again", cache_dir=root / "cache", progress=False
    )
    assert summary.complete
    again = load_run(root / "again")
    assert again.tables["fits"]["cache_hit"].all()
    timing = list(STUDY.schema("episodes").timing_columns)
    first = run.tables["episodes"]
    first = first[(first["domain"] == "SlidingBlock") & (first["family"] == "bbb")]
    pd.testing.assert_frame_equal(
        first.drop(columns=timing).reset_index(drop=True),
        again.tables["episodes"].drop(columns=timing).reset_index(drop=True),
    )


# -- a ground truth: uncertainty equal to the regret ---------------------------------------------


class RegretStub:
    """A sliding-block policy that knows its own regret: it acts with the context's expert gain
    scaled by ``1 + eps`` (a linear policy, so its episode cost is ``s0' P s0`` in closed form,
    :func:`envs.sliding_block.compute_linear_policy_cost_to_go`) and reports a constant sigma_t
    of ``(regret + offset) / T``, so that ``sigma_d = regret + offset`` exactly, where the regret
    is its closed-form cost minus the expert's on the same start."""

    def __init__(self, domain, contexts, scales, num_episodes, offset):
        from envs.sliding_block import compute_linear_policy_cost_to_go

        self.horizon = domain.horizon
        self.num_episodes = num_episodes
        self.offset = offset
        self.calls = 0
        self.gains, self.excess = [], []
        config = domain.config
        q, r = config.state_cost_matrix, config.force_cost_matrix
        for context, scale in zip(contexts, scales, strict=True):
            expert = domain.make_expert(context)
            gain = scale * expert.gain(0)
            own = compute_linear_policy_cost_to_go(
                expert.a, expert.b, q, r, np.repeat(gain[None], self.horizon, axis=0)
            )
            self.gains.append(gain / config.force_limit)
            self.excess.append(own - expert.episode_cost_matrix())
        self.regret = None

    def __call__(self, windows):
        states = windows[:, -2:]
        rows = np.arange(len(windows)) // self.num_episodes
        if self.calls % self.horizon == 0:
            excess = np.stack([self.excess[i] for i in rows])
            self.regret = np.einsum("bi,bij,bj->b", states, excess, states)
        self.calls += 1
        gains = np.stack([self.gains[i][0] for i in rows])
        actions = -(states * gains).sum(axis=1, keepdims=True)
        sigma = ((self.regret + self.offset) / self.horizon)[:, None]
        return actions, sigma, sigma


def test_uncertainty_equal_to_regret_gives_spearman_minus_one_and_roc_auc_one():
    config = SMOKE
    section = config.sliding_block
    domain = make_domain("SlidingBlock", section)
    masses = (10.0, 30.0, 65.0, 80.0)
    scales = (1.3, 0.8, 1.0, 1.15)
    evaluation = [
        EvaluationContext(domain.family.resolve(str(int(m))), listed=True, in_continuum=False)
        for m in masses
    ]
    training = training_contexts(domain, section, "single")
    num_episodes, offset = 6, 50.0
    stub = RegretStub(domain, [e.context for e in evaluation], scales, num_episodes, offset)
    episodes = run_policy(
        domain, stub, [e.context for e in evaluation], num_episodes=num_episodes, seed=3, window=2
    )
    reference = expert_reference(
        domain, [e.context for e in evaluation], num_episodes=num_episodes, seed=3, cache=None
    )
    summary = summarise_uncertainty(episodes, section, omega=1.0)
    frame = build_episode_rows(
        domain,
        section,
        evaluation,
        training,
        episodes,
        reference,
        summary,
        omega=1.0,
        model="stub",
        fit_time_s=0.0,
    ).assign(domain="SlidingBlock", family="stub", setting="single", seed_index=0)
    assert (frame["regret"] > -offset).all()
    # The rolled-out expert ran the stub's start states: the table's regret is the closed form.
    np.testing.assert_allclose(frame["sigma_sum_epistemic"], frame["regret"] + offset, rtol=1e-9)

    correlation = correlation_table(frame, num_resamples=200, confidence_level=0.95, seed=0)
    row = correlation.set_index("target").loc["regret_reward"]
    assert row["spearman"] == -1.0 and row["pearson"] == pytest.approx(-1.0, abs=1e-9)
    assert row["spearman_low"] == row["spearman_high"] == -1.0
    assert row["num_contexts"] == len(masses) and row["num_episodes"] == len(frame)

    failed = (frame["regret"] > frame["regret"].median()).to_numpy()
    frame = frame.assign(failed=failed, failed_vs_expert=failed)
    detection = detection_table(
        frame,
        settings=detection_settings(config),
        num_resamples=200,
        confidence_level=0.95,
        seed=0,
    )
    sigma = detection[detection["score"] == "sigma_d"].set_index("failure_rule")
    assert (sigma["roc_auc"] == 1.0).all() and (sigma["pr_auc"] == 1.0).all()
    assert (sigma["roc_auc_low"] == 1.0).all()


def test_failure_rules_compare_with_the_reference_on_the_same_start():
    reward = np.array([-100.0, -160.0, 40.0, 60.0])
    reference = np.array([-100.0, -100.0, 100.0, 100.0])
    nan = np.full(4, np.nan)
    failed, against = failure_flags(
        "optimum_shortfall",
        0.5,
        reward=reward,
        expert_reward=reference,
        optimal_reward=reference,
        success=nan,
    )
    # A cost of 1.6x the reference fails; a reward below half of a positive one fails.
    assert failed.tolist() == [False, True, True, False] and (failed == against).all()
    failed, _ = failure_flags(
        "no_swing_up",
        0.5,
        reward=reward,
        expert_reward=reference,
        optimal_reward=nan,
        success=np.array([1.0, 0.0, 1.0, 0.0]),
    )
    assert failed.tolist() == [False, True, False, True]
    with pytest.raises(ValueError, match="optimum"):
        failure_flags(
            "optimum_shortfall",
            0.5,
            reward=reward,
            expert_reward=reference,
            optimal_reward=nan,
            success=nan,
        )


@pytest.mark.slow
def test_aggregate_reads_only_the_episodes_table(smoke):
    _, run = smoke
    tables = aggregate(SMOKE, {"episodes": run.tables["episodes"]})
    for name in ("correlation", "detection", "signals"):
        expected = run.tables[name]
        pd.testing.assert_frame_equal(
            STUDY.schema(name).validate(tables[name]).reset_index(drop=True),
            expected.reset_index(drop=True),
            check_dtype=False,
        )


# -- the config ----------------------------------------------------------------------------------


def _section_docs(cls: type) -> dict[str, str]:
    docs: dict[str, str] = {}
    for base in reversed(cls.__mro__):
        if dataclasses.is_dataclass(base):
            docs.update({k: v for k, v in field_docs(base).items() if v})
    return docs


def test_every_field_of_every_section_is_documented():
    for cls in (UncertaintyRewardConfig, *(type(SMOKE.section(d)) for d in DOMAIN_SECTIONS)):
        docs = _section_docs(cls)
        missing = [f.name for f in dataclasses.fields(cls) if not docs.get(f.name)]
        assert not missing, f"{cls.__name__}: {missing}"


def test_all_four_domains_are_reachable_and_their_contexts_have_experts():
    config = config_with(("domains", ["SlidingBlock", "Furuta", "HalfCheetah", "Swimmer"]))
    domains = {key["domain"] for key in trial_keys(config, {})}
    assert domains == set(DOMAIN_SECTIONS)
    paper = resolve_config(STUDY.config_class, profile=STUDY.profiles["paper"])
    assert set(paper.domains) == set(DOMAIN_SECTIONS) and paper.num_seeds >= 5
    for name in ("HalfCheetah", "Swimmer"):
        section = paper.section(name)
        domain = make_domain(name, section)
        evaluation = evaluation_contexts(domain, section)
        assert [e.context.label for e in evaluation] == [str(i) for i in range(10)]
        for setting in ("single", "set"):
            for context in training_contexts(domain, section, setting):
                assert context in {e.context for e in evaluation}
        for item in evaluation:
            assert domain.make_expert(item.context).context == item.context
    # The exact GP runs where it is exact; elsewhere the sparse_gp family is the GP (the
    # exact_gp family would fit the same sparse GP again under another name).
    for name in DOMAIN_SECTIONS:
        section = paper.section(name)
        domain = make_domain(name, section)
        assert set(section.families) - {"exact_gp"} == set(FAMILIES) - {"exact_gp"}, name
        largest = max(len(training_contexts(domain, section, s)) for s in ("single", "set")) * (
            section.demos_per_context * domain.horizon
        )
        assert ("exact_gp" in section.families) == (largest <= section.exact_gp_max_points), name


@pytest.mark.slow
def test_a_tiny_swimmer_trial_runs_end_to_end():
    from studies.study import TrialContext

    swimmer = {
        "families": ["bbb"],
        "eval_labels": ["0", "4"],
        "horizon": 30,
        "demos_per_context": 1,
        "num_eval_episodes": 2,
        "num_omega_episodes": 1,
        "hidden_sizes": [8],
        "bnn_epochs": 2,
        "detector_m": 5,
        "detector_t_start": 10,
    }
    config = resolve_config(
        STUDY.config_class,
        profile={**STUDY.profiles["smoke"], "domains": ["Swimmer"], "swimmer": swimmer},
    )
    key = {"domain": "Swimmer", "family": "bbb", "setting": "set", "seed_index": 0}
    output = run_trial(config, key, TrialContext(seed=1, upstream={}, cache=None))
    episodes = STUDY.schema("episodes").validate(output.tables["episodes"].assign(**key))
    assert len(episodes) == 2 * 2 and episodes["success"].isna().all()
    # Swimmer's rule is the shortfall against the expert.
    assert (episodes["failed"] == episodes["failed_vs_expert"]).all()
    calibration = output.tables["calibration"]
    assert set(calibration["context_id"]) == set(episodes["context_id"])


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        ((("furuta.families", ["bbb", "bbb"]),), "must not repeat"),
        ((("furuta.families", ["gp"]),), "families must be one of"),
        ((("furuta.train_set", ["3"]),), "at least two"),
        ((("furuta.failure", "sometimes"),), "failure must be one of"),
        ((("domains", ["Pendulum"]),), "domains must be one of"),
        ((("sliding_block.detector_c", "3"),), "detector_c"),
        ((("swimmer.continuum_num", 3),), "continuum_parameter"),
        ((("furuta.unknown", 3),), "unknown field"),
        ((("artifact_draws", 500),), "artifact_draws"),
    ],
)
def test_bad_configs_are_refused_with_one_line(sets, message):
    with pytest.raises(ConfigError, match=message):
        config_with(*sets)


def test_sections_raise_type_and_value_errors_and_keep_their_domains_defaults():
    with pytest.raises(TypeError):
        DomainSettings(detector_c="3")
    with pytest.raises(ValueError, match="families"):
        DomainSettings(families=("nope",))
    furuta = config_with(("furuta.demos_per_context", 7)).furuta
    assert isinstance(furuta, FurutaSettings)
    assert furuta.demos_per_context == 7 and furuta.failure == "no_swing_up"
    assert SlidingBlockSettings().train_single == "65"
