"""Every command of the project keeps one bar (``checks.cli``).

``--help`` imports none of the heavy libraries (torch alone takes seconds: a wall-time bound
would be flaky on a loaded machine, the imports are not); a malformed invocation exits with
status 2 and one line on stderr, before any work; Ctrl-C exits with status 130 and one line,
without a traceback.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = (
    "bench_furuta_transfer",
    "bench_gp",
    "bench_low_dim_envs",
    "bench_mujoco_steps",
    "bench_predictive",
    "bench_rollouts",
    "bench_runner",
    "bench_training",
)
# What each command is run as: ("module", name) for ``python -m``, ("script", path).
COMMANDS = {
    "python -m studies.quickstart": ("module", "studies.quickstart"),
    "python -m benchmarks": ("module", "benchmarks"),
    **{f"python -m benchmarks.{b}": ("module", f"benchmarks.{b}") for b in BENCHMARKS},
    "scripts/train_experts.py": ("script", "scripts/train_experts.py"),
    "scripts/evaluate_experts.py": ("script", "scripts/evaluate_experts.py"),
}
# Seconds to import, each, on the 2-core machines the project runs on (or pulled in by them).
HEAVY = ("torch", "pyro", "gpytorch", "pandas", "stable_baselines3", "sb3_contrib", "mujoco")

# Runs a command's --help in this interpreter and reports which heavy modules it imported.
HELP_RUNNER = """
import json, runpy, sys
kind, target, heavy, report = sys.argv[1], sys.argv[2], sys.argv[3].split(","), sys.argv[4]
sys.argv = [target, "--help"]
try:
    if kind == "module":
        runpy.run_module(target, run_name="__main__", alter_sys=True)
    else:
        runpy.run_path(target, run_name="__main__")
    code = None
except SystemExit as exit:
    code = exit.code
with open(report, "w") as fh:
    json.dump({"code": code, "imported": [m for m in heavy if m in sys.modules]}, fh)
