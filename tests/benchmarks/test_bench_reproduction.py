"""The reproduction's profile on a toy first pass: trial counts of the full profile, the
projection from measured cells, a later stage projected from the first's progress, and the
one-line error for a missing runs directory."""

from __future__ import annotations

import json

import pytest

from benchmarks.bench_reproduction import _worker_seconds, main, profile_study
from studies.reproduce import reproduce
from tests.toy_reproduction import reproduce_toy


@pytest.fixture(scope="module")
def first_pass(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench_reproduction")
    summary = reproduce_toy(root, num_seeds=1)
    assert summary.complete and summary.first_pass
    return root


def _mark_incomplete(run_dir):
    """Edit ``run_dir``'s manifest as an unfinished sitting leaves it."""
    manifest = json.loads((run_dir / "manifest.json").read_text())
    manifest["complete"] = False
    (run_dir / "manifest.json").write_text(json.dumps(manifest))


def test_a_first_pass_projects_the_full_profile_cell_by_cell(first_pass):
    profile = profile_study(first_pass / "runs" / "toy", "toy", "smoke")
    assert profile["study"] == "toy" and profile["complete"]
    rows = {tuple(r["group"]): r for r in profile["rows"]}
    # The smoke profile has 2 seeds; the first pass ran 1 of each cell.
    estimate = [r for g, r in rows.items() if g[0] == "estimate"]
    assert estimate and all(r["trials_total"] == 2 * r["trials_done"] for r in estimate)
    for row in estimate:
        assert row["projected_from"] == "measured cells" and row["cells_unmeasured"] == 0
        assert row["cpu_s_projected"] == pytest.approx(2 * row["cpu_s_done"])
        assert 0 < row["cpu_s_done"] <= row["wall_s_done"] + 0.05
    # The matched stage's keys come from the estimates: scaled by the first stage's progress.
    matched = [r for g, r in rows.items() if g[0] == "matched"]
    assert matched and all(r["trials_total"] == 2 * r["trials_done"] for r in matched)
    assert profile["runner_overhead_s"] >= 0


def test_the_command_prints_the_table_and_writes_json(first_pass, capsys):
    out = first_pass / "profile.json"
    args = ["--runs-dir", str(first_pass / "runs"), "--profile", "smoke", "--out", str(out)]
    args += ["--published-dir", str(first_pass / "nothing published")]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "| toy | estimate" in printed and "projected:" in printed
    data = json.loads(out.read_text())
    assert "benchmarks.bench_reproduction --runs-dir" in data["command"]
    assert data["projected_cpu_s"] == pytest.approx(
        sum(r["cpu_s_projected"] for s in data["studies"] for r in s["rows"])
    )
    # The per-domain summary adds up to the rows (the toy's keys name no domain: one entry).
    assert "| study | domain | trials |" in printed
    (entry,) = data["by_domain"]
    rows = data["studies"][0]["rows"]
    assert entry["study"] == "toy" and entry["domain"] == ""
    assert entry["trials_total"] == sum(r["trials_total"] for r in rows)
    assert entry["cpu_s_projected"] == pytest.approx(data["projected_cpu_s"])


def test_a_missing_runs_dir_is_one_line(tmp_path, capsys):
    assert main(["--runs-dir", str(tmp_path / "none"), "--out", str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err
    assert "is not a directory" in err and len(err.strip().splitlines()) == 1


def test_a_trial_whose_fit_was_cached_is_left_out_of_its_cells_mean(
    first_pass, tmp_path, monkeypatch
):
    import shutil

    import pandas as pd

    import benchmarks.bench_reproduction as bench

    # A copy of the first pass, extended to the full smoke profile: two seeds per cell.
    root = tmp_path / "full"
    shutil.copytree(first_pass, root)
    run_dir = root / "runs" / "toy"
    reproduce(
        studies=("toy",),
        profile="smoke",
        out=root / "paper",
        runs_dir=root / "runs",
        workers=1,
        cache_dir=root / "cache",
        progress=False,
    )
    records = [json.loads(p.read_text()) for p in run_dir.glob("trials/*/*/trial.json")]
    estimates = [r for r in records if r["stage"] == "estimate"]
    cell = bench._cell(estimates[0]["key"])
    pair = [r for r in estimates if bench._cell(r["key"]) == cell]
    assert len(pair) == 2
    warm, cold = pair
    # A fit table that marks the first trial's fit a cache hit (the toy study has none).
    table = pd.DataFrame([{**warm["key"], "cache_hit": True}, {**cold["key"], "cache_hit": False}])
    table.to_parquet(run_dir / "tables" / "fits.parquet")
    monkeypatch.setitem(bench.FIT_TABLES, "toy", ("fits", "fit_time_s"))
    before = {tuple(r["group"]): r for r in profile_study(run_dir, "toy", "smoke")["rows"]}
    group = bench._group_of_cell("estimate", cell)
    row = before[group]
    assert row["trials_cached"] == 1 and row["trials_done"] == row["trials_total"]
    others = [r for r in estimates if bench._group(r["stage"], r["key"]) == group and r not in pair]
    expected = 2 * cold["cpu_time_s"] + sum(r["cpu_time_s"] for r in others)
    assert row["cpu_s_projected"] == pytest.approx(expected)
    # Without the fit table every trial counts.
    monkeypatch.delitem(bench.FIT_TABLES, "toy")
    plain = {tuple(r["group"]): r for r in profile_study(run_dir, "toy", "smoke")["rows"]}
    assert plain[group]["trials_cached"] == 0
    assert plain[group]["cpu_s_projected"] == pytest.approx(plain[group]["cpu_s_done"])


def test_a_run_without_a_manifest_yet_is_profiled_from_its_trials(first_pass, tmp_path):
    import shutil

    # A run in its first sitting (or one killed during it) has trials but no manifest.
    run_dir = tmp_path / "toy"
    shutil.copytree(first_pass / "runs" / "toy", run_dir)
    (run_dir / "manifest.json").unlink()
    shutil.rmtree(run_dir / "tables", ignore_errors=True)
    bare = profile_study(run_dir, "toy", "smoke")
    full = profile_study(first_pass / "runs" / "toy", "toy", "smoke")
    assert not bare["has_manifest"] and full["has_manifest"]
    assert bare["runner_overhead_s"] is None and not bare["complete"]
    strip = ("trials_done", "trials_total", "cpu_s_done", "cpu_s_projected")
    assert [{k: r[k] for k in strip} for r in bare["rows"]] == [
        {k: r[k] for k in strip} for r in full["rows"]
    ]


def test_the_fit_share_reads_the_studys_fit_column(first_pass, tmp_path, monkeypatch):
    import shutil

    import pandas as pd

    import benchmarks.bench_reproduction as bench

    # A study whose trials fit several candidates and keep one (scaling) records the kept
    # fit's time and every candidate's: the share must count every fit the trial paid for.
    run_dir = tmp_path / "toy"
    shutil.copytree(first_pass / "runs" / "toy", run_dir)
    records = [json.loads(p.read_text()) for p in run_dir.glob("trials/*/*/trial.json")]
    estimates = [r for r in records if r["stage"] == "estimate"]
    table = pd.DataFrame(
        [
            {
                **r["key"],
                "fit_time_s": 0.1 * r["wall_time_s"],
                "tuning_time_s": 0.3 * r["wall_time_s"],
            }
            for r in estimates
        ]
    )
    table.to_parquet(run_dir / "tables" / "fits.parquet")
    # The toy's keys name no group field: group its cells by dim, as a study's by family.
    monkeypatch.setattr(bench, "GROUP_FIELDS", ("dim",))
    shares = {}
    for column in ("fit_time_s", "tuning_time_s"):
        monkeypatch.setitem(bench.FIT_TABLES, "toy", ("fits", column))
        rows = profile_study(run_dir, "toy", "smoke")["rows"]
        shares[column] = [r["fit_share"] for r in rows if r["group"][0] == "estimate"]
    assert shares["fit_time_s"] and all(s == pytest.approx(0.1) for s in shares["fit_time_s"])
    assert all(s == pytest.approx(0.3) for s in shares["tuning_time_s"])
    assert bench.FIT_TABLES["scaling"] == ("cost", "tuning_time_s")


def test_the_domain_summary_sums_each_studys_groups_per_domain():
    from benchmarks.bench_reproduction import domain_summary

    def row(group, done, total, cpu, projected, source="measured cells"):
        return {
            "group": group,
            "trials_done": done,
            "trials_total": total,
            "cpu_s_done": cpu,
            "cpu_s_projected": projected,
            "projected_from": source,
        }

    studies = [
        {
            "study": "a",
            "rows": [
                row(["trial", "Furuta", "bbb"], 2, 10, 20.0, 100.0),
                row(["trial", "Furuta", "sparse_gp"], 0, 10, 0.0, 0.0, "nothing measured"),
                row(["trial", "Swimmer", "bbb"], 1, 5, 7.0, 35.0),
            ],
        },
        {"study": "b", "rows": [row(["learner", "Furuta", "naive", "paper"], 1, 1, 3.0, 3.0)]},
    ]
    summary = {(e["study"], e["domain"]): e for e in domain_summary(studies)}
    assert list(summary) == [("a", "Furuta"), ("a", "Swimmer"), ("b", "Furuta")]
    furuta = summary[("a", "Furuta")]
    assert (furuta["trials_done"], furuta["trials_total"]) == (2, 20)
    assert furuta["cpu_s_projected"] == 100.0 and furuta["groups_not_measured"] == 1
    assert summary[("a", "Swimmer")]["groups_not_measured"] == 0


def test_trials_a_narrowed_profile_left_out_are_not_counted(first_pass, monkeypatch):
    import studies.toy
    from studies.registry import get_study

    # The profile drops dimension 3 after the first pass ran it (reproduce narrows the run):
    # its trials stay on disk but are neither done nor projected work of the profile.
    narrowed = {**studies.toy.PROFILES["smoke"], "dims": [2]}
    monkeypatch.setitem(get_study("toy").profiles, "smoke", narrowed)
    rows = {
        r["group"][0]: r for r in profile_study(first_pass / "runs" / "toy", "toy", "smoke")["rows"]
    }
    on_disk = [
        json.loads(p.read_text())
        for p in (first_pass / "runs" / "toy").glob("trials/*/*/trial.json")
    ]
    assert {r["key"]["dim"] for r in on_disk} == {2, 3}
    for stage in ("estimate", "matched"):
        kept = [r for r in on_disk if r["stage"] == stage and r["key"]["dim"] == 2]
        assert rows[stage]["trials_done"] == len(kept) == 1
        assert rows[stage]["trials_total"] == 2
        assert rows[stage]["cpu_s_done"] == pytest.approx(sum(r["cpu_time_s"] for r in kept))


def test_a_published_study_is_profiled_from_its_manifest(first_pass, tmp_path):
    import shutil

    from benchmarks.bench_reproduction import _group_of_tid, profile_published

    # What publishing keeps of a run: its manifest and tables, not its trial directories.
    run_dir = first_pass / "runs" / "toy"
    published = tmp_path / "toy"
    published.mkdir()
    shutil.copy(run_dir / "manifest.json", published / "manifest.json")
    shutil.copytree(run_dir / "tables", published / "tables")
    from_run = profile_study(run_dir, "toy", "smoke")
    from_manifest = profile_published(published, "toy")
    assert [r["group"] for r in from_manifest["rows"]] == [r["group"] for r in from_run["rows"]]
    for a, b in zip(from_manifest["rows"], from_run["rows"], strict=True):
        assert a["trials_done"] == a["trials_total"] == b["trials_done"]
        assert a["cpu_s_done"] == a["cpu_s_projected"] == pytest.approx(b["cpu_s_done"])
        assert a["projected_from"] == "published run"
    assert from_manifest["runner_overhead_s"] == pytest.approx(from_run["runner_overhead_s"])
    # Group fields are read from the ids; a body cut at 80 characters loses its last field.
    assert _group_of_tid("trial/domain=Furuta,family=bbb,seed_index=0-0123456789") == (
        "trial",
        "Furuta",
        "bbb",
    )
    body = "domain=Swimmer,gate=detector,ordering=poc,protocol=paper,seed_index=2,setting=a:b:c"
    assert len(body) > 80
    assert _group_of_tid(f"learner/{body[:80]}-0123456789") == (
        "learner",
        "Swimmer",
        "detector",
        "paper",
    )
    body = "domain=Swimmer,gate=detector,ordering=random-0-of-a-long-name-here,protocol=paper"
    assert _group_of_tid(f"learner/{body[:80]}-0123456789") == ("learner", "Swimmer", "detector")


def test_the_command_profiles_a_published_study_without_a_run_here(first_pass, tmp_path, capsys):
    import shutil

    # A reproduction study published under --published-dir, its run directory elsewhere.
    target = tmp_path / "paper" / "uncertainty_reward"
    target.mkdir(parents=True)
    shutil.copy(first_pass / "runs" / "toy" / "manifest.json", target / "manifest.json")
    out = tmp_path / "profile.json"
    args = ["--runs-dir", str(first_pass / "runs"), "--profile", "smoke", "--out", str(out)]
    assert main([*args, "--published-dir", str(tmp_path / "paper")]) == 0
    data = json.loads(out.read_text())
    assert [s["study"] for s in data["studies"]] == ["uncertainty_reward", "toy"]
    assert "| uncertainty_reward | estimate |" in capsys.readouterr().out


def test_a_later_stage_with_no_trial_yet_marks_the_projection_a_lower_bound(
    first_pass, tmp_path, capsys
):
    import shutil

    # The matched stage's keys come from the estimates' tables: with none of its trials run,
    # the profile cannot count them, and must say so rather than leave the stage out.
    runs = tmp_path / "runs"
    shutil.copytree(first_pass / "runs" / "toy", runs / "toy")
    shutil.rmtree(runs / "toy" / "trials" / "matched")
    # A complete run without any has none to run: only an unfinished one is waiting.
    complete = profile_study(runs / "toy", "toy", "smoke")
    assert ("matched",) not in {tuple(r["group"]) for r in complete["rows"]}
    _mark_incomplete(runs / "toy")
    profile = profile_study(runs / "toy", "toy", "smoke")
    rows = {tuple(r["group"]): r for r in profile["rows"]}
    waiting = rows[("matched",)]
    assert waiting["trials_total"] == 0 and waiting["cpu_s_projected"] == 0
    assert waiting["projected_from"] == "nothing measured" and waiting["waits_for"] == ["estimate"]
    out = tmp_path / "profile.json"
    args = ["--runs-dir", str(runs), "--profile", "smoke", "--out", str(out)]
    assert main([*args, "--published-dir", str(tmp_path / "nothing published")]) == 0
    printed = capsys.readouterr().out
    assert "toy: stage matched not projected: its trials are known only once estimate" in printed
    assert json.loads(out.read_text())["groups_not_measured"] >= 1


def test_a_later_stage_whose_upstream_is_complete_counts_every_key(tmp_path):
    import shutil

    # With the upstream complete, the later stage's keys are known (the runner derives them
    # from the upstream's tables): a trial of it not run yet is pending, not left out.
    summary = reproduce(
        studies=("toy",),
        profile="smoke",
        out=tmp_path / "paper",
        runs_dir=tmp_path / "runs",
        workers=1,
        cache_dir=tmp_path / "cache",
        progress=False,
    )
    assert summary.complete
    run_dir = tmp_path / "runs" / "toy"
    matched = sorted((run_dir / "trials" / "matched").iterdir())
    assert len(matched) >= 2
    shutil.rmtree(matched[0])
    _mark_incomplete(run_dir)
    rows = [r for r in profile_study(run_dir, "toy", "smoke")["rows"] if r["group"][0] == "matched"]
    assert sum(r["trials_total"] for r in rows) == len(matched)
    assert sum(r["trials_done"] for r in rows) == len(matched) - 1
    # The missing trial is projected (from its cell's group), so the projection exceeds what ran.
    assert sum(r["cpu_s_projected"] for r in rows) > sum(r["cpu_s_done"] for r in rows)


def test_the_runners_time_counts_each_sitting_at_its_own_workers():
    sittings = [
        # One worker for an hour, then two for half an hour, then one without an end.
        {
            "started": "2026-12-22T09:00:00+00:00",
            "finished": "2026-12-22T10:00:00+00:00",
            "workers": 1,
        },
        {
            "started": "2026-12-22T11:00:00+00:00",
            "finished": "2026-12-22T11:30:00+00:00",
            "workers": 2,
        },
        {"started": "2026-12-22T12:00:00+00:00", "workers": 1},
    ]
    assert _worker_seconds({"workers": 2, "sittings": sittings}) == pytest.approx(7200.0)
    # A sitting that does not say takes the run's workers.
    bare = [{k: v for k, v in s.items() if k != "workers"} for s in sittings[:2]]
    assert _worker_seconds({"workers": 2, "sittings": bare}) == pytest.approx(10800.0)
