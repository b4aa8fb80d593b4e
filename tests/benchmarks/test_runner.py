"""The benchmark runner end to end at smoke sizes: the structure of its JSON, not speed."""

from __future__ import annotations

import json
import math

import pytest

from benchmarks.end_to_end import StudyJob, discover_study_jobs, time_study_job
from benchmarks.run_all import main
from benchmarks.suite_config import SECTIONS, BenchmarkSuiteConfig


@pytest.mark.slow
def test_smoke_run_writes_every_section_and_a_table(tmp_path, capsys):
    out = tmp_path / "summary.json"
    assert main(["--smoke", "--output", str(out), "--note", "test run"]) == 0
    summary = json.loads(out.read_text())  # strict JSON: the runner refuses NaN and inf

    assert summary["mode"] == "smoke"
    assert summary["failed_sections"] == []
    assert list(summary["sections"]) == list(SECTIONS)
    assert all(
        "result" in entry and entry["wall_time_s"] > 0 for entry in summary["sections"].values()
    )
    machine = summary["machine"]
    for key in (
        "cpu_model",
        "cpu_count",
        "load_average_at_start",
        "load_average_at_end",
        "torch_threads",
        "git_sha",
        "date_utc",
    ):
        assert machine[key] not in (None, ""), key
    assert {"torch", "numpy", "mujoco"} <= set(machine["versions"])
    assert machine["note"] == "test run"
    assert len(machine["load_average_at_start"]) == 3
    # Every section's own results record the machine the same way (benchmarks/machine.py).
    for name in SECTIONS:
        if name != "end_to_end":
            assert set(summary["sections"][name]["result"]["machine"]) == set(machine) - {"note"}

    figures = summary["figures"]
    assert {"predictive", "rollouts", "training", "envs"} <= {f["section"] for f in figures}
    compared = " ".join(f["compared_with"] for f in figures)
    for baseline in (
        "Predictive(parallel=True)",
        "Predictive(parallel=False)",
        "bare batched matmul",
        "Python loop over masks",
        "random actions",
        "actions replayed",
        "Pyro ELBO loss",
        "gym.make single",
    ):
        assert baseline in compared, baseline
    for f in figures:
        assert math.isfinite(f["value"]) and f["value"] >= 0, f
        if f["unit"] != "fraction":
            assert f["value"] > 0, f
        assert f["ratio"] is None or math.isfinite(f["ratio"]), f
        assert (f["ratio"] is None) == (f["ratio_meaning"] == ""), f
    # Side by side in rotating rounds: the predictive ratios also as medians of per-round ratios.
    predictive = summary["sections"]["predictive"]["result"]["predictive"]
    for row in predictive:
        assert row["timing"]["rounds"] == len(
            next(iter(row["timing"]["seconds_per_round"].values()))
        )
        assert all({"of_medians", "median_of_rounds"} <= set(r) for r in row["ratios"].values())
    assert summary["sections"]["mujoco_steps"]["result"]["rounds"] >= 1
    with_target = [f for f in figures if f["target"]]
    assert len(with_target) == 3  # >= 50x Predictive(parallel=True), 3x the matmul, HalfCheetah
    assert all(isinstance(f["meets_target"], bool) for f in with_target)

    printed = capsys.readouterr().out
    assert "| figure | measured |" in printed
    assert "BBB fast path" in printed and str(out) in printed

    # The table can be printed again from the saved JSON alone.
    assert main(["--from-json", str(out)]) == 0
    table = printed.split("\n\n")[1]
    assert table in capsys.readouterr().out


def test_study_profiles_are_discovered_and_timed_through_the_runner_cli(tmp_path):
    studies = {"toy": {"smoke": {}, "default": {}}, "other": {"paper": {}}}
    jobs = discover_study_jobs(["smoke", "paper"], workers=1, studies=studies)
    assert [(j.study, j.profile) for j in jobs] == [("other", "paper"), ("toy", "smoke")]
    toy = jobs[1]
    assert toy.argv[:6] == ("-m", "studies", "run", "toy", "--profile", "smoke")
    assert toy.fresh_run_dir
    timed = time_study_job(toy, repeats=2)
    # Each repeat ran the whole study in its own run directory (a resumed run would be instant
    # and would not be a measurement of the profile).
    assert timed["ok"] and timed["repeats"] == 2 and timed["returncodes"] == [0, 0]
    assert timed["wall_s_median"] > 0
    assert ("toy", "smoke") in [(j.study, j.profile) for j in discover_study_jobs(["smoke"])]

    failing = StudyJob("toy", "default", ("-m", "studies", "run", "toy", "--set", "bogus=1"))
    result = time_study_job(failing, repeats=2, cwd=tmp_path)
    assert not result["ok"] and result["returncodes"] == [2]  # stops at the first failure


def test_modes_and_sections_are_validated():
    assert BenchmarkSuiteConfig.for_mode("quick", sections=["gp"]).sections == ("gp",)
    with pytest.raises(ValueError, match="mode"):
        BenchmarkSuiteConfig.for_mode("fast")
    with pytest.raises(ValueError, match="unknown sections"):
        BenchmarkSuiteConfig.for_mode("smoke", sections=["predictive", "nope"])
