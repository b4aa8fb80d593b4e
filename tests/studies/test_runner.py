"""The study runner on the toy study: CLI, tables, manifest, resumption, extension, engines."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from studies.config import config_to_dict, resolve_config
from studies.registry import STUDIES, get_study, list_studies
from studies.runner import EXIT_FAILED, EXIT_INCOMPLETE, RunConflict, run_study
from studies.store import RUN_FORMAT_VERSION, RunError, RunStore, load_run
from studies.study import derive_trial_seed, trial_id

ROOT = Path(__file__).resolve().parents[2]
TOY = get_study("toy")


def cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "studies", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=ROOT,
    )


def comparable(run_dir: Path) -> dict[str, pd.DataFrame]:
    """A run's tables without their timing columns (which differ between identical runs)."""
    run = load_run(run_dir)
    tables = {}
    for name, frame in run.tables.items():
        timing = TOY.schema(name).timing_columns
        tables[name] = frame.drop(columns=list(timing))
    return tables


def assert_same_tables(a: Path, b: Path) -> None:
    left, right = comparable(a), comparable(b)
    assert sorted(left) == sorted(right)
    for name in left:
        pd.testing.assert_frame_equal(left[name], right[name], check_exact=True)


def toy_config(**sets):
    return resolve_config(TOY.config_class, profile=TOY.profiles["smoke"], sets=list(sets.items()))


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "smoke"
    result = cli("run", "toy", "--profile", "smoke", "--out", str(out), "--no-cache")
    assert result.returncode == 0, result.stderr
    assert "8/8 trials done" in result.stdout
    return out


def test_smoke_run_through_the_cli_writes_manifest_tables_and_trials(smoke_run):
    manifest = json.loads((smoke_run / "manifest.json").read_text())
    assert manifest["format_version"] == RUN_FORMAT_VERSION
    assert manifest["study"] == "toy" and manifest["profile"] == "smoke"
    assert manifest["complete"] is True
    assert manifest["trials"] == {
        "total": 8,
        "done": 8,
        "failed": 0,
        "run_this_sitting": 8,
        "skipped_this_sitting": 0,
    }
    assert manifest["engine"] == "serial" and manifest["workers"] == 1
    assert manifest["config"]["num_seeds"] == 2 and manifest["seed"] == 0
    assert set(manifest["git"]) == {"commit", "dirty"}
    assert manifest["machine"]["cpu_count"] >= 1 and manifest["machine"]["cpu_model"]
    assert manifest["packages"]["pandas"] == pd.__version__
    assert len(manifest["trial_records"]) == 8
    for record in manifest["trial_records"].values():
        assert record["wall_time_s"] >= 0 and record["worker_peak_rss_mb"] > 0
        # A worker's CPU time can exceed its wall time only by the clocks' resolution.
        assert 0 < record["cpu_time_s"] <= record["wall_time_s"] + 0.05
    assert "only grows" in manifest["memory_note"]
    for name in ("estimates", "matched", "summary"):
        assert (smoke_run / "tables" / f"{name}.parquet").is_file()
        csv = pd.read_csv(smoke_run / "tables" / f"{name}.csv")
        assert len(csv) == manifest["table_rows"][name]
    run = load_run(smoke_run)
    estimates = run.tables["estimates"]
    assert len(estimates) == 4 and estimates[["dim", "seed_index"]].value_counts().max() == 1
    matched = run.tables["matched"].merge(estimates, on=["dim", "seed_index"], suffixes=("", "_a"))
    # The second stage read the first: each Sobol estimate got its adaptive estimate's budget.
    assert (matched["budget"] == matched["points_used_a"]).all()
    assert not list((smoke_run / "trials").glob(".staging/*"))


def test_rerun_resumes_without_running_finished_trials(smoke_run, tmp_path):
    result = cli("run", "toy", "--profile", "smoke", "--out", str(smoke_run), "--no-cache")
    assert result.returncode == 0, result.stderr
    assert "(0 run now, 8 from earlier sittings)" in result.stdout
    manifest = json.loads((smoke_run / "manifest.json").read_text())
    assert len(manifest["sittings"]) >= 2 and manifest["trials"]["skipped_this_sitting"] == 8


