"""envs.atomic: whole files or none, and no stray temporaries after a killed writer."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from envs.atomic import atomic_write, atomic_write_text, remove_stale_temporaries

ROOT = Path(__file__).resolve().parents[2]

# A writer that writes half its file, says so, and waits to be killed.
KILLED_WRITER = """
import sys, time
from envs.atomic import atomic_write

def write(tmp):
    with open(tmp, "w") as fh:
        fh.write("half a result")
        fh.flush()
        print("writing", flush=True)
        time.sleep(600)

atomic_write(sys.argv[1], write)
"""


def _dead_pid() -> int:
    """The pid of a process that has exited."""
    done = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        check=True,
        capture_output=True,
        text=True,
    )
    return int(done.stdout)


def _age(path: Path) -> Path:
    os.utime(path, (1, 1))  # older than this process
    return path


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = atomic_write_text(tmp_path / "result.csv", "old")

    def fail(tmp):
        Path(tmp).write_text("partial")
        raise RuntimeError("stopped")

    with pytest.raises(RuntimeError, match="stopped"):
        atomic_write(target, fail)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.csv"]


def test_the_temporary_is_hidden_and_names_its_writer(tmp_path):
    seen = []
    atomic_write(tmp_path / "result.csv", lambda tmp: seen.append(Path(tmp)) or Path(tmp).touch())
    assert seen[0].name.startswith(f".result.csv.{os.getpid()}-")
    assert seen[0].suffix == ".tmp" and seen[0].parent == tmp_path


def test_stale_temporaries_of_the_target_go_and_nothing_else(tmp_path):
    dead = _dead_pid()
    old = {  # all older than this process
        f".result.csv.{dead}-abcdefgh.tmp": "stale",
        ".result.csv.k2j4_9ab.tmp": "stale",  # the name without a pid
        f".result.csv.{os.getpid()}-abcdefgh.tmp": "kept",  # a live writer's
        f".result.csv.1.{dead}-abcdefgh.tmp": "kept",  # of the target result.csv.1
        f".other.csv.{dead}-abcdefgh.tmp": "kept",
        f"result.csv.{dead}-abcdefgh.tmp": "kept",  # not hidden: not a temporary
        f".result.csv.{dead}-abcdefgh.tmp.bak": "kept",
    }
    for name in old:
        (tmp_path / name).write_text("x")
        _age(tmp_path / name)
    newer = tmp_path / f".result.csv.{dead}-bcdefghi.tmp"  # written after this process started
    newer.write_text("x")
    atomic_write_text(tmp_path / "result.csv", "new")
    assert (tmp_path / "result.csv").read_text() == "new"
    assert {name for name in old if not (tmp_path / name).exists()} == {
        name for name, fate in old.items() if fate == "stale"
    }
    assert newer.exists()
    assert remove_stale_temporaries(tmp_path / "result.csv") == []


def test_a_sigkilled_writer_leaves_the_old_file_and_the_next_run_removes_its_temporary(tmp_path):
    target = atomic_write_text(tmp_path / "result.csv", "old")
    writer = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, str(target)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert writer.stdout.readline().strip() == "writing"
    finally:
        writer.send_signal(signal.SIGKILL)
        writer.wait(timeout=60)
        writer.stdout.close()
    assert writer.returncode == -signal.SIGKILL
    leftovers = [p for p in tmp_path.iterdir() if p.name != "result.csv"]
    assert len(leftovers) == 1 and leftovers[0].read_text() == "half a result"
    assert target.read_text() == "old"
    # The next run (a new process, started after the writer died) writes and cleans up.
    subprocess.run(
        [
            sys.executable,
            "-c",
            f"from envs.atomic import atomic_write_text as w; w({str(target)!r}, 'new')",
        ],
        cwd=ROOT,
        check=True,
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.csv"]
    assert target.read_text() == "new"
