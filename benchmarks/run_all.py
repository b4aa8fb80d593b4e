"""Every benchmark in one command: one summary table on stdout, one JSON file.

Run from the repository root::

    nice -n 5 .venv/bin/python -m benchmarks            # full (its run time: benchmarks/README.md)
    nice -n 5 .venv/bin/python -m benchmarks --quick    # a few minutes, a smoke check
    .venv/bin/python -m benchmarks --smoke              # seconds: structure only (the test)

Options: ``--only SECTION ...`` runs some sections; ``--output PATH`` (default
``benchmarks/results/summary.json``, ``summary_quick.json`` / ``summary_smoke.json`` for the
small modes); ``--note TEXT`` is stored with the machine description (say what else was
running); ``--verbose`` shows the benchmarks' own output.

Sections, each a call of an existing benchmark's function (their modules document what they
measure):

* ``predictive``: :func:`benchmarks.bench_predictive.run_predictive_benchmark` (BBB fast path
  against Pyro ``Predictive`` and a bare batched matmul; MC-dropout batched against looped);
* ``rollouts``: :func:`benchmarks.bench_rollouts.run_rollout_benchmark`;
* ``training``: :func:`benchmarks.bench_training.run_training_benchmark`;
* ``gp``: :func:`benchmarks.bench_gp.run_gp_benchmark` (exact and sparse GP fits, the GP and
  ensemble controllers);
* ``low_dim_envs``: ``benchmarks.bench_low_dim_envs.main``;
* ``mujoco_steps``: ``benchmarks.bench_mujoco_steps.main`` (env steps/s with the committed
  expert, medians over rotating rounds);
* ``end_to_end``: wall time of the main job (``python -m studies.quickstart``, what ``make run``
  runs) and of every study profile found by :func:`benchmarks.end_to_end.discover_study_jobs`.

Every figure in the table says what it was compared with, measured side by side in the same
run, the ratio, and the target where one is stated. The JSON holds the machine (CPU
model, cores, load average at start and end, versions, threads, git SHA, date:
:func:`benchmarks.machine.describe_machine`, as in every benchmark's own JSON), the settings of
the mode, every section's raw results and the table's rows.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from benchmarks.suite import default_output, format_run_header, run_suite
from benchmarks.suite_config import SECTIONS, BenchmarkSuiteConfig
from benchmarks.summary_table import SummaryRow, collect_rows, format_summary_table
from checks.cli import CommandParser, existing_file, output_file, refuse_repeats, run_command

PROG = "python -m benchmarks"


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: what it imports does not import torch or the envs)."""
    parser = CommandParser(prog=PROG, description=__doc__.split("\n\n")[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--quick", action="store_true", help="a few minutes: a smoke check")
    group.add_argument("--smoke", action="store_true", help="seconds: tiny sizes, structure only")
    parser.add_argument(
        "--only",
        nargs="+",
        choices=SECTIONS,
        default=None,
        metavar="SECTION",
        help=f"sections to run, each once ({', '.join(SECTIONS)})",
    )
    parser.add_argument(
        "--output", type=output_file(".json"), default=None, help="summary JSON path"
    )
    parser.add_argument("--note", default=None, help="stored with the machine (what else ran)")
    parser.add_argument("--verbose", action="store_true", help="show the benchmarks' own output")
    parser.add_argument(
        "--from-json",
        type=existing_file,
        default=None,
        metavar="SUMMARY",
        help="run nothing: print the table of a saved summary (its rows rebuilt by this version)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    refuse_repeats(parser, "--only", args.only)
    if args.from_json is not None:
        given = [
            option
            for option, value in (
                ("--quick", args.quick),
                ("--smoke", args.smoke),
                ("--only", args.only),
                ("--output", args.output),
                ("--note", args.note),
            )
            if value
        ]
        if given:
            parser.error(f"argument --from-json: not allowed with {' '.join(given)}")
        try:
            summary = json.loads(args.from_json.read_text(encoding="utf-8"))
            header = format_run_header(summary)
            rows = collect_rows(summary["sections"])
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
            parser.error(
                f"argument --from-json: {args.from_json} is not a benchmark summary ({err!r})"
            )
        print(header)
        print()
        print(format_summary_table(rows))
        return 0
    return run_command(PROG, lambda: _run(args, argv))


def _run(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    from benchmarks.timing import write_json  # imports the envs: after parsing

    mode = "smoke" if args.smoke else "quick" if args.quick else "full"
    config = BenchmarkSuiteConfig.for_mode(mode, sections=args.only)
    command = " ".join([PROG, *(sys.argv[1:] if argv is None else argv)])
    summary = run_suite(config, note=args.note, command=command, verbose=args.verbose)
    print(format_run_header(summary))
    print()
    print(format_summary_table([SummaryRow(**row) for row in summary["figures"]]))
    output = args.output or default_output(mode)
    write_json(output, summary, indent=1)
    print(f"\nwrote {output}")
    if summary["failed_sections"]:
        print(f"FAILED sections: {summary['failed_sections']}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