def test_same_seed_gives_identical_tables_and_another_seed_differs(smoke_run, tmp_path):
    again = tmp_path / "again"
    run_study(TOY, toy_config(), profile="smoke", out=again, use_cache=False, progress=False)
    assert_same_tables(smoke_run, again)
    other = tmp_path / "other"
    run_study(TOY, toy_config(seed=1), profile="smoke", out=other, use_cache=False, progress=False)
    assert not comparable(smoke_run)["estimates"].equals(comparable(other)["estimates"])


@pytest.mark.slow
@pytest.mark.parametrize("engine", [["--workers", "2"], ["--cluster", "local:2"]])
def test_parallel_engines_give_the_serial_tables(smoke_run, tmp_path, engine):
    out = tmp_path / "parallel"
    result = cli("run", "toy", "--profile", "smoke", "--out", str(out), "--no-cache", *engine)
    assert result.returncode == 0, result.stderr
    assert_same_tables(smoke_run, out)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["engine"] == ("processes" if engine[0] == "--workers" else "dask")
    pids = {r["worker_pid"] for r in (json.loads(p.read_text()) for p in out.rglob("trial.json"))}
    assert os.getpid() not in pids


@pytest.mark.slow
def test_sigkill_at_a_random_moment_then_resume_equals_an_uninterrupted_run(smoke_run, tmp_path):
    out = tmp_path / "killed"
    args = [sys.executable, "-m", "studies", "run", "toy", "--profile", "smoke", "--no-cache"]
    # Slow trials so that the kill lands while trials are in flight; sleep_s is a non-axis field,
    # so the resumed run (and the uninterrupted reference) use the same value.
    args += ["--out", str(out), "--set", "sleep_s=0.4", "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    process = subprocess.Popen(
        args, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 120
    while not list(out.glob("trials/estimate/*/trial.json")) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(random.Random().uniform(0.0, 1.2))
    process.send_signal(signal.SIGKILL)
    process.communicate(timeout=30)
    assert process.returncode == -signal.SIGKILL
    # Nothing a reader could take for a result: every trial directory is complete.
    for trial in out.glob("trials/*/*"):
        if trial.name != ".staging":
            assert (trial / "trial.json").is_file(), trial
    resumed = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert resumed.returncode == 0, resumed.stderr
    assert not list(out.glob("trials/.staging/*"))
    reference = tmp_path / "reference"
    config = toy_config(sleep_s=0.4)
    run_study(TOY, config, profile="smoke", out=reference, use_cache=False, progress=False)
    assert_same_tables(out, reference)


def test_adding_seeds_or_grid_values_extends_the_run_and_reuses_its_trials(tmp_path):
    out = tmp_path / "grow"
    first = run_study(TOY, toy_config(), profile="smoke", out=out, use_cache=False, progress=False)
    assert first.ran == 8
    grown = toy_config(num_seeds=3, dims=[2, 3, 4])
    second = run_study(TOY, grown, profile="smoke", out=out, use_cache=False, progress=False)
    assert second.skipped == 8 and second.ran == 10 and second.complete
    reference = tmp_path / "reference"
    run_study(TOY, grown, profile="smoke", out=reference, use_cache=False, progress=False)
    assert_same_tables(out, reference)


def test_narrowing_leaves_trials_outside_the_grid_out_and_widening_brings_them_back(tmp_path):
    out = tmp_path / "narrow"
    wide = toy_config(num_seeds=3, dims=[2, 3])
    first = run_study(TOY, wide, profile="smoke", out=out, use_cache=False, progress=False)
    assert first.complete and first.ran > 0
    stored = sorted(p.parent.name for p in out.glob("trials/*/*/trial.json"))
    narrow = toy_config(num_seeds=2, dims=[3])
    second = run_study(
        TOY, narrow, profile="smoke", out=out, use_cache=False, progress=False, narrow=True
    )
    assert second.complete and second.ran == 0 and second.total < first.total
    # Nothing is deleted, and the tables are those of a fresh run of the narrowed grid.
    assert sorted(p.parent.name for p in out.glob("trials/*/*/trial.json")) == stored
    reference = tmp_path / "reference"
    run_study(TOY, narrow, profile="smoke", out=reference, use_cache=False, progress=False)
    assert_same_tables(out, reference)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["trials"]["total"] == manifest["trials"]["done"] == second.total
    assert manifest["config"]["dims"] == [3]
    third = run_study(TOY, wide, profile="smoke", out=out, use_cache=False, progress=False)
    assert third.complete and third.ran == 0 and third.total == first.total


def test_narrowing_counts_only_the_failures_inside_the_grid(tmp_path):
    out = tmp_path / "narrow-failed"
    failing = toy_config(fail_seeds=[1])
    first = run_study(TOY, failing, profile="smoke", out=out, use_cache=False, progress=False)
    assert first.failed
    narrow = toy_config(num_seeds=1, fail_seeds=[1])
    second = run_study(
        TOY, narrow, profile="smoke", out=out, use_cache=False, progress=False, narrow=True
    )
    assert second.complete and not second.failed
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["trials"]["failed"] == 0 and manifest["failed_trials"] == {}
    assert list((out / "failures").rglob("*.json"))  # kept on disk, outside the grid


def test_narrowing_still_refuses_a_changed_non_axis_field(tmp_path):
    out = tmp_path / "run"
    run_study(TOY, toy_config(), profile="smoke", out=out, use_cache=False, progress=False)
    with pytest.raises(RunConflict, match="field tolerance"):
        run_study(
            TOY, toy_config(tolerance=0.03, num_seeds=1), profile="smoke", out=out,
            use_cache=False, narrow=True,
        )  # fmt: skip


@pytest.mark.parametrize(
    "change",
    [{"tolerance": 0.03}, {"seed": 5}, {"num_seeds": 1}, {"dims": [2]}],
    ids=["field", "seed", "fewer-seeds", "fewer-dims"],
)
def test_a_change_that_would_alter_stored_trials_is_refused_and_writes_nothing(tmp_path, change):
    out = tmp_path / "run"
    run_study(TOY, toy_config(), profile="smoke", out=out, use_cache=False, progress=False)
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    with pytest.raises(RunConflict, match="use another --out"):
        run_study(TOY, toy_config(**change), profile="smoke", out=out, use_cache=False)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before


def test_a_failing_trial_is_recorded_and_the_others_finish(tmp_path):
    out = tmp_path / "fails"
    result = cli(
        "run", "toy", "--profile", "smoke", "--out", str(out), "--no-cache", "--set",
        "fail_seeds=[1]", "--no-progress",
    )  # fmt: skip
    assert result.returncode == EXIT_FAILED
    last = result.stderr.strip().splitlines()[-1]
    assert "2 failed" in last and "estimate/dim=2,seed_index=1" in last
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["trials"]["failed"] == 2 and not manifest["complete"]
    error = manifest["failed_trials"][next(iter(manifest["failed_trials"]))]
    assert error == "RuntimeError: seed index 1 is in fail_seeds"
    logs = list((out / "logs").rglob("*.log"))
    assert len(logs) == 2 and "Traceback" in logs[0].read_text()
    # The seed-0 trials finished; the stage that reads the failed ones could not start.
    assert len(list(out.glob("trials/estimate/*/trial.json"))) == 2
    assert not (out / "trials" / "matched").exists()
    assert "summary" not in manifest["tables"]


def test_max_minutes_stops_cleanly_and_the_next_sitting_finishes(tmp_path):
    out = tmp_path / "sittings"
    config = toy_config(sleep_s=0.5)
    first = run_study(TOY, config, profile="smoke", out=out, max_minutes=0.005, use_cache=False)
    assert first.stopped_early and not first.complete
    assert first.exit_code == EXIT_INCOMPLETE and 1 <= first.done < 8
    second = run_study(TOY, config, profile="smoke", out=out, use_cache=False, progress=False)
    assert second.complete and second.skipped == first.done
    assert len(json.loads((out / "manifest.json").read_text())["sittings"]) == 2


MALFORMED = [
    ["run"],
    ["run", "nosuchstudy"],
    ["run", "toy", "--profile", "huge"],
    ["run", "toy", "--set", "num_seeds=True"],
    ["run", "toy", "--set", "num_seeds=2.5"],
    ["run", "toy", "--set", 'num_seeds="5"'],
    ["run", "toy", "--set", "num_seeds=0"],
    ["run", "toy", "--set", "tolerance=nan"],
    ["run", "toy", "--set", "tolerance=-1"],
    ["run", "toy", "--set", "tolerance=fast"],
    ["run", "toy", "--set", "bogus=1"],
    ["run", "toy", "--set", "dims=[2,"],
    ["run", "toy", "--set", "dims=[2, 2]"],
    ["run", "toy", "--set", "dims=[2, 'a']"],
    ["run", "toy", "--set", "noequals"],
    ["run", "toy", "--set", "=3"],
    ["run", "toy", "--seed", "-1"],
    ["run", "toy", "--seed", "1.5"],
    ["run", "toy", "--seed", str(2**63)],
    ["run", "toy", "--workers", "0"],
    ["run", "toy", "--workers", "two"],
    ["run", "toy", "--workers", "2", "--cluster", "local:2"],
    ["run", "toy", "--cluster", "local:0"],
    ["run", "toy", "--cluster", "somewhere"],
    ["run", "toy", "--cluster", "tcp://127.0.0.1:9"],
    ["run", "toy", "--max-minutes", "0"],
    ["run", "toy", "--max-minutes", "inf"],
    ["run", "toy", "--config", "{missing}"],
    ["run", "toy", "--config", "{bad_toml}"],
    ["run", "toy", "--config", "{unknown_key_toml}"],
    ["run", "toy", "--out", "{a_file}"],
    ["run", "toy", "--out", "{not_a_run}"],
    ["run", "toy", "--cache-dir", "{a_file}", "--out", "{fresh}"],
    ["report", "{not_a_run}"],
    ["report", "{missing}"],
    ["describe", "nosuchstudy"],
    ["frobnicate"],
]


@pytest.fixture
def malformed_paths(tmp_path):
    paths = {
        "missing": tmp_path / "missing.toml",
        "bad_toml": tmp_path / "bad.toml",
        "unknown_key_toml": tmp_path / "unknown.toml",
        "a_file": tmp_path / "file.txt",
        "not_a_run": tmp_path / "notarun",
        "fresh": tmp_path / "fresh",
    }
    paths["bad_toml"].write_text("num_seeds = [\n")
    paths["unknown_key_toml"].write_text("[train]\ncontexts = [65]\n")
    paths["a_file"].write_text("x")
    paths["not_a_run"].mkdir()
    (paths["not_a_run"] / "notes.txt").write_text("mine")
    return paths


@pytest.mark.parametrize("argv", MALFORMED, ids=[" ".join(a) for a in MALFORMED])
def test_malformed_invocations_exit_2_with_one_line_and_write_nothing(
    argv, malformed_paths, tmp_path
):
    argv = [a.format(**malformed_paths) for a in argv]
    if argv[0] == "run" and "--out" not in argv and len(argv) > 1:
        argv += ["--out", str(tmp_path / "out")]
    before = sorted(tmp_path.rglob("*"))
    result = cli(*argv, timeout=60)
    assert result.returncode == 2, (argv, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in result.stderr, lines
    assert sorted(tmp_path.rglob("*")) == before
    assert not (ROOT / "reports" / "runs").exists() or not any(
        p.name.startswith("toy-") for p in (ROOT / "reports" / "runs").iterdir()
    )


def test_usage_errors_name_the_field_and_the_allowed_values(tmp_path):
    out = ["--out", str(tmp_path / "o")]
    unknown = cli("run", "toy", "--set", "bogus=1", *out).stderr
    assert "unknown field 'bogus'" in unknown and "num_seeds" in unknown
    kind = cli("run", "toy", "--set", "num_seeds=True", *out).stderr
    assert "field 'num_seeds'" in kind and "integer" in kind
    profile = cli("run", "toy", "--profile", "huge", *out).stderr
    assert "smoke, default, paper" in profile


def test_help_and_list_answer_without_importing_the_studies():
    code = (
        "import sys, runpy\n"
        "sys.argv = ['studies', 'list']\n"
        "try:\n    runpy.run_module('studies', run_name='__main__')\n"
        "except SystemExit:\n    pass\n"
        "heavy = [m for m in ('torch', 'pandas', 'studies.toy', 'envs') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert result.returncode == 0, result.stderr
    assert "toy" in result.stdout
    for argv in (["--help"], ["run", "--help"]):
        assert cli(*argv, timeout=60).returncode == 0
    # The package installs the same commands as the console script ``unsure``.
    script = Path(sys.executable).parent / "unsure"
    listed = subprocess.run([str(script), "list"], capture_output=True, text=True, timeout=60)
    assert listed.returncode == 0 and listed.stdout == result.stdout


def test_load_run_refuses_what_is_not_a_readable_run(smoke_run, tmp_path):
    with pytest.raises(RunError, match="not a directory"):
        load_run(tmp_path / "absent")
    with pytest.raises(RunError, match=r"no run\.json"):
        load_run(tmp_path)
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(smoke_run), str(copy)], check=True)
    identity = json.loads((copy / "run.json").read_text())
    (copy / "run.json").write_text(json.dumps({**identity, "format_version": 99}))
    with pytest.raises(RunError, match="format 99"):
        load_run(copy)
    (copy / "run.json").write_text(json.dumps(identity))
    (copy / "tables" / "summary.parquet").write_bytes(b"not parquet")
    with pytest.raises(RunError, match=r"summary\.parquet cannot be read"):
        load_run(copy)
    pd.DataFrame({"dim": [2]}).to_parquet(copy / "tables" / "summary.parquet")
    with pytest.raises(RunError, match="missing columns"):
        load_run(copy)


def test_trial_seeds_derive_from_the_run_seed_and_key_alone():
    key = {"dim": 2, "seed_index": 0}
    seed = derive_trial_seed(0, "estimate", key)
    # SHA-256 and NumPy's SeedSequence are exact integer arithmetic: the same on every machine.
    assert seed == derive_trial_seed(0, "estimate", dict(reversed(key.items())))
    assert seed == 5339334442682748799
    assert seed != derive_trial_seed(1, "estimate", key)
    assert seed != derive_trial_seed(0, "matched", key)
    assert seed != derive_trial_seed(0, "estimate", {"dim": 2, "seed_index": 1})
    assert 0 <= seed < 2**63
    assert trial_id("estimate", key) == trial_id("estimate", dict(reversed(key.items())))
    with pytest.raises(TypeError, match="must be str, int, float or bool"):
        derive_trial_seed(0, "estimate", {"dim": [2]})


def test_every_registered_study_documents_every_field_and_declares_its_profiles():
    import dataclasses

    from studies.config import field_docs

    assert list_studies() == sorted(STUDIES)
    for name in list_studies():
        study = get_study(name)
        docs = field_docs(study.config_class)
        undocumented = [f.name for f in dataclasses.fields(study.config_class) if not docs[f.name]]
        assert not undocumented, f"{name}: fields without a docstring: {undocumented}"
        assert {"smoke", "default", "paper"} <= set(study.profiles)
        for profile in study.profiles.values():
            config = resolve_config(study.config_class, profile=profile)
            assert config_to_dict(config)["seed"] >= 0


@pytest.mark.slow
def test_a_running_dask_scheduler_takes_the_trials_and_gives_the_serial_tables(smoke_run, tmp_path):
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    scheduler = subprocess.Popen(
        [str(bin_dir / "dask"), "scheduler", "--port", str(port), "--no-dashboard"],
        env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    worker = subprocess.Popen(
        [str(bin_dir / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "2",
         "--no-dashboard"],
        env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        out = tmp_path / "remote"
        result = cli("run", "toy", "--profile", "smoke", "--out", str(out), "--no-cache",
                     "--cluster", address, "--no-progress")  # fmt: skip
        assert result.returncode == 0, result.stderr
        assert_same_tables(smoke_run, out)
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["engine"] == "dask" and manifest["cluster"] == address
    finally:
        for process in (worker, scheduler):
            process.terminate()
            process.wait(timeout=30)


@pytest.mark.slow
def test_local_workers_end_when_the_runner_is_killed(tmp_path):
    import psutil

    out = tmp_path / "orphans"
    args = [sys.executable, "-m", "studies", "run", "toy", "--profile", "smoke", "--no-cache"]
    args += ["--out", str(out), "--set", "sleep_s=5.0", "--workers", "2", "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    runner = subprocess.Popen(args, cwd=ROOT, env=env, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        workers = []
        while len(workers) < 2 and time.monotonic() < deadline:
            workers = [
                p for p in psutil.Process(runner.pid).children(recursive=True)
                if "spawn_main" in " ".join(p.cmdline())
            ]  # fmt: skip
            time.sleep(0.2)
        assert len(workers) == 2, "the pool's two workers did not start"
        runner.send_signal(signal.SIGKILL)
        runner.wait(timeout=30)
        _, alive = psutil.wait_procs(workers, timeout=20)
        assert not alive, f"workers outlived the killed runner: {[p.pid for p in alive]}"
    finally:
        if runner.poll() is None:
            runner.kill()


@pytest.mark.slow
def test_a_worker_killed_mid_trial_fails_that_trial_and_the_rest_run(tmp_path):
    """A worker that dies (SIGKILL, the out-of-memory killer's signal) breaks the process pool;
    the trials it took with it run again one at a time on a fresh pool, so only the trial that
    kills its worker is recorded as failed, with the reason."""
    out = tmp_path / "crash"
    summary = run_study(
        TOY,
        toy_config(crash_seeds=[0]),
        profile="smoke",
        out=out,
        workers=2,
        use_cache=False,
        progress=False,
        report=False,
    )
    # Only the crashing seed's trials fail: the others, lost with the broken pool, ran again
    # one at a time and finished.
    assert summary.exit_code == EXIT_FAILED
    assert summary.failed and all("seed_index=0" in tid for tid in summary.failed)
    assert summary.done + len(summary.failed) == summary.total
    assert len(summary.failed) == len(toy_config().dims)  # one trial per dim has seed 0
    failures = RunStore(out).read_failures()
    assert set(failures) == set(summary.failed)
    assert all("worker running this trial was lost" in f["error"] for f in failures.values())
    # A rerun retries only the failed trials (the finished ones are kept).
    rerun = run_study(
        TOY,
        toy_config(crash_seeds=[0]),
        profile="smoke",
        out=out,
        workers=2,
        use_cache=False,
        progress=False,
        report=False,
    )
    assert rerun.skipped == summary.done and rerun.ran == len(summary.failed)


def test_crash_seeds_refuse_to_kill_a_serial_runner(tmp_path):
    summary = run_study(
        TOY,
        toy_config(crash_seeds=[0]),
        profile="smoke",
        out=tmp_path / "serial",
        workers=1,
        use_cache=False,
        progress=False,
        report=False,
    )
    failures = RunStore(tmp_path / "serial").read_failures()
    assert summary.failed and all("would kill the runner" in f["error"] for f in failures.values())
