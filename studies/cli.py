"""``python -m studies`` (and the ``unsure`` console script): list, describe, run, reproduce,
schemas, report, index.

Every argument is checked before any work starts; a user mistake exits with status 2 and one
line on stderr, with nothing written. Heavy modules (the studies, torch) are imported only after
parsing, so ``--help`` answers at once.

Exit status: 0 done; 1 some trials failed (named in the last line); 2 a usage error; 3 stopped by
``--max-minutes`` with trials left (rerun the same command to resume); 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from checks.cli import (
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    CommandParser,
    integer,
    number,
    output_directory,
    output_file,
    seed,
)
from studies.registry import STUDIES, get_study, list_studies

PROG = "python -m studies"


class _UsageError(Exception):
    """A user mistake found after parsing (exit 2, one line)."""


def build_parser() -> argparse.ArgumentParser:
    names = list_studies()
    parser = CommandParser(prog=PROG, description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=CommandParser)

    commands.add_parser("list", help="list the studies")

    describe = commands.add_parser("describe", help="a study's config fields and profiles")
    describe.add_argument("study", choices=names, metavar="STUDY", help=", ".join(names))

    run = commands.add_parser(
        "run",
        help="run, resume or extend a study",
        description="Run a study: profile, then --config, then --set overrides, then --seed.",
    )
    run.add_argument("study", choices=names, metavar="STUDY", help=", ".join(names))
    run.add_argument("--profile", default="default", help="smoke, default or paper (default)")
    run.add_argument("--config", type=Path, metavar="FILE.toml", help="TOML file of overrides")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a field (dotted key, TOML value: --set train.contexts=[65]); repeatable",
    )
    run.add_argument("--seed", type=seed, help="the run seed (same as --set seed=N)")
    run.add_argument(
        "--out",
        type=output_directory,
        metavar="DIR",
        help="run directory (default: reports/runs/...)",
    )
    engine = run.add_mutually_exclusive_group()
    engine.add_argument(
        "--workers",
        type=integer(minimum=1),
        default=1,
        help="local worker processes (1: this process)",
    )
    engine.add_argument(
        "--cluster", metavar="ADDR", help="Dask: local:N (a new LocalCluster) or tcp://HOST:PORT"
    )
    run.add_argument(
        "--max-minutes",
        type=number(positive=True),
        metavar="M",
        help="submit no new trials after M minutes (trials in flight finish); rerun to resume",
    )
    run.add_argument(
        "--narrow",
        action="store_true",
        help="let an axis lose values: the stored trials outside the new grid stay on disk, "
        "left out of the tables (without it such a change is refused)",
    )
    cache = run.add_mutually_exclusive_group()
    cache.add_argument(
        "--cache-dir",
        type=output_directory,
        metavar="DIR",
        help="content cache (default: $UNSURE_CACHE_DIR or reports/cache)",
    )
    cache.add_argument("--no-cache", action="store_true", help="compute every intermediate result")
    run.add_argument(
        "--no-progress", action="store_true", help="a plain line per trial, even on a terminal"
    )
    run.add_argument(
        "--no-report",
        action="store_true",
        help="write no HTML report (nor index page) after the sitting; python -m studies report "
        "RUN_DIR writes it later",
    )

    reproduce = commands.add_parser(
        "reproduce",
        help="run the paper profiles of the three studies and publish what holds",
        description="Run (or resume) the paper profile of every study of the reproduction, "
        "then publish the runs, their reports and a README of the paper's claims under OUT. "
        "Rerun the same command to resume; --max-minutes bounds a sitting.",
    )
    reproduce.add_argument(
        "--studies",
        type=_study_list,
        metavar="A,B",
        help="the studies, comma-separated (default: uncertainty_reward,scaling,query_efficiency)",
    )
    reproduce.add_argument(
        "--profile", default="paper", help="the profile of every study (default: paper)"
    )
    reproduce.add_argument(
        "--out",
        type=output_directory,
        default=Path("reports") / "paper",
        metavar="DIR",
        help="where the published runs, index and README go (default: reports/paper)",
    )
    reproduce.add_argument(
        "--runs-dir",
        type=output_directory,
        default=Path("reports") / "runs" / "paper",
        metavar="DIR",
        help="where the runs are kept while they run (default: reports/runs/paper)",
    )
    reproduce.add_argument(
        "--workers", type=integer(minimum=1), default=2, help="local worker processes (default 2)"
    )
    reproduce.add_argument(
        "--max-minutes",
        type=number(positive=True),
        metavar="M",
        help="start no trial after M minutes of this sitting; rerun to resume",
    )
    reproduce.add_argument(
        "--cache-dir",
        type=output_directory,
        metavar="DIR",
        help="content cache (default: $UNSURE_CACHE_DIR or reports/cache)",
    )
    reproduce.add_argument(
        "--num-seeds",
        type=integer(minimum=1),
        metavar="N",
        help="a first pass with N seeds per study (extended later; never published)",
    )
    reproduce.add_argument(
        "--handover",
        type=output_directory,
        metavar="DIR",
        help="carry unfinished runs between machines: unpack DIR/STUDY.tar.xz where a run "
        "directory is missing, and pack every unpublished run there after the sitting",
    )
    reproduce.add_argument(
        "--checkpoint-minutes",
        type=number(positive=True),
        metavar="M",
        help="with --handover: also pack the running study there every M minutes",
    )
    reproduce.add_argument(
        "--no-progress", action="store_true", help="a plain line per trial, even on a terminal"
    )

    schemas = commands.add_parser("schemas", help="the tidy tables' schemas as Markdown")
    schemas.add_argument("study", nargs="?", choices=names, metavar="STUDY", help=", ".join(names))

    report = commands.add_parser(
        "report",
        help="write a run's HTML report (RUN_DIR/report/index.html)",
        description="Write RUN_DIR/report/index.html (self-contained) and its figures as PNG and "
        "SVG under RUN_DIR/report/figures/.",
    )
    report.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    report.add_argument(
        "--text", action="store_true", help="print a text summary of the tables instead"
    )

    index = commands.add_parser(
        "index",
        help="write the index page of every run (reports/index.html)",
        description="List every run under the runs directory, with its headline numbers and a "
        "link to its report, in one HTML page.",
    )
    index.add_argument(
        "--runs-dir",
        type=Path,
        default=Path("reports") / "runs",
        metavar="DIR",
        help="the directory that holds the run directories (default: reports/runs)",
    )
    index.add_argument(
        "--out",
        type=output_file(".html"),
        metavar="FILE",
        help="the page (default: index.html beside DIR)",
    )
    return parser


def _study_list(text: str) -> tuple[str, ...]:
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    unknown = [n for n in names if n not in STUDIES]
    if not names or unknown:
        raise argparse.ArgumentTypeError(
            f"unknown studies {', '.join(unknown) or repr(text)}; studies: "
            f"{', '.join(list_studies())}"
        )
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"studies repeat in {text!r}")
    return names


def _command_reproduce(args: argparse.Namespace) -> int:
    from studies.reproduce import REPRODUCTION_STUDIES, reproduce

    names = args.studies or REPRODUCTION_STUDIES
    missing = [n for n in names if n not in STUDIES]
    if missing:
        raise _UsageError(f"studies not registered: {', '.join(missing)}")
    for name in names:
        if args.profile not in get_study(name).profiles:
            raise _UsageError(f"study {name} has no profile {args.profile!r}")
    if args.checkpoint_minutes is not None and args.handover is None:
        raise _UsageError("--checkpoint-minutes needs --handover (where the checkpoints go)")
    if args.out.resolve() == args.runs_dir.resolve():
        raise _UsageError(
            "--out and --runs-dir must differ (runs are published from one to the other)"
        )

    from studies.config import ConfigError
    from studies.engines import EngineError
    from studies.runner import RunConflict
    from studies.store import RunError

    try:
        summary = reproduce(
            studies=names,
            profile=args.profile,
            out=args.out,
            runs_dir=args.runs_dir,
            workers=args.workers,
            max_minutes=args.max_minutes,
            cache_dir=args.cache_dir,
            progress=False if args.no_progress else None,
            num_seeds=args.num_seeds,
            handover=args.handover,
            checkpoint_minutes=args.checkpoint_minutes,
        )
    except (RunConflict, EngineError, RunError, ConfigError) as err:
        raise _UsageError(str(err)) from None
    for line in summary.lines():
        print(line, file=sys.stderr if summary.exit_code else sys.stdout)
    return summary.exit_code


def _command_list() -> int:
    width = max(map(len, STUDIES))
    for name in list_studies():
        print(f"{name:<{width}}  {STUDIES[name][1]}")
    return 0


def _command_describe(name: str) -> int:
    import dataclasses

    from studies.config import field_docs

    study = get_study(name)
    print(f"{name}: {STUDIES[name][1]}\n\nfields (--set NAME=VALUE):")
    docs = field_docs(study.config_class)
    for f in dataclasses.fields(study.config_class):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        axis = " [axis]" if f.name in study.axes else ""
        print(f"  {f.name} = {default!r}{axis}\n      {docs.get(f.name, '')}")
    print("\nprofiles:")
    for profile, values in study.profiles.items():
        print(f"  {profile}: {dict(values)}")
    return 0


def _command_run(args: argparse.Namespace) -> int:
    from studies.config import ConfigError, load_toml, parse_set, resolve_config
    from studies.engines import parse_cluster

    study = get_study(args.study)
    if args.profile not in study.profiles:
        raise _UsageError(
            f"unknown profile {args.profile!r} of study {args.study}; profiles: "
            f"{', '.join(study.profiles)}"
        )
    if args.cluster is not None:
        try:
            parse_cluster(args.cluster)
        except ValueError as err:
            raise _UsageError(str(err)) from None
    try:
        file_values = load_toml(args.config) if args.config is not None else None
        sets = [parse_set(text) for text in args.set]
        if args.seed is not None:
            sets.append(("seed", args.seed))
        config = resolve_config(
            study.config_class,
            profile=study.profiles[args.profile],
            file_values=file_values,
            sets=sets,
        )
    except ConfigError as err:
        raise _UsageError(str(err)) from None

    from studies.engines import EngineError
    from studies.runner import RunConflict, run_study

    try:
        summary = run_study(
            study,
            config,
            profile=args.profile,
            out=args.out,
            workers=args.workers,
            cluster=args.cluster,
            max_minutes=args.max_minutes,
            cache_dir=args.cache_dir,
            use_cache=not args.no_cache,
            progress=False if args.no_progress else None,
            report=not args.no_report,
            narrow=args.narrow,
        )
    except (RunConflict, EngineError) as err:
        raise _UsageError(str(err)) from None
    if summary.report is not None:
        print(f"report: {summary.report}")
        for line in _headline_lines(summary.path):
            print(f"  {line}")
    print(summary.line(), file=sys.stderr if summary.exit_code else sys.stdout)
    return summary.exit_code


def _headline_lines(run_dir: Path) -> list[str]:
    """The study's headline numbers as ``label: value [low, high]`` lines (none if unreadable:
    the report is written and named, and a summary line must not fail the run)."""
    try:
        from studies.reports.sections import study_headline
        from studies.store import load_run

        return [f"{s.label}: {s.text}" for s in study_headline(load_run(run_dir))]
    except Exception as err:  # the run is stored and its report written; say why, go on
        return [f"(no headline numbers: {type(err).__name__}: {err})"]


def _command_schemas(name: str | None) -> int:
    from studies.schemas import schemas_markdown

    print(
        schemas_markdown(
            s for n in ([name] if name else list_studies()) for s in get_study(n).schemas
        ),
        end="",
    )
    return 0


def _command_report(run_dir: Path, *, text: bool) -> int:
    from studies.store import RunError, load_run

    if not text:
        from studies.reports import write_report

        try:
            print(write_report(run_dir))
        except RunError as err:
            raise _UsageError(str(err)) from None
        except OSError as err:
            raise _UsageError(f"cannot write the report of {run_dir}: {err}") from None
        return 0
    try:
        run = load_run(run_dir)
    except RunError as err:
        raise _UsageError(str(err)) from None
    manifest = run.manifest
    trials, git = manifest["trials"], manifest["git"]
    state = "complete" if run.complete else "incomplete"
    commit = (git["commit"] or "unknown")[:12] + (" (dirty)" if git["dirty"] else "")
    print(
        f"{manifest['study']} ({manifest['profile']}), {state}: {trials['done']}/{trials['total']} "
        f"trials, {trials['failed']} failed; commit {commit}, {manifest['machine']['cpu_model']}"
    )
    for name, frame in run.tables.items():
        print(f"\n{name}: {len(frame)} rows\n{frame.head(10).to_string(index=False)}")
    return 0


def _command_index(runs_dir: Path, out: Path | None) -> int:
    if not runs_dir.is_dir():
        raise _UsageError(f"--runs-dir {runs_dir} is not a directory")
    if out is not None and out.is_dir():
        raise _UsageError(f"--out {out} is a directory; give the page's file name")
    from studies.reports import write_index

    try:
        print(write_index(runs_dir, out))
    except OSError as err:
        raise _UsageError(f"cannot write the index page: {err}") from None
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            return _command_list()
        if args.command == "describe":
            return _command_describe(args.study)
        if args.command == "run":
            return _command_run(args)
        if args.command == "reproduce":
            return _command_reproduce(args)
        if args.command == "schemas":
            return _command_schemas(args.study)
        if args.command == "index":
            return _command_index(args.runs_dir, args.out)
        return _command_report(args.run_dir, text=args.text)
    except _UsageError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # the reader of stdout went away (``| head``): not an error
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (Python's documented recipe)
        return 0
    except KeyboardInterrupt:
        print(
            f"{PROG}: interrupted; finished trials are kept, rerun the same command to resume",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
