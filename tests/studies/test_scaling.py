"""The scaling study: its smoke profile through the runner, the alignment of scored windows with
the windows the policy acts on, its aggregates against known answers, and its config."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from studies.config import ConfigError, resolve_config
from studies.registry import get_study
from studies.runner import run_study
from studies.scaling.analysis import fixed_effects_slope, gp_vs_bnn_table, slopes_table
from studies.scaling.config import DOMAIN_SECTIONS
from studies.scaling.trial import (
    check_windows_aligned,
    expert_windows,
    make_candidates,
    training_windows,
    trial_keys,
    visited_windows,
)
from studies.store import load_run
from studies.uncertainty_reward.trial import controller_act, make_domain, run_policy

STUDY = get_study("scaling")
SMOKE = resolve_config(STUDY.config_class, profile=STUDY.profiles["smoke"])


def config_with(*sets: tuple[str, object], profile: str = "smoke"):
    return resolve_config(STUDY.config_class, profile=STUDY.profiles[profile], sets=list(sets))


# -- the smoke profile through the runner ---------------------------------------------------------


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    root = tmp_path_factory.mktemp("scaling")
    summary = run_study(
        STUDY, SMOKE, profile="smoke", out=root / "run", cache_dir=root / "cache", progress=False
    )
    assert summary.complete and not summary.failed, summary.line()
    return load_run(root / "run")


def test_the_smoke_profile_writes_every_table_finite_one_row_per_key(smoke):
    assert set(smoke.tables) == {s.name for s in STUDY.schemas}
    for schema in STUDY.schemas:
        frame = schema.validate(smoke.tables[schema.name])
        assert len(frame), schema.name
        assert not frame.duplicated(list(schema.keys)).any(), schema.name
    keys = trial_keys(SMOKE, {})
    section = SMOKE.sliding_block
    cost, accuracy = smoke.tables["cost"], smoke.tables["accuracy"]
    assert len(cost) == len(keys)
    assert len(accuracy) == len(keys) * len(section.eval_labels)
    assert len(smoke.tables["tuning"]) == len(keys) * SMOKE.num_candidates
    scores = [c for c in accuracy.columns if c.startswith(("heldout_", "visited_"))]
    assert np.isfinite(accuracy[scores].to_numpy(float)).all()
    assert np.isfinite(cost[["fit_time_s", "latency_single_ms", "latency_batch_ms"]]).all().all()
    # One candidate kept per trial, and it is the best on validation by the config's metric.
    tuning = smoke.tables["tuning"]
    trial = ["domain", "window", "num_windows", "family", "seed_index"]
    assert (tuning.groupby(trial)["selected"].sum() == 1).all()
    best = tuning.loc[tuning.groupby(trial)["validation_mse"].idxmin()]
    assert best["selected"].all()


def test_the_exact_gp_gives_way_to_the_sparse_gp_above_its_limit_and_says_so(smoke):
    cost = smoke.tables["cost"].set_index(["family", "num_windows", "window"])
    limit = SMOKE.sliding_block.exact_gp_max_points
    for (family, n, _), row in cost.iterrows():
        if family == "exact_gp":
            assert row["model"] == ("exact_gp" if n <= limit else "sparse_gp")
        if row["model"] in ("exact_gp", "sparse_gp"):
            # The pinned solver is the one that ran (GPyTorch would switch to CG above 800).
            assert row["solver"] == "cholesky" and row["solver_used"] == "cholesky"
        assert pd.isna(row["num_inducing"]) == (row["model"] != "sparse_gp")
        assert row["memory_method"] in ("vmhwm_reset", "ru_maxrss_delta")
    # Above the limit the exact_gp family's fallback is the sparse_gp family's very fit (one
    # seed for both), so the cache serves one from the other.
    tuning = smoke.tables["tuning"]
    keys = ["domain", "window", "num_windows", "seed_index", "candidate"]
    fallback = tuning[(tuning["family"] == "exact_gp") & (tuning["model"] == "sparse_gp")]
    sparse = tuning[tuning["family"] == "sparse_gp"]
    pairs = fallback.merge(sparse, on=keys, suffixes=("_exact", "_sparse"))
    assert len(pairs) == len(fallback) > 0
    assert np.allclose(pairs["validation_mse_exact"], pairs["validation_mse_sparse"])
    assert (
        pairs["late_improvement_exact"].fillna(-1) == pairs["late_improvement_sparse"].fillna(-1)
    ).all()


def test_the_smoke_aggregates_have_slopes_and_the_claim_per_k(smoke):
    slopes = smoke.tables["slopes"]
    assert set(slopes["variable"]) == {"num_windows", "input_dim"}
    # The exact GP's slope against n would mix in its sparse fallback: it has none here.
    exact = slopes[slopes["family"] == "exact_gp"]
    assert "num_windows" not in set(exact["variable"])
    claim = smoke.tables["gp_vs_bnn"]
    section = SMOKE.sliding_block
    per_cell = len(section.windows) + 1  # every k and the change from the smallest to the largest
    assert len(claim) == 2 * len(section.num_windows) * per_cell
    assert np.isfinite(claim["difference"]).all()
    change = claim[claim["window"] == 0].set_index(["num_windows", "evaluation"])
    per_k = claim[claim["window"] > 0].pivot_table(
        index=["num_windows", "evaluation"], columns="window", values="difference"
    )
    expected = per_k[max(section.windows)] - per_k[min(section.windows)]
    assert np.allclose(change.loc[expected.index, "difference"], expected)


# -- alignment: the windows scored are the windows the policy acted on ----------------------------


@pytest.mark.parametrize("window", [1, 3])
def test_the_gp_is_scored_on_exactly_the_windows_it_acted_on(window):
    """The original evaluated its GP on inputs one step off its training windows. Here the
    windows a rollout's policy is given are recorded and compared with the windows the
    evaluation builds from that rollout (with the training windows' builder), and the GP's
    predictive mean at the offline windows is the action it applied."""
    config = config_with(("sliding_block.exact_gp_max_points", 500))
    section = config.sliding_block
    domain = make_domain("SlidingBlock", section)
    inputs, targets = training_windows(
        domain, section, window=window, num_windows=80, run_seed=0, seed_index=0, cache=None
    )
    candidate = make_candidates("exact_gp", section, config, inputs.shape[1], 1, 80)[0]
    assert candidate.model == "exact_gp"
    from inference.fit import fit

    fit(candidate.policy, inputs, targets, config=candidate.fit_config, seed=0, progress=False)
    policy = candidate.policy
    controller = policy.controller(num_samples=4, seed=0)
    contexts = [domain.family.resolve(label) for label in ("10", "65")]
    episodes = run_policy(
        domain,
        controller_act(controller),
        contexts,
        num_episodes=2,
        seed=3,
        window=window,
        record_windows=True,
    )
    offline, rows, steps = visited_windows(episodes.result, window)
    assert len(offline) == int(episodes.result.num_steps.sum())
    check_windows_aligned(episodes.windows, offline, rows, steps)
    assert np.array_equal(episodes.windows[rows, steps], offline)
    mean = policy.predict(torch.from_numpy(offline), num_samples=2, seed=0).mean.double().numpy()
    np.testing.assert_allclose(mean, episodes.result.actions[rows, steps], rtol=1e-6, atol=1e-9)
    # A one-step shift (the original's bug) is caught: by the check, and by the actions.
    shifted = np.roll(offline, 1, axis=0)
    with pytest.raises(RuntimeError, match="differ from the windows the policy acted on"):
        check_windows_aligned(episodes.windows, shifted, rows, steps)
    wrong = policy.predict(torch.from_numpy(shifted), num_samples=2, seed=0).mean.double().numpy()
    assert not np.allclose(wrong, episodes.result.actions[rows, steps], rtol=1e-3, atol=1e-6)


def test_the_training_and_test_windows_come_from_one_builder_and_the_same_rows_at_every_k():
    section = SMOKE.sliding_block
    domain = make_domain("SlidingBlock", section)
    small = training_windows(
        domain, section, window=1, num_windows=50, run_seed=0, seed_index=0, cache=None
    )
    large = training_windows(
        domain, section, window=3, num_windows=50, run_seed=0, seed_index=0, cache=None
    )
    # The same (episode, step) rows: the window's newest state slot is the k = 1 window, and
    # the targets are the same expert actions.
    np.testing.assert_array_equal(large[0][:, -small[0].shape[1] :], small[0])
    np.testing.assert_array_equal(large[1], small[1])
    test = expert_windows(
        domain,
        domain.family.resolve("65"),
        section,
        num_episodes=2,
        window=3,
        seed=7,
        cache=None,
    )
    assert test["inputs"].shape == (2 * domain.horizon, large[0].shape[1])
    assert (test["step"][:: domain.horizon] == 0).all()


# -- the aggregates against known answers ----------------------------------------------------------


def test_the_fixed_effects_slope_recovers_a_known_power_law_per_group():
    x = np.log(np.array([100.0, 1000.0, 10000.0] * 2))
    groups = np.array([0, 0, 0, 1, 1, 1])
    y = 1.5 * x + np.array([0.0, 0.0, 0.0, 4.0, 4.0, 4.0])  # another intercept per group
    weights = np.stack([np.ones(6), np.array([2.0, 0, 1, 1, 1, 3])])
    np.testing.assert_allclose(fixed_effects_slope(x, y, groups, weights), [1.5, 1.5])
    # No variation of x within any group: undefined, not zero.
    assert np.isnan(fixed_effects_slope(x, y, groups, np.array([1.0, 0, 0, 1, 0, 0])))


def test_the_slopes_and_the_claim_are_those_of_tables_built_by_hand():
    rows, accuracy = [], []
    for seed in range(4):
        for n in (100, 1000):
            for k, dim in ((1, 2), (5, 18)):
                for family, exponent in (("exact_gp", 3.0), ("bbb", 1.0)):
                    rows.append(
                        {
                            "domain": "SlidingBlock",
                            "family": family,
                            "model": family,
                            "seed_index": seed,
                            "num_windows": n,
                            "window": k,
                            "input_dim": dim,
                            "fit_time_s": 1e-6 * n**exponent * dim,
                            "latency_single_ms": 0.1 * dim**0.5,
                            "latency_batch_ms": 0.2 * dim**0.5,
                        }
                    )
                    for context in ("a", "b"):
                        # The GP's error grows tenfold per step of k, the BNN's stays.
                        error = 10.0 ** (k - 6 if family == "exact_gp" else -3)
                        accuracy.append(
                            {
                                "domain": "SlidingBlock",
                                "family": family,
                                "model": family,
                                "seed_index": seed,
                                "num_windows": n,
                                "window": k,
                                "input_dim": dim,
                                "context_id": context,
                                "visited_mse": error * (1 + 0.1 * seed),
                                "heldout_mse": error,
                            }
                        )
    slopes = slopes_table(pd.DataFrame(rows), num_resamples=50, confidence_level=0.9, seed=0)
    slope = slopes.set_index(["family", "measure", "variable"])["slope"]
    assert slope[("exact_gp", "fit_time_s", "num_windows")] == pytest.approx(3.0)
    assert slope[("bbb", "fit_time_s", "num_windows")] == pytest.approx(1.0)
    assert slope[("bbb", "fit_time_s", "input_dim")] == pytest.approx(1.0)
    assert slope[("bbb", "latency_single_ms", "input_dim")] == pytest.approx(0.5)
    claim = gp_vs_bnn_table(
        pd.DataFrame(accuracy),
        gp_family="exact_gp",
        bnn_family="bbb",
        num_resamples=50,
        confidence_level=0.9,
        seed=0,
    ).set_index(["num_windows", "evaluation", "window"])
    assert claim.loc[(100, "heldout", 1), "difference"] == pytest.approx(-2.0)
    assert claim.loc[(100, "heldout", 5), "difference"] == pytest.approx(2.0)
    change = claim.loc[(100, "visited", 0)]
    assert change["difference"] == pytest.approx(4.0)
    assert change["difference_low"] == pytest.approx(4.0)  # the same change in every seed
    assert change["num_seeds"] == 4 and change["num_contexts"] == 2


def test_a_grid_with_no_slope_and_no_pair_gives_empty_aggregates_that_keep_their_schema():
    # One n and one k: no slope to fit; BBB alone: no GP to pair it with. A run narrowed to
    # such a grid must still finish (its tables validate), not stop on a frame without columns.
    cost = pd.DataFrame(
        [
            {
                "domain": "Swimmer",
                "family": "bbb",
                "model": "bbb",
                "seed_index": seed,
                "num_windows": 200,
                "window": 5,
                "input_dim": 50,
                "fit_time_s": 1.0 + seed,
                "latency_single_ms": 0.1,
                "latency_batch_ms": 0.2,
            }
            for seed in range(3)
        ]
    )
    accuracy = cost.assign(context_id="a", visited_mse=0.1, heldout_mse=0.2)
    slopes = slopes_table(cost, num_resamples=20, confidence_level=0.9, seed=0)
    claim = gp_vs_bnn_table(
        accuracy,
        gp_family="exact_gp",
        bnn_family="bbb",
        num_resamples=20,
        confidence_level=0.9,
        seed=0,
    )
    for name, frame in (("slopes", slopes), ("gp_vs_bnn", claim)):
        assert frame.empty
        assert list(STUDY.schema(name).validate(frame).columns) == list(
            STUDY.schema(name).column_names
        )


def test_the_cost_prose_says_whose_machines_timed_a_run_of_several_sittings():
    from types import SimpleNamespace

    from studies.reports.sections.scaling import _timing_provenance

    one = _timing_provenance(SimpleNamespace(manifest={"sittings": [{}]}))
    assert one == "Timings are of the machine in the manifest, under whatever else it ran."
    several = _timing_provenance(SimpleNamespace(manifest={"sittings": [{}, {}, {}]}))
    assert "this run's 3 sittings" in several and "may compare the machines as well" in several


# -- the config ---------------------------------------------------------------------------------


def test_every_profile_resolves_and_the_paper_profile_spans_the_issues_grid():
    paper = config_with(profile="paper")
    assert paper.num_seeds >= 5 and len(paper.domains) == 4
    assert paper.sliding_block.windows == (1, 2, 5, 10) and paper.swimmer.windows == (1, 2, 5)
    for domain in paper.domains:
        section = paper.section(domain)
        assert max(section.num_windows) > section.exact_gp_max_points >= min(section.num_windows)
        # The paper's pair (Fig. 2) and no more: the reproduction's budget (see its config).
        assert section.families == (paper.claim_gp_family, paper.claim_bnn_family)
    default = config_with(profile="default")
    assert max(default.sliding_block.num_windows) <= default.sliding_block.exact_gp_max_points


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        ((("gp_kernels", ["rbf"]),), "must hold as many candidates"),
        ((("gp_kernels", ["rbf", "cosine"]),), "gp_kernels"),
        ((("sliding_block.windows", [1, 1]),), "must not repeat"),
        ((("sliding_block.num_windows", [0]),), "num_windows"),
        ((("claim_bnn_family", "exact_gp"),), "claim_bnn_family"),
    ],
)
def test_bad_settings_are_refused_in_one_line(sets, message):
    with pytest.raises(ConfigError, match=message) as error:
        config_with(*sets)
    assert "\n" not in str(error.value)


# -- the report --------------------------------------------------------------------------------


def test_the_report_shows_the_claim_the_costs_and_the_fairness_with_the_tables_numbers(smoke):
    from studies.reports.sections import study_headline

    page = smoke.path / "report" / "index.html"
    text = " ".join(page.read_text(encoding="utf-8").split())
    for words in (
        "GP against BNN as the window grows",
        "Cost as n and the input dimension grow",
        "How the comparison was kept fair",
        "Same normalisation",
        "kernels rbf, matern52",
        "exact GP is exact up to 100 windows",
    ):
        assert words in text, words
    figures = {p.name for p in (smoke.path / "report" / "figures").glob("*.png")}
    for stem in ("fig2-slidingblock", "error-by-dimension", "cost-by-n", "cost-by-dimension"):
        assert any(stem in name for name in figures), (stem, figures)
    # The headline is the claim's change row at the largest n the exact GP still fits exactly.
    (statistic,) = study_headline(smoke)
    claim = smoke.tables["gp_vs_bnn"]
    row = claim[(claim["window"] == 0) & (claim["evaluation"] == "visited")]
    row = row[row["num_windows"] <= SMOKE.sliding_block.exact_gp_max_points].iloc[-1]
    assert statistic.value == pytest.approx(row["difference"])
    assert "k = 1 to k = 2" in statistic.label and "n = 60" in statistic.label


def test_the_claim_quotes_the_change_rows_and_judges_by_their_intervals(smoke):
    from studies.reports.claims import study_claims

    [claim] = study_claims(smoke)
    change = smoke.tables["gp_vs_bnn"]
    change = change[(change["window"] == 0) & (change["evaluation"] == "visited")]
    # The claim is judged at each domain's largest n the exact GP still fits exactly.
    config = smoke.manifest["config"]
    claim_n = {}
    for domain, frame in change.groupby("domain"):
        limit = config[DOMAIN_SECTIONS[domain]]["exact_gp_max_points"]
        sizes = sorted(frame["num_windows"].unique())
        claim_n[domain] = ([n for n in sizes if n <= limit] or sizes)[-1]
    change = change[change["num_windows"] == change["domain"].map(claim_n)]
    assert not change.empty
    # Every domain's change is quoted, its interval with it where it has one.
    for row in change.itertuples():
        value = f"{row.difference:.2f}"
        if np.isfinite(row.difference_low):
            value += f" [{row.difference_low:.2f}, {row.difference_high:.2f}]"
        assert f"{value} decades" in claim.measured, (value, claim.measured)
    lows = [r.difference_low for r in change.itertuples() if np.isfinite(r.difference_low)]
    if not lows:  # the smoke profile's one seed gives no interval: nothing to judge by
        assert claim.verdict == "not measured"
    elif all(low > 0 for low in lows):
        assert claim.verdict == "holds" and not claim.why
    elif not any(low > 0 for low in lows):
        assert claim.verdict == "does not hold" and claim.why
    else:
        assert claim.verdict == "partly holds"


@pytest.mark.parametrize(
    ("sides", "verdict", "names"),
    [
        ({"SlidingBlock": None, "Furuta": None}, "not measured", []),
        ({"SlidingBlock": "above", "Furuta": None}, "holds", []),
        ({"SlidingBlock": "above", "Furuta": "0"}, "partly holds", ["SlidingBlock", "Furuta"]),
        ({"SlidingBlock": "0", "Furuta": "below"}, "does not hold", ["SlidingBlock, Furuta"]),
    ],
)
def test_the_claims_why_names_where_the_gp_did_not_fall_behind(sides, verdict, names):
    from studies.reports.sections.scaling import claim_verdict

    got, why = claim_verdict(sides)
    assert got == verdict
    # A why only where the run contradicts the paper, and then it says where, not a conclusion
    # fixed in advance.
    assert bool(why) == (verdict in ("partly holds", "does not hold"))
    for name in names:
        assert name in why
    if verdict == "partly holds":
        assert why.startswith(
            "the GP falls behind with confidence on SlidingBlock but not on Furuta"
        )
