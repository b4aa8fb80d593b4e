"""The machine-speed benchmark on a published toy reproduction: which trials it reruns, how it
puts recorded CPU time on this machine, a sitting it cannot rerun, and its one-line errors."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import pytest

from benchmarks.bench_machine_speed import (
    draw,
    first_stage_tasks,
    here_totals,
    interval,
    main,
    recorded_cpu,
)
from tests.toy_reproduction import reproduce_toy


@pytest.fixture(scope="module")
def published(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench_machine_speed")
    summary = reproduce_toy(root)
    assert summary.complete
    return root / "paper"


def _row(study, tid, commit, cpu, rerunnable=True):
    task = SimpleNamespace(key={}) if rerunnable else None
    return {"study": study, "tid": tid, "commit": commit, "cpu_s": cpu, "task": task}


def test_draws_are_in_proportion_to_cpu_time_among_the_trials_that_can_be_rerun():
    rows = [
        _row("s", "cheap", "c1", 1.0),
        _row("s", "costly", "c1", 99.0),
        _row("s", "later-stage", "c1", 500.0, rerunnable=False),
        _row("s", "too-costly", "c1", 5000.0),
        _row("s", "too-cheap", "c2", 0.1),
        _row("t", "other-study", "c2", 10.0),
    ]
    draws = draw(rows, per_sitting=2000, min_s=0.5, max_s=1000.0)
    assert set(draws) == {"c1", "c2"}
    picked = [r["tid"] for r in draws["c1"]]
    assert set(picked) == {"cheap", "costly"}
    assert picked.count("costly") / len(picked) == pytest.approx(0.99, abs=0.01)
    assert {r["tid"] for r in draws["c2"]} == {"other-study"}
    again = draw(rows, per_sitting=2000, min_s=0.5, max_s=1000.0)
    assert [r["tid"] for r in again["c1"]] == picked, "the draws are seeded by the commit"


def test_a_commits_recorded_cpu_is_scaled_by_the_mean_inverse_speed_of_its_draws():
    rows = [
        _row("a", "1", "fast", 100.0),
        _row("a", "2", "slow", 300.0),
        _row("b", "3", "slow", 60.0),
        _row("b", "4", "unknown", 40.0),
    ]
    inverse = {"fast": [1.0, 1.0], "slow": [0.25, 0.5]}
    totals = here_totals(recorded_cpu(rows), inverse, ["a", "b"])
    # unknown takes the mean over every draw: (1 + 1 + 0.25 + 0.5) / 4.
    expected_a = 100.0 + 300.0 * 0.375
    expected_b = 60.0 * 0.375 + 40.0 * 0.6875
    assert totals == pytest.approx([expected_a, expected_b, expected_a + expected_b])
    low, high = interval(rows, inverse, ["a", "b"], confidence_level=0.9, resamples=200)
    for lo, point, hi in zip(low, totals, high, strict=True):
        assert lo <= point <= hi
    assert high[-1] > low[-1], "the slow commit's draws differ, so the interval has width"
    same = {"fast": [1.0, 1.0], "slow": [0.5, 0.5]}
    low, high = interval(rows, same, ["a", "b"], confidence_level=0.9, resamples=200)
    assert low == pytest.approx(high), "draws without spread give no interval"


def test_first_stage_tasks_carry_the_published_keys_and_seeds(published):
    manifest = json.loads((published / "toy" / "manifest.json").read_text())
    tasks = first_stage_tasks(published / "toy")
    assert tasks, "the toy's first stage has trials"
    assert set(tasks) <= set(manifest["trial_records"])
    for tid, task in tasks.items():
        assert task.seed == manifest["trial_records"][tid]["seed"]
        assert task.config == manifest["config"] and task.upstream == {}


def test_a_rerun_measures_each_sitting_and_a_sitting_without_draws_takes_the_mean_of_all(
    published, tmp_path
):
    # A copy of the published toy in which one trial is said to come from another sitting whose
    # record is too costly to rerun: that sitting takes the fallback speed.
    copy = tmp_path / "paper" / "toy"
    copy.mkdir(parents=True)
    for item in (published / "toy").iterdir():
        if item.is_file():
            (copy / item.name).write_bytes(item.read_bytes())
    (copy / "tables").mkdir()
    for table in (published / "toy" / "tables").iterdir():
        (copy / "tables" / table.name).write_bytes(table.read_bytes())
    manifest = json.loads((copy / "manifest.json").read_text())
    first = sorted(manifest["trial_records"])[0]
    manifest["trial_records"][first].update(git_commit="0" * 40, cpu_time_s=1e6)
    (copy / "manifest.json").write_text(json.dumps(manifest))

    out = tmp_path / "speed.json"
    argv = [
        "--published-dir",
        str(tmp_path / "paper"),
        "--min-trial-s",
        "1e-9",
        "--max-trial-s",
        "1e5",
        "--workers",
        "1",
        "--per-sitting",
        "2",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    result = json.loads(out.read_text())
    assert result["commits_without_draws"] == ["0" * 40]
    sittings = {s["commit"]: s for s in result["sittings"]}
    assert sittings["0" * 40]["draws"] == 0 and sittings["0" * 40]["trials"] == 1
    for row in result["reruns"]:
        assert row["error"] is None and row["now_cpu_s"] > 0
        assert row["speed"] == pytest.approx(row["recorded_cpu_s"] / row["now_cpu_s"])
    # The totals from the reruns by hand: each commit's recorded CPU time times the mean
    # inverse speed of its draws; the commit without draws at the mean over all of them.
    speed = {row["tid"]: row["speed"] for row in result["reruns"]}
    factors = {c: s["cost_here_per_recorded"] for c, s in sittings.items() if s["draws"]}
    assert all(math.isfinite(f) and f > 0 for f in factors.values())
    assert set(speed) <= set(manifest["trial_records"]) - {first}
    (study,) = result["studies"]
    recorded = manifest["trial_records"]
    drawn = [t for s in sittings.values() for t in s["drawn"]]
    fallback = sum(1 / speed[t] for t in drawn) / len(drawn)
    expected = sum(
        r["cpu_time_s"] * factors.get(r["git_commit"], fallback) for r in recorded.values()
    )
    assert study["cpu_h_here"] == pytest.approx(expected / 3600)
    for commit, factor in factors.items():
        inverse = [1 / speed[t] for t in sittings[commit]["drawn"]]
        assert factor == pytest.approx(sum(inverse) / len(inverse))
    assert study["cpu_h_recorded"] == pytest.approx(
        sum(r["cpu_time_s"] for r in recorded.values()) / 3600
    )
    assert study["cpu_h_here_low"] <= study["cpu_h_here"] <= study["cpu_h_here_high"]
    assert result["cpu_h_here"] == pytest.approx(study["cpu_h_here"])


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--published-dir", "/nonexistent/paper"], "is not a directory"),
        (["--min-trial-s", "5", "--max-trial-s", "1"], "--min-trial-s is above --max-trial-s"),
    ],
)
def test_bad_input_is_one_line(extra, message, tmp_path, capsys):
    assert main([*extra, "--out", str(tmp_path / "speed.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "speed.json").exists()


def test_a_directory_without_published_studies_is_one_line(tmp_path, capsys):
    assert main(["--published-dir", str(tmp_path), "--out", str(tmp_path / "s.json")]) == 2
    assert "no published study" in capsys.readouterr().err


@pytest.mark.parametrize("manifest", [{}, {"study": "toy"}, "not json"])
def test_a_malformed_manifest_is_one_line(manifest, tmp_path, capsys):
    study = tmp_path / "paper" / "broken"
    study.mkdir(parents=True)
    text = manifest if isinstance(manifest, str) else json.dumps(manifest)
    (study / "manifest.json").write_text(text)
    argv = ["--published-dir", str(tmp_path / "paper"), "--out", str(tmp_path / "s.json")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "is not a published study" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "s.json").exists()


def test_a_failed_rerun_is_named_left_out_of_its_sittings_draws_and_exits_1(
    published, tmp_path, monkeypatch, capsys
):
    import benchmarks.bench_machine_speed as bench

    real = bench.rerun
    failed = {}

    def rerun_one_failing(tasks, workers, warm_up=()):
        payloads = real(tasks, workers, warm_up)
        assert len(payloads) >= 2, "the draws hold more than one trial"
        tid = sorted(payloads)[0]
        failed["tid"] = tid
        payloads[tid] = SimpleNamespace(ok=False, cpu_time_s=0.0, error="ValueError: boom")
        return payloads

    monkeypatch.setattr(bench, "rerun", rerun_one_failing)
    out = tmp_path / "speed.json"
    argv = [
        "--published-dir",
        str(published),
        "--min-trial-s",
        "1e-9",
        "--workers",
        "1",
        "--per-sitting",
        "20",
        "--out",
        str(out),
    ]
    assert main(argv) == 1
    assert f"rerun of {failed['tid']} failed: ValueError: boom" in capsys.readouterr().err
    result = json.loads(out.read_text())
    (row,) = [r for r in result["reruns"] if r["tid"] == failed["tid"]]
    assert row["speed"] is None and row["error"] == "ValueError: boom"
    assert all(failed["tid"] not in s["drawn"] for s in result["sittings"])
