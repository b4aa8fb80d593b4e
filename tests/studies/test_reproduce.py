"""``python -m studies reproduce``: every study's run, resumption, the time limit, publishing
(the runs, the index and the claims README) and one-line errors.

The toy study's smoke profile stands in for the paper profiles (seconds, not hours); the claims
of a real study are tested in ``test_report.py`` on its smoke run.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from studies.cli import main
from studies.reproduce import publish, reproduce
from studies.runner import EXIT_INCOMPLETE, EXIT_OK
from studies.store import RunError, load_run
from tests.toy_reproduction import reproduce_toy


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    root = tmp_path_factory.mktemp("reproduce")
    summary = reproduce_toy(root)
    return root, summary


def test_a_complete_reproduction_publishes_loadable_runs_an_index_and_a_readme(reproduced):
    root, summary = reproduced
    assert summary.exit_code == EXIT_OK and summary.published == root / "paper" / "README.md"
    [(name, run_summary)] = summary.runs
    assert name == "toy" and run_summary.complete and run_summary.path == root / "runs" / "toy"
    published = root / "paper" / "toy"
    # A run directory without its trials: identity, manifest, Parquet tables and the report.
    assert {p.name for p in published.iterdir()} == {
        "run.json",
        "manifest.json",
        "tables",
        "report",
    }
    assert not list((published / "tables").glob("*.csv"))
    run, source = load_run(published), load_run(root / "runs" / "toy")
    assert run.complete and set(run.tables) == set(source.tables)
    for table in run.tables:
        assert run.tables[table].equals(source.tables[table])
    # The published report is drawn from the run and written beside the published tables:
    # every table link resolves there (the run's own report links CSVs, not published).
    page = (published / "report" / "index.html").read_text()
    links = re.findall(r'href="(\.\./tables/[^"]+)"', page)
    assert links and all(link.endswith(".parquet") for link in links)
    assert all((published / "report" / link).is_file() for link in links)
    index = (root / "paper" / "index.html").read_text()
    assert "toy/report/index.html" in index
    readme = (root / "paper" / "README.md").read_text()
    assert "## toy" in readme and "[Report](toy/report/index.html)" in readme
    assert "This study's report states no claims of the paper." in readme
    assert run.manifest["git"]["commit"][:10] in readme


def test_rerunning_resumes_without_redoing_a_trial_and_republishes(reproduced):
    root, _ = reproduced
    again = reproduce(
        studies=("toy",),
        profile="smoke",
        out=root / "paper",
        runs_dir=root / "runs",
        workers=1,
        cache_dir=root / "cache",
        progress=False,
    )
    [(_, summary)] = again.runs
    assert again.exit_code == EXIT_OK and summary.ran == 0 and summary.skipped == summary.total
    assert not list((root / "paper").glob(".*.tmp")) and not list((root / "paper").glob(".*.old"))


def test_a_spent_time_limit_starts_nothing_and_publishes_nothing(tmp_path):
    summary = reproduce(
        studies=("toy",),
        profile="smoke",
        out=tmp_path / "paper",
        runs_dir=tmp_path / "runs",
        workers=1,
        max_minutes=1e-9,
        cache_dir=tmp_path / "cache",
        progress=False,
    )
    assert summary.exit_code == EXIT_INCOMPLETE and summary.published is None
    assert summary.not_started == ("toy",) and not (tmp_path / "paper").exists()
    assert summary.lines()[-1] == "incomplete: rerun the same command to resume"


def test_a_finished_study_is_published_while_others_are_pending(reproduced, tmp_path):
    root, _ = reproduced
    out = tmp_path / "paper"
    readme = publish([root / "runs" / "toy"], out, pending=[("scaling", "3/10 trials done")])
    text = readme.read_text()
    assert "## toy" in text and "**not measured** (its run is not finished)" in text
    assert "- `scaling`: 3/10 trials done" in text
    # A later sitting that publishes nothing new keeps the earlier copy and drops the notice.
    (out / "scaling").mkdir()  # a stale copy of a pending study goes
    readme = publish([], out, pending=[("scaling", "9/10 trials done")])
    assert "## toy" in readme.read_text() and not (out / "scaling").exists()
    readme = publish([root / "runs" / "toy"], out)
    assert "Not finished yet" not in readme.read_text()


def test_a_sitting_that_finishes_nothing_refreshes_the_pending_statuses(reproduced, tmp_path):
    import json

    root, _ = reproduced
    out = tmp_path / "paper"
    shutil.copytree(root / "paper", out)
    # Another study of the reproduction is under way on this machine; toy, published earlier,
    # has no run directory here (a fresh machine) and the time limit leaves it unstarted.
    (tmp_path / "runs" / "scaling").mkdir(parents=True)
    manifest = {"trials": {"done": 3, "total": 10}, "complete": False, "config": {"num_seeds": 5}}
    (tmp_path / "runs" / "scaling" / "manifest.json").write_text(json.dumps(manifest))
    kwargs = dict(
        profile="smoke",
        out=out,
        runs_dir=tmp_path / "runs",
        workers=1,
        max_minutes=1e-9,
        cache_dir=tmp_path / "cache",
        progress=False,
    )
    summary = reproduce(studies=("toy",), **kwargs)
    assert summary.not_started == ("toy",) and summary.published == out / "README.md"
    text = summary.published.read_text()
    assert "- `scaling`: 3/10 trials done, not complete (5 seeds" in text
    # The unstarted study is published and complete, so not pending: its copy stays.
    assert "## toy" in text and "- `toy`" not in text
    assert load_run(out / "toy").complete
    # A study the time limit left unstarted with a run under way says how far that run is.
    summary = reproduce(studies=("scaling",), **kwargs)
    assert summary.not_started == ("scaling",)
    assert "- `scaling`: 3/10 trials done, not complete" in summary.published.read_text()


def test_publishing_refuses_an_incomplete_run(reproduced, tmp_path):
    root, _ = reproduced
    with pytest.raises(RunError, match="not a run directory"):
        publish([tmp_path], tmp_path / "paper")
    assert Path(root / "runs" / "toy").is_dir()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--studies", "nope"], "unknown studies nope"),
        (["--studies", "toy,toy"], "studies repeat"),
        (["--studies", "toy", "--profile", "huge"], "has no profile 'huge'"),
        (["--out", "same", "--runs-dir", "same"], "--out and --runs-dir must differ"),
        (["--workers", "0"], "--workers"),
        (["--checkpoint-minutes", "5"], "--checkpoint-minutes needs --handover"),
        (["--handover", "h", "--checkpoint-minutes", "0"], "--checkpoint-minutes"),
    ],
)
def test_bad_arguments_are_one_line_with_status_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        status = main(["reproduce", *argv])
    except SystemExit as exit_:  # argparse's own errors exit from the parser
        status = exit_.code
    assert status == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_a_first_pass_runs_fewer_seeds_is_not_published_and_extends_later(tmp_path):
    kwargs = dict(
        studies=("toy",),
        profile="smoke",
        out=tmp_path / "paper",
        runs_dir=tmp_path / "runs",
        workers=1,
        cache_dir=tmp_path / "cache",
        progress=False,
    )
    first = reproduce(**kwargs, num_seeds=1)
    assert first.first_pass and first.complete and first.exit_code == EXIT_OK
    assert first.published is None and not (tmp_path / "paper").exists()
    assert "first pass complete (not published)" in first.lines()[-1]
    [(_, one)] = first.runs
    full = reproduce(**kwargs)
    [(_, rest)] = full.runs
    # The full profile extends the first pass's run: its trials are kept, the rest run.
    assert rest.skipped == one.done and rest.ran == rest.total - one.done > 0
    assert full.published is not None


def test_a_first_pass_with_more_seeds_than_the_profile_is_refused(tmp_path, capsys):
    paths = ["--out", str(tmp_path / "o"), "--runs-dir", str(tmp_path / "r")]
    code = main(
        ["reproduce", "--studies", "toy", "--profile", "smoke", "--num-seeds", "99", *paths]
    )
    err = capsys.readouterr().err
    assert code == 2 and "exceeds the smoke profile's" in err and not any(tmp_path.iterdir())


def test_a_handover_carries_an_unfinished_run_to_a_fresh_machine(tmp_path):
    import tarfile

    kwargs = dict(
        studies=("toy",),
        profile="smoke",
        out=tmp_path / "paper",
        workers=1,
        progress=False,
        handover=tmp_path / "handover",
    )
    archive = tmp_path / "handover" / "toy.tar.xz"
    # A first pass on one machine: unfinished, so packed (without its lock, tables or report).
    first = reproduce(
        **kwargs, runs_dir=tmp_path / "a", cache_dir=tmp_path / "a-cache", num_seeds=1
    )
    [(_, one)] = first.runs
    with tarfile.open(archive) as tar:
        names = tar.getnames()
    assert "run.json" in names and "manifest.json" in names
    assert sum(n.endswith("trial.json") for n in names) == one.done
    assert not any(n.split("/")[0] in ("run.lock", "tables", "report") for n in names)
    # A fresh machine (no run directory, no cache) resumes it instead of starting over.
    rest = reproduce(**kwargs, runs_dir=tmp_path / "b", cache_dir=tmp_path / "b-cache")
    [(_, resumed)] = rest.runs
    assert resumed.skipped == one.done and resumed.ran == resumed.total - one.done
    assert rest.published is not None and not archive.exists()  # published: nothing to carry


def test_a_bad_handover_archive_is_refused_and_unpacks_nothing(tmp_path):
    import io
    import tarfile

    from studies.reproduce import unpack_handover

    broken = tmp_path / "broken.tar.xz"
    broken.write_bytes(b"not an archive")
    with pytest.raises(RunError, match="cannot be unpacked"):
        unpack_handover(broken, tmp_path / "run")
    escaping = tmp_path / "escaping.tar.xz"
    with tarfile.open(escaping, "w:xz") as tar:
        member = tarfile.TarInfo("../outside.txt")
        member.size = 2
        tar.addfile(member, io.BytesIO(b"hi"))
    with pytest.raises(RunError, match="cannot be unpacked"):
        unpack_handover(escaping, tmp_path / "run")
    assert not (tmp_path / "run").exists() and not (tmp_path / "outside.txt").exists()
    # An existing run directory is never overwritten by an archive.
    (tmp_path / "run").mkdir()
    assert unpack_handover(escaping, tmp_path / "run") is False


def _fake_run(root: Path, trials: int) -> Path:
    """A run directory as the runner leaves it mid-sitting: finished trials, a trial being
    staged, an atomic writer's temporary and the sitting's lock."""
    (root / "trials" / "trial").mkdir(parents=True)
    (root / "run.json").write_text("{}")
    (root / "manifest.json").write_text("{}")
    (root / "run.lock").write_text("")
    (root / ".manifest.json.123-abcdefgh.tmp").write_text("{")
    staging = root / "trials" / ".staging" / "trial-x"
    staging.mkdir(parents=True)
    (staging / "trial.json").write_text("{")
    for i in range(trials):
        _add_trial(root, i)
    return root


def _add_trial(root: Path, i: int) -> None:
    trial = root / "trials" / "trial" / f"t{i}"
    (trial / "tables").mkdir(parents=True)
    (trial / "tables" / "rows.parquet").write_bytes(b"x")
    (trial / "trial.json").write_text("{}")


def _members(archive: Path) -> set[str]:
    import tarfile

    with tarfile.open(archive) as tar:
        return set(tar.getnames())


def test_a_handover_of_a_live_run_leaves_out_staged_trials_and_temporaries(tmp_path):
    from studies.reproduce import pack_handover, unpack_handover

    run = _fake_run(tmp_path / "run", trials=2)
    archive = pack_handover(run, tmp_path / "h" / "s.tar.xz")
    assert _members(archive) == {
        "run.json",
        "manifest.json",
        "trials",
        "trials/trial",
        *(f"trials/trial/t{i}{leaf}" for i in (0, 1) for leaf in ("", "/tables", "/trial.json")),
        *(f"trials/trial/t{i}/tables/rows.parquet" for i in (0, 1)),
    }
    assert [p.name for p in archive.parent.iterdir()] == ["s.tar.xz"]  # no temporary left
    assert unpack_handover(archive, tmp_path / "copy")
    assert (tmp_path / "copy" / "trials" / "trial" / "t1" / "tables" / "rows.parquet").is_file()


def test_checkpoints_pack_a_running_study_until_its_block_ends(tmp_path):
    import time

    from studies.reproduce import _Checkpoints

    run, archive = _fake_run(tmp_path / "run", trials=1), tmp_path / "h" / "s.tar.xz"

    def wait_for(condition):
        deadline = time.monotonic() + 30.0
        while not condition():
            assert time.monotonic() < deadline, "no checkpoint within 30 s"
            time.sleep(0.02)

    with _Checkpoints(run, archive, interval_s=0.05) as checkpoints:
        wait_for(archive.is_file)
        assert "trials/trial/t0/trial.json" in _members(archive)
        _add_trial(run, 1)  # a trial finishes: a later checkpoint carries it
        wait_for(lambda: "trials/trial/t1/trial.json" in _members(archive))
    assert not checkpoints._thread.is_alive() and checkpoints.packed >= 2
    packed, stamp = checkpoints.packed, archive.stat().st_mtime_ns
    time.sleep(0.2)
    assert checkpoints.packed == packed and archive.stat().st_mtime_ns == stamp  # stopped


def test_checkpoints_need_a_handover_directory(tmp_path):
    with pytest.raises(ValueError, match="needs a handover"):
        reproduce(studies=("toy",), profile="smoke", out=tmp_path / "o", checkpoint_minutes=1)
    assert not any(tmp_path.iterdir())


def test_a_published_report_that_cannot_be_written_is_the_runs_own_and_a_line(
    reproduced, tmp_path, monkeypatch, capsys
):
    root, _ = reproduced

    def fail(*args, **kwargs):
        raise ValueError("no figures today\nsecond line")

    monkeypatch.setattr("studies.reports.write_report", fail)
    out = tmp_path / "paper"
    publish([root / "runs" / "toy"], out)
    run_page = root / "runs" / "toy" / "report" / "index.html"
    assert (out / "toy" / "report" / "index.html").read_bytes() == run_page.read_bytes()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not written (ValueError: no figures today)" in err[0]
    assert load_run(out / "toy").complete


def test_an_interrupted_publish_leaves_no_staged_copy_to_be_taken_for_a_study(
    reproduced, tmp_path, monkeypatch
):
    root, _ = reproduced

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("studies.reports.write_report", interrupt)
    out = tmp_path / "paper"
    out.mkdir()
    with pytest.raises(KeyboardInterrupt):
        publish([root / "runs" / "toy"], out)
    assert list(out.iterdir()) == []
    # A copy a killed process did leave (it could not clean up) is not taken for a study.
    shutil.copytree(root / "paper" / "toy", out / ".toy.12345.tmp")
    monkeypatch.undo()
    publish([root / "runs" / "toy"], out)
    readme = (out / "README.md").read_text()
    assert readme.count("## toy") == 1 and ".toy.12345" not in readme
    assert ".toy.12345" not in (out / "index.html").read_text()
