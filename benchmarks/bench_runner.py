"""The study runner's own overhead: trials per second of a near-empty trial, per engine.

The trial is the toy study's ``estimate`` with one point (``--set max_points=1 batch_size=1``),
a few microseconds of work, so what is timed is the runner: expanding keys, shipping the task to a
worker, checking the tables against their schemas, storing the trial (Parquet and JSON, one
rename), and the second stage reading the first's tables. Each engine runs the study twice in
fresh run directories, with ``n`` and ``2 n`` seeds, ``--repeats`` times alternating (after one
untimed run that imports what the trials need); the difference of the two median wall times over
the ``2 n`` extra trials is the marginal cost of a trial, and what remains of the smaller run is
the fixed cost (spawning workers, starting a cluster, assembling tables, the manifest).

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_runner --seeds 100

Prints a table and writes JSON with its command (default ``benchmarks/results/runner.json``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from checks.cli import CommandParser, integer, output_file, run_command

PROG = "python -m benchmarks.bench_runner"
REPO_ROOT = Path(__file__).resolve().parents[1]

ENGINES = {
    "serial": {"workers": 1, "cluster": None},
    "2 workers": {"workers": 2, "cluster": None},
    "LocalCluster 2": {"workers": 1, "cluster": "local:2"},
}


def time_run(num_seeds: int, engine: dict, root: Path) -> tuple[float, int]:
    """Wall seconds of one run of ``2 * num_seeds`` trials, and that trial count."""
    from studies.config import resolve_config
    from studies.registry import get_study
    from studies.runner import run_study

    study = get_study("toy")
    sets = [("num_seeds", num_seeds), ("dims", [2]), ("max_points", 1), ("batch_size", 1)]
    config = resolve_config(study.config_class, profile=study.profiles["smoke"], sets=sets)
    out = Path(tempfile.mkdtemp(dir=root))
    start = time.perf_counter()
    summary = run_study(
        study, config, profile="smoke", out=out, use_cache=False, progress=False, **engine
    )
    seconds = time.perf_counter() - start
    if not summary.complete:
        raise RuntimeError(f"benchmark run did not complete: {summary.line()}")
    return seconds, summary.total


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: the studies and the benchmarks' helpers are imported after)."""
    parser = CommandParser(prog=PROG, description=__doc__.split("\n\n")[0])
    # The bounds refuse typos that would run for days; they are far above any setting used.
    parser.add_argument(
        "--seeds",
        type=integer(minimum=1, maximum=100_000),
        default=100,
        help="n: the runs have 2n and 4n trials",
    )
    parser.add_argument(
        "--repeats",
        type=integer(minimum=1, maximum=1000),
        default=3,
        help="timed pairs of runs per engine",
    )
    parser.add_argument(
        "--out", type=output_file(".json"), default=REPO_ROOT / "benchmarks/results/runner.json"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_command(PROG, lambda: _run(args, argv))


def _run(args: argparse.Namespace, argv: list[str] | None) -> int:
    from benchmarks.machine import describe_machine, finish_machine
    from benchmarks.timing import command_line, write_json

    machine = describe_machine()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, engine in ENGINES.items():
            time_run(1, engine, Path(tmp))  # imports, caches: not timed
            smalls, larges = [], []
            for _ in range(args.repeats):
                seconds, small_trials = time_run(args.seeds, engine, Path(tmp))
                smalls.append(seconds)
                seconds, large_trials = time_run(2 * args.seeds, engine, Path(tmp))
                larges.append(seconds)
            small, large = statistics.median(smalls), statistics.median(larges)
            per_trial = (large - small) / (large_trials - small_trials)
            rows.append(
                {
                    "engine": name,
                    "trials_small": small_trials,
                    "seconds_small": small,
                    "seconds_small_repeats": smalls,
                    "trials_large": large_trials,
                    "seconds_large": large,
                    "seconds_large_repeats": larges,
                    "marginal_ms_per_trial": 1e3 * per_trial,
                    "marginal_trials_per_s": 1.0 / per_trial if per_trial > 0 else None,
                    "fixed_seconds": small - per_trial * small_trials,
                }
            )
            print(
                f"{name:>15}: {1e3 * per_trial:6.1f} ms per trial ({1 / per_trial:6.1f} trials/s), "
                f"fixed {rows[-1]['fixed_seconds']:5.1f} s",
                flush=True,
            )
    write_json(
        args.out,
        {
            "command": command_line("benchmarks.bench_runner", argv),
            "machine": finish_machine(machine),
            "seeds": args.seeds,
            "repeats": args.repeats,
            "results": rows,
        },
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