"""


def argv_of(command: str) -> list[str]:
    kind, target = COMMANDS[command]
    return (
        [sys.executable, "-m", target] if kind == "module" else [sys.executable, str(ROOT / target)]
    )


@pytest.mark.parametrize("command", list(COMMANDS))
def test_help_answers_without_the_heavy_imports(command, tmp_path):
    kind, target = COMMANDS[command]
    report = tmp_path / "report.json"
    done = subprocess.run(
        [sys.executable, "-c", HELP_RUNNER, kind, target, ",".join(HEAVY), str(report)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(report.read_text())
    assert result["code"] == 0
    assert done.stdout.startswith(f"usage: {command}"), done.stdout[:200]
    assert result["imported"] == [], f"--help imported {result['imported']}"


def test_the_runner_sees_a_heavy_import(tmp_path):
    """The check above can fail: a module that imports torch before parsing is caught."""
    module = tmp_path / "heavy_cli.py"
    module.write_text("import argparse, torch\nargparse.ArgumentParser().parse_args()\n")
    report = tmp_path / "report.json"
    subprocess.run(
        [sys.executable, "-c", HELP_RUNNER, "script", str(module), ",".join(HEAVY), str(report)],
        cwd=ROOT,
        check=True,
        capture_output=True,
        timeout=120,
    )
    assert json.loads(report.read_text())["imported"] == ["torch"]


def _malformed(tmp_path: Path) -> list[tuple[str, list[str], str]]:
    """(command, arguments, what the error line says) for each refused invocation."""
    not_a_dir = tmp_path / "a-file"
    not_a_dir.write_text("x")
    bad_out = str(not_a_dir / "out.json")
    qs, bm = "python -m studies.quickstart", "python -m benchmarks"
    train, evaluate = "scripts/train_experts.py", "scripts/evaluate_experts.py"
    cases = [
        (qs, ["--num-episodes", "0"], "--num-episodes: must be an integer in [1, 1000], got 0"),
        (qs, ["--num-episodes", "1001"], "must be an integer in [1, 1000], got 1001"),
        (qs, ["--num-episodes", "2.5"], "expected an integer, got '2.5'"),
        (qs, ["--seed", "-1"], "--seed: must be an integer in [0,"),
        (qs, ["--seed", str(2**63)], "--seed: must be an integer in [0,"),
        (qs, ["--families", "BBB", "BBB"], "--families: 'BBB' given more than once"),
        (qs, ["--families", "no such policy"], "--families: invalid choice: 'no such policy'"),
        (qs, ["--families"], "--families: expected at least one argument"),
        (qs, ["--out", str(not_a_dir / "t.csv")], "is not a directory"),
        (qs, ["--out", "table.txt"], "--out: 'table.txt' must end in .csv"),
        (qs, ["--run-file", "run.csv"], "--run-file: 'run.csv' must end in .json"),
        (qs, ["--from-run-file", str(not_a_dir)], "is not a readable run file"),
        (qs, ["--from-run-file", "x.json", "--out", "a.csv"], "not allowed with --out"),
        (qs, ["--bogus"], "unrecognized arguments: --bogus"),
        (bm, ["--only", "gp", "gp"], "--only: 'gp' given more than once"),
        (bm, ["--only", "nope"], "--only: invalid choice: 'nope'"),
        (bm, ["--quick", "--smoke"], "not allowed with argument --quick"),
        (bm, ["--output", "summary.txt"], "must end in .json"),
        (bm, ["--output", bad_out], "is not a directory"),
        (bm, ["--from-json", str(tmp_path / "none.json")], "is not a file"),
        (bm, ["--from-json", str(not_a_dir)], "is not a benchmark summary"),
        (train, ["--max-attempts", "4"], "--max-attempts: must be an integer in [1, 3], got 4"),
        (train, ["--contexts", "0,x"], "--contexts: expected labels such as 0-9"),
        (train, ["--contexts", "3-1"], "--contexts: expected labels such as 0-9"),
        (train, ["--contexts", "0-40"], "HalfCheetah has no context '20'"),
        (train, ["--contexts", "1,1"], "--contexts: '1' given more than once"),
        (train, ["--domains", "Ant"], "--domains: invalid choice: 'Ant'"),
        (train, ["--domains", "Swimmer", "Swimmer"], "'Swimmer' given more than once"),
        (train, ["--total-timesteps", "0"], "must be an integer >= 1, got 0"),
        (train, ["--work-dir", str(not_a_dir)], "exists and is not a directory"),
        (train, ["--out-dir", str(not_a_dir / "x")], "is not a directory"),
        (evaluate, ["--contexts", "9-3"], "--contexts: expected LO-HI or N"),
        (evaluate, ["--contexts", "0-99"], "has no context '20'"),
        (evaluate, ["--domains", "Swimmer", "Swimmer"], "'Swimmer' given more than once"),
        (evaluate, ["--experts-dir", str(tmp_path / "none")], "is not a directory"),
        (evaluate, ["--out-dir", str(not_a_dir)], "exists and is not a directory"),
        (evaluate, ["--cache-dir", str(not_a_dir / "c")], "is not a directory"),
    ]
    bench = "python -m benchmarks."
    cases += [
        (bench + "bench_furuta_transfer", ["--train", "0", "0"], "'0' given more than once"),
        (bench + "bench_furuta_transfer", ["--train", "9"], "has no context '9'"),
        (
            bench + "bench_furuta_transfer",
            ["--action-noise", "-0.1"],
            "must be a number in [0.0, 100.0]",
        ),
        (bench + "bench_furuta_transfer", ["--action-noise", "nan"], "finite number"),
        (bench + "bench_furuta_transfer", ["--hidden", "0"], "must be an integer in [1, 4096]"),
        (bench + "bench_furuta_transfer", ["--noise-scale", "0"], "positive number"),
        (bench + "bench_furuta_transfer", ["--num-demos", "1e9"], "expected an integer"),
        (bench + "bench_gp", ["--threads", "0"], "--threads: must be an integer in [1,"),
        (bench + "bench_gp", ["--output", bad_out], "is not a directory"),
        (bench + "bench_gp", ["--baseline-only"], "--baseline-only needs --baseline-rev"),
        (bench + "bench_gp", ["--baseline-rev", "no-such-rev"], "is not a commit"),
        (bench + "bench_low_dim_envs", ["--quick", "--smoke"], "not allowed with argument"),
        (bench + "bench_low_dim_envs", ["--furuta-episodes", "0"], "must be an integer in [1,"),
        (bench + "bench_mujoco_steps", ["--rounds", "0"], "--rounds: must be an integer in [1,"),
        (bench + "bench_mujoco_steps", ["--steps", "x"], "--steps: expected an integer"),
        (bench + "bench_mujoco_steps", ["--domains", "Ant"], "invalid choice: 'Ant'"),
        (bench + "bench_mujoco_steps", ["--domains", "Swimmer", "Swimmer"], "more than once"),
        (bench + "bench_predictive", ["--block-seconds", "0"], "must be a positive number"),
        (bench + "bench_predictive", ["--rounds", "-3"], "must be an integer in [1,"),
        (bench + "bench_rollouts", ["--baseline-rev", "no-such-rev"], "is not a commit"),
        (bench + "bench_rollouts", ["--output", "r.csv"], "must end in .json"),
        (bench + "bench_runner", ["--seeds", "0"], "--seeds: must be an integer in [1,"),
        (bench + "bench_runner", ["--out", bad_out], "is not a directory"),
        (bench + "bench_training", ["--full-fit", "gp"], "--full-fit: invalid choice: 'gp'"),
        (bench + "bench_training", ["--full-fit", "bbb", "--full-fit", "bbb"], "more than once"),
        (bench + "bench_training", ["--min-run-time", "inf"], "finite number"),
        (bench + "bench_training", ["--baseline-rev", "HEAD~100000"], "is not a commit"),
    ]
    for command in COMMANDS:  # an unknown option, for every command
        cases.append((command, ["--no-such-option"], "unrecognized arguments: --no-such-option"))
    return cases


def test_malformed_invocations_exit_2_with_one_line(tmp_path):
    failures = []
    for command, args, message in _malformed(tmp_path):
        done = subprocess.run(
            [*argv_of(command), *args], cwd=ROOT, capture_output=True, text=True, timeout=300
        )
        lines = done.stderr.splitlines()
        ok = (
            done.returncode == 2
            and len(lines) == 1
            and lines[0].startswith(f"{command}: error: ")
            and message in lines[0]
            and not done.stdout
        )
        if not ok:
            failures.append(f"{command} {args}: status {done.returncode}, stderr {done.stderr!r}")
    assert not failures, "\n".join(failures)
    assert not any(tmp_path.rglob("*.json")) and not any(tmp_path.rglob("*.csv")), "wrote output"


def _wait_for_line(stream, marker: str) -> None:
    for line in stream:
        if marker in line:
            return
    pytest.fail(f"the command ended before printing {marker!r}")


# Gives the command its own Ctrl-C handler: a test runner started in the background (``nohup``,
# ``&`` in a non-interactive shell) ignores SIGINT, children inherit that, and a Python that starts
# with SIGINT ignored never raises KeyboardInterrupt. Reset, then exec: a default disposition
# survives exec (a preexec_fn would do the same but is unsafe in a threaded test worker).
_WITH_DEFAULT_SIGINT = (
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
    "os.execv(sys.argv[1], sys.argv[1:])"
)


def _interrupt(command: list[str], marker: str) -> tuple[int, str]:
    """Start ``command``, send SIGINT once ``marker`` is on its stderr; its status and the rest
    of its stderr. A child that outlives the signal by two minutes is killed and fails the test
    (instead of running its whole workload)."""
    launcher = [sys.executable, "-c", _WITH_DEFAULT_SIGINT]
    process = subprocess.Popen([*launcher, *command], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_line(process.stderr, marker)
        process.send_signal(signal.SIGINT)
        _, rest = process.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{command[0]} did not stop within 2 minutes of SIGINT")
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    return process.returncode, rest


@pytest.mark.slow
def test_ctrl_c_during_the_work_exits_130_with_one_line(tmp_path):
    """SIGINT once the quickstart has started fitting (it says so on stderr)."""
    command = [*argv_of("python -m studies.quickstart"), "--families", "exact GP"]
    status, rest = _interrupt(command, "Sliding block: fitting")
    assert status == 130
    assert rest == "python -m studies.quickstart: interrupted\n"


@pytest.mark.slow
@pytest.mark.parametrize("command", ["python -m benchmarks.bench_gp", "scripts/train_experts.py"])
def test_ctrl_c_during_the_heavy_imports_exits_130_with_one_line(command, tmp_path):
    """SIGINT while torch is being imported, after the early parse (-X importtime prints each
    import as it finishes, so the signal lands inside ``import torch``)."""
    kind, target = COMMANDS[command]
    python = [sys.executable, "-X", "importtime"]
    argv = [*python, "-m", target] if kind == "module" else [*python, target]
    extra = ["--output", str(tmp_path / "gp.json")] if "bench_gp" in command else []
    extra = extra or ["--work-dir", str(tmp_path / "work"), "--out-dir", str(tmp_path / "out")]
    status, rest = _interrupt([*argv, *extra], " torch.")
    assert status == 130
    assert [line for line in rest.splitlines() if not line.startswith("import time:")] == [
        f"{command}: interrupted"
    ]
    assert not (tmp_path / "gp.json").exists() and not (tmp_path / "out").exists()
