"""Where the reproduction's time goes, and what the whole of it will cost: a profile of the runs of
``python -m studies reproduce``, finished or not.

It reads each study's run under ``--runs-dir`` (``reports/runs/paper`` by default): every finished
trial's wall and CPU time (the runner records both), and, where a study's tables say, the time its
fits took. Trials are grouped into cells (the trial key without its seed) and the cells by study,
stage, domain and family or gate. For each group it gives the trials done and the trials the full
profile has, their CPU time, the share spent fitting (the rest is rollouts and evaluation), and a
projection of the whole profile: each cell's mean CPU time per trial times its number of trials in
the full config. The mean is over the trials that fitted: a trial whose fit the study's fit table
marks as a cache hit (``trials_cached``) is left out where its cell has others. A cell with no
finished trial yet borrows its group's mean (marked ``projected_from``), so run a first pass
(``python -m studies reproduce --num-seeds 2``) before trusting the projection. The runner's own
time (storing trials, tables, the manifest, reports) is each sitting's wall time times that
sitting's workers, summed over the run's sittings, less its trials' wall time (an idle worker at
a sitting's end counts in it). A run still in its first sitting (no manifest yet) is
profiled from its finished trials, their fit times from the trials' own tables, without the
runner's time (``runner_overhead_s`` null).

A reproduction study whose run directory is not under ``--runs-dir`` (run directories stay on
the machine that ran them) but which is published under ``--published-dir`` (``reports/paper``)
is profiled from its published manifest: its trial records and fit table, grouped by the trial
ids (:func:`profile_published`).

CPU time is the measure because the reproduction may run while other work holds the cores; the
projected wall time is the projected CPU time over ``--workers``, the fastest two busy workers
can go (a run that leaves a core idle at its end takes longer).

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_reproduction

Prints a Markdown table and writes JSON with its command (default
``benchmarks/results/reproduction.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

from checks.cli import CommandParser, integer, output_file, run_command

PROG = "python -m benchmarks.bench_reproduction"
REPO_ROOT = Path(__file__).resolve().parents[1]

SEED_FIELDS = ("seed_index", "seed")
"""Key fields that name a seed: a cell is a trial key without them."""

GROUP_FIELDS = ("domain", "family", "gate", "protocol")
"""Key fields that name a group in the profile (those a study's keys have)."""

FIT_TABLES = {
    "uncertainty_reward": ("fits", "fit_time_s"),
    "scaling": ("cost", "tuning_time_s"),
    "query_efficiency": ("requests", "fit_time_s"),
}
"""The table and column that hold each study's fit seconds (rows with ``cache_hit`` true are
left out: a cached fit costs a read, and its column repeats the original fit's time). A scaling
trial fits every tuning candidate and keeps one: its cost table's ``fit_time_s`` is the kept
fit's time alone, ``tuning_time_s`` every candidate's."""


def _cell(key: dict[str, Any]) -> str:
    return json.dumps({k: v for k, v in key.items() if k not in SEED_FIELDS}, sort_keys=True)


def _group(stage: str, key: dict[str, Any]) -> tuple[str, ...]:
    return (stage, *(str(key[f]) for f in GROUP_FIELDS if f in key))


def _group_of_cell(stage: str, cell: str) -> tuple[str, ...]:
    return _group(stage, json.loads(cell))


def _fit_table(run_dir: Path, study: str) -> Any:
    """The study's fit table: the run's, or, before a sitting has assembled it, the finished
    trials' own (``None`` where the study has none)."""
    import pandas as pd

    if study not in FIT_TABLES:
        return None
    name, _ = FIT_TABLES[study]
    path = run_dir / "tables" / f"{name}.parquet"
    if path.is_file():
        return pd.read_parquet(path)
    parts = sorted(run_dir.glob(f"trials/*/*/tables/{name}.parquet"))
    return pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True) if parts else None


def _fit_seconds(run_dir: Path, study: str) -> dict[tuple[str, ...], float]:
    """Fit seconds by group, from the study's fit table (empty where it has none)."""
    frame = _fit_table(run_dir, study)
    if frame is None or FIT_TABLES[study][1] not in frame.columns:
        return {}
    column = FIT_TABLES[study][1]
    if "cache_hit" in frame.columns:
        frame = frame[~frame["cache_hit"].astype(bool)]
    fields = [f for f in GROUP_FIELDS if f in frame.columns]
    if not fields:
        # Keys without group fields (a toy study): the table names no stage either, so every
        # stage's single group is charged the study's whole fit time.
        return {(): float(frame[column].sum())}
    out: dict[tuple[str, ...], float] = defaultdict(float)
    for values, seconds in frame.groupby(fields, dropna=False)[column].sum().items():
        values = values if isinstance(values, tuple) else (values,)
        out[tuple(map(str, values))] += float(seconds)
    return dict(out)


def _cached_trials(run_dir: Path, study: str) -> Any:
    """A predicate on trial keys: whether any of the trial's fits was a cache hit (from the
    study's fit table, matched on the key fields the table has). Such a trial cost a read
    instead of a fit, so it is left out of its cell's mean CPU time where the cell has others;
    a reproduction resumed after a change of profile reuses cached fits this way."""
    frame = _fit_table(run_dir, study)
    if frame is None or "cache_hit" not in frame.columns:
        return lambda key: False
    hits = frame[frame["cache_hit"].astype(bool)]
    known: dict[tuple[str, ...], set[tuple[str, ...]]] = {}

    def cached(key: dict[str, Any]) -> bool:
        fields = tuple(sorted(k for k in key if k in hits.columns))
        if not fields or hits.empty:
            return False
        if fields not in known:
            known[fields] = set(hits[list(fields)].astype(str).itertuples(index=False, name=None))
        return tuple(str(key[f]) for f in fields) in known[fields]

    return cached


def _cell_mean(records: list[dict[str, Any]], cached: Any) -> tuple[float, int]:
    """Mean CPU seconds per trial over the cell's trials that fitted (all of them if every one
    was cached), and how many were cached."""
    cold = [r for r in records if not cached(r["key"])]
    used = cold or records
    return sum(r.get("cpu_time_s") or 0.0 for r in used) / len(used), len(records) - len(cold)


def _upstream_tables(
    run_dir: Path, stages: dict[str, list[dict[str, Any]]], stage: Any
) -> dict[str, Any]:
    """The tables of ``stage``'s upstream trials, concatenated (what the runner passes its
    ``keys``)."""
    import pandas as pd

    from studies.store import RunStore

    store = RunStore(run_dir)
    collected: dict[str, list[Any]] = defaultdict(list)
    for name in stage.reads:
        for record in stages.get(name, []):
            for table, frame in store.read_trial_tables(record["tid"]).items():
                collected[table].append(frame)
    return {table: pd.concat(frames, ignore_index=True) for table, frames in collected.items()}


def _full_keys(study: Any, config: Any) -> dict[str, list[dict]]:
    """The full config's trial keys by stage; empty for a stage whose keys need its upstream's
    tables (:func:`profile_study` derives them once the upstream is complete, and until then
    projects the stage from the trials found so far)."""
    return {
        stage.name: [] if stage.reads else [dict(k) for k in stage.keys(config, {})]
        for stage in study.stages
    }


def _canonical(key: dict[str, Any]) -> str:
    return json.dumps(key, sort_keys=True)


def _grid_predicate(study: Any, full: dict[str, list[dict]]) -> Any:
    """A predicate on stored trial records: whether one belongs to the profile's grid. A run
    narrowed since it ran (``run_study(..., narrow=True)``) keeps the others on disk, and they
    are neither done nor projected work of this profile. A stage whose keys come from its
    upstream's tables is matched on the fields its keys share with the first stage's (a
    random-request schedule belongs to the grid where the learner run it follows does)."""
    known = {name: {_canonical(k) for k in keys} for name, keys in full.items() if keys}
    first = full[study.stages[0].name]
    first_fields = set(first[0]) if first else set()

    def in_grid(record: dict[str, Any]) -> bool:
        key = record["key"]
        if record["stage"] in known:
            return _canonical(key) in known[record["stage"]]
        shared = sorted(set(key) & first_fields)
        return not shared or tuple(key[f] for f in shared) in {
            tuple(k[f] for f in shared) for k in first
        }

    return in_grid


def _worker_seconds(manifest: dict[str, Any]) -> float:
    """The worker seconds a run's sittings held: each sitting's wall time times its own workers
    (a run resumed with ``--workers 2`` after sittings on one worker held one core in those);
    sittings without both times are left out, as in :func:`studies.store.sittings_wall_s`."""
    from studies.store import sittings_wall_s

    fallback = int(manifest.get("workers") or 1)
    return sum(
        sittings_wall_s({"sittings": [sitting]}) * int(sitting.get("workers") or fallback)
        for sitting in manifest.get("sittings", [])
    )


def profile_study(run_dir: Path, study_name: str, profile: str) -> dict[str, Any]:
    """The profile of one study's run (see the module docstring)."""
    from studies.config import resolve_config
    from studies.registry import get_study
    from studies.store import sittings_wall_s

    study = get_study(study_name)
    # A run in its first sitting (or one whose sitting was killed) has no manifest yet: its
    # trials are profiled all the same, without the sittings' wall time.
    path = run_dir / "manifest.json"
    manifest = json.loads(path.read_text()) if path.is_file() else {}
    identity = json.loads((run_dir / "run.json").read_text())
    config = resolve_config(study.config_class, profile=study.profiles[profile])
    done: dict[str, dict[str, Any]] = {}
    for trial_json in sorted(run_dir.glob("trials/*/*/trial.json")):
        record = json.loads(trial_json.read_text())
        done[record["tid"]] = record
    full = _full_keys(study, config)

    def by_stage() -> dict[str, list[dict[str, Any]]]:
        in_grid = _grid_predicate(study, full)
        out: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for record in done.values():
            if in_grid(record):
                out[record["stage"]].append(record)
        return out

    stages = by_stage()
    first = study.stages[0].name
    if full[first] and len(stages.get(first, [])) == len(full[first]):
        # The upstream is complete: its trials' tables give the later stages' keys, as the
        # runner derives them, and the grid is matched on those.
        for stage in study.stages:
            if stage.reads and not full[stage.name]:
                upstream = _upstream_tables(run_dir, stages, stage)
                full[stage.name] = [dict(k) for k in stage.keys(config, upstream)]
        stages = by_stage()
    first_done, first_total = len(stages.get(first, [])), len(full[first])
    cached = _cached_trials(run_dir, study_name)
    rows: dict[tuple[str, ...], dict[str, Any]] = {}

    def row(group: tuple[str, ...]) -> dict[str, Any]:
        if group not in rows:
            rows[group] = {
                "study": study_name,
                "group": list(group),
                "trials_done": 0,
                "trials_total": 0,
                "cpu_s_done": 0.0,
                "wall_s_done": 0.0,
                "cpu_s_projected": 0.0,
                "cells_unmeasured": 0,
                "trials_cached": 0,
            }
        return rows[group]

    for stage in study.stages:
        records = stages.get(stage.name, [])
        by_cell: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for record in records:
            by_cell[_cell(record["key"])].append(record)
        for cell, cell_records in by_cell.items():
            entry = row(_group_of_cell(stage.name, cell))
            entry["trials_done"] += len(cell_records)
            entry["cpu_s_done"] += sum(r.get("cpu_time_s") or 0.0 for r in cell_records)
            entry["wall_s_done"] += sum(r["wall_time_s"] for r in cell_records)
        keys = full[stage.name]
        if not keys:
            # Keys known only from the upstream's tables: scale what ran by the first stage's
            # progress (the upstream's trials done over its total).
            scale = first_total / first_done if first_done else 0.0
            if not by_cell and not manifest.get("complete"):
                # Nothing of it ran yet, so neither its trials nor their cost are known: a row
                # of its own marks the projection as a lower bound instead of leaving it out (a
                # complete run without any has none to run).
                entry = row((stage.name,))
                entry["cells_unmeasured"] += 1
                entry["waits_for"] = list(stage.reads)
            for cell, cell_records in by_cell.items():
                entry = row(_group_of_cell(stage.name, cell))
                entry["trials_total"] += round(len(cell_records) * scale)
                mean, num_cached = _cell_mean(cell_records, cached)
                entry["trials_cached"] += num_cached
                entry["cpu_s_projected"] += mean * len(cell_records) * scale
            continue
        full_cells: dict[str, int] = defaultdict(int)
        for key in keys:
            full_cells[_cell(key)] += 1
        for cell, count in full_cells.items():
            entry = row(_group_of_cell(stage.name, cell))
            entry["trials_total"] += count
            measured = by_cell.get(cell)
            if measured:
                mean, num_cached = _cell_mean(measured, cached)
                entry["trials_cached"] += num_cached
            else:
                entry["cells_unmeasured"] += 1
                mean = None
            entry.setdefault("_pending", []).append((count, mean))
    for entry in rows.values():
        pending = entry.pop("_pending", [])
        measured = [m for _, m in pending if m is not None]
        fallback = sum(measured) / len(measured) if measured else None
        for count, mean in pending:
            value = mean if mean is not None else fallback
            if value is not None:
                entry["cpu_s_projected"] += value * count
        entry["projected_from"] = (
            "measured cells"
            if not entry["cells_unmeasured"]
            else ("group mean for unmeasured cells" if fallback is not None else "nothing measured")
        )
    fits = _fit_seconds(run_dir, study_name)
    for group, entry in rows.items():
        fit = sum(s for g, s in fits.items() if tuple(g) == tuple(group[1 : 1 + len(g)]))
        entry["fit_s_done"] = fit
        entry["fit_share"] = fit / entry["wall_s_done"] if entry["wall_s_done"] else None
    trial_wall = sum(r["wall_time_s"] for r in done.values())
    workers = int(manifest.get("workers") or 1)
    sittings = sittings_wall_s(manifest) if manifest else 0.0
    return {
        "study": study_name,
        "run_dir": str(run_dir),
        "config_profile": identity.get("profile"),
        "complete": bool(manifest.get("complete")),
        "workers": workers,
        "sittings_wall_s": sittings,
        "has_manifest": bool(manifest),
        "runner_overhead_s": (
            max(_worker_seconds(manifest) - trial_wall, 0.0) if manifest else None
        ),
        "rows": sorted(rows.values(), key=lambda r: r["group"]),
    }


def _group_of_tid(tid: str) -> tuple[str, ...]:
    """A trial's group from its id (``stage/name=value,...-<hash>``, the body cut at 80
    characters by :func:`studies.study.trial_id`: a cut body's last field is not read)."""
    stage, rest = tid.split("/", 1)
    body = rest.rsplit("-", 1)[0]
    pairs = body.split(",")
    if len(body) >= 80:
        pairs = pairs[:-1]
    fields = dict(p.split("=", 1) for p in pairs if "=" in p)
    return (stage, *(fields[f] for f in GROUP_FIELDS if f in fields))


def profile_published(study_dir: Path, study_name: str) -> dict[str, Any]:
    """The profile of a published study (``reports/paper/<study>``) whose run directory is not
    on this machine: its manifest's trial records (CPU and wall time per trial) and its fit
    table, grouped as :func:`profile_study` groups (from the trial ids). It was complete when
    published, so done is projected."""
    from studies.store import sittings_wall_s

    manifest = json.loads((study_dir / "manifest.json").read_text())
    rows: dict[tuple[str, ...], dict[str, Any]] = {}
    for tid, record in manifest["trial_records"].items():
        group = _group_of_tid(tid)
        entry = rows.setdefault(
            group,
            {
                "study": study_name,
                "group": list(group),
                "trials_done": 0,
                "trials_total": 0,
                "cpu_s_done": 0.0,
                "wall_s_done": 0.0,
                "cpu_s_projected": 0.0,
                "cells_unmeasured": 0,
                "trials_cached": 0,
                "projected_from": "published run",
            },
        )
        cpu = record.get("cpu_time_s") or 0.0
        entry["trials_done"] += 1
        entry["trials_total"] += 1
        entry["cpu_s_done"] += cpu
        entry["cpu_s_projected"] += cpu
        entry["wall_s_done"] += record["wall_time_s"]
    fits = _fit_seconds(study_dir, study_name)
    for group, entry in rows.items():
        fit = sum(s for g, s in fits.items() if tuple(g) == tuple(group[1 : 1 + len(g)]))
        entry["fit_s_done"] = fit
        entry["fit_share"] = fit / entry["wall_s_done"] if entry["wall_s_done"] else None
    workers = int(manifest.get("workers") or 1)
    sittings = sittings_wall_s(manifest)
    trial_wall = sum(r["wall_time_s"] for r in manifest["trial_records"].values())
    return {
        "study": study_name,
        "run_dir": str(study_dir),
        "config_profile": manifest.get("profile"),
        "complete": bool(manifest.get("complete")),
        "workers": workers,
        "sittings_wall_s": sittings,
        "has_manifest": True,
        "runner_overhead_s": max(_worker_seconds(manifest) - trial_wall, 0.0),
        "rows": sorted(rows.values(), key=lambda r: r["group"]),
    }


def domain_summary(studies: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The profile's rows summed per study and domain (a group's second field; ``""`` for a
    study whose keys name no domain): trials, CPU seconds done and projected, and how many of
    its groups have no measured trial at all (their projection is then a lower bound)."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for study in studies:
        for row in study["rows"]:
            domain = row["group"][1] if len(row["group"]) > 1 else ""
            entry = out.setdefault(
                (study["study"], domain),
                {
                    "study": study["study"],
                    "domain": domain,
                    "trials_done": 0,
                    "trials_total": 0,
                    "cpu_s_done": 0.0,
                    "cpu_s_projected": 0.0,
                    "groups_not_measured": 0,
                },
            )
            for name in ("trials_done", "trials_total", "cpu_s_done", "cpu_s_projected"):
                entry[name] += row[name]
            entry["groups_not_measured"] += row["projected_from"] == "nothing measured"
    return list(out.values())


def build_parser() -> argparse.ArgumentParser:
    parser = CommandParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--runs-dir",
        type=Path,
        default=REPO_ROOT / "reports/runs/paper",
        help="the reproduction's runs (default: reports/runs/paper)",
    )
    parser.add_argument(
        "--published-dir",
        type=Path,
        default=REPO_ROOT / "reports/paper",
        help="published studies, profiled from their manifests where --runs-dir lacks their run "
        "(default: reports/paper)",
    )
    parser.add_argument("--profile", default="paper", help="the profile projected (default paper)")
    parser.add_argument(
        "--workers", type=integer(minimum=1), default=2, help="workers of the projected wall time"
    )
    parser.add_argument(
        "--out",
        type=output_file(".json"),
        default=REPO_ROOT / "benchmarks/results/reproduction.json",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_command(PROG, lambda: _run(args, argv))


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.1f}"


def _run(args: argparse.Namespace, argv: list[str] | None) -> int:
    from benchmarks.machine import describe_machine, finish_machine
    from benchmarks.timing import command_line, write_json
    from studies.reproduce import REPRODUCTION_STUDIES

    if not args.runs_dir.is_dir():
        print(f"{PROG}: error: --runs-dir {args.runs_dir} is not a directory", file=sys.stderr)
        return 2
    machine = describe_machine()
    # Every run under the directory, the reproduction's studies in their order first.
    found = {
        json.loads((d / "run.json").read_text())["study"]: d
        for d in sorted(args.runs_dir.iterdir())
        if (d / "run.json").is_file()
    }
    # A study published elsewhere whose run is not here (the run directories stay on the
    # machine that ran them) is profiled from its published manifest.
    published = {
        name: args.published_dir / name
        for name in REPRODUCTION_STUDIES
        if name not in found and (args.published_dir / name / "manifest.json").is_file()
    }
    order = [n for n in REPRODUCTION_STUDIES if n in found or n in published] + sorted(
        n for n in found if n not in REPRODUCTION_STUDIES
    )
    studies = [
        profile_study(found[name], name, args.profile)
        if name in found
        else profile_published(published[name], name)
        for name in order
    ]
    if not studies:
        print(f"{PROG}: error: no study run under {args.runs_dir}", file=sys.stderr)
        return 2
    print(
        "| study | stage, domain, family/gate | trials | CPU min done | fit share "
        "| CPU min projected |"
    )
    print("|---|---|---|---|---|---|")
    total_projected = 0.0
    for study in studies:
        for row in study["rows"]:
            share = "–" if row["fit_share"] is None else f"{row['fit_share']:.0%}"
            mark = "" if row["projected_from"] == "measured cells" else " *"
            cached = f" ({row['trials_cached']} cached)" if row["trials_cached"] else ""
            print(
                f"| {study['study']} | {', '.join(row['group'])} | {row['trials_done']}/"
                f"{row['trials_total']}{cached} | {_minutes(row['cpu_s_done'])} | {share} | "
                f"{_minutes(row['cpu_s_projected'])}{mark} |"
            )
            total_projected += row["cpu_s_projected"]
    by_domain = domain_summary(studies)
    print(
        "\n| study | domain | trials | CPU h done | CPU h projected | groups not measured |\n"
        "|---|---|---|---|---|---|"
    )
    for entry in by_domain:
        print(
            f"| {entry['study']} | {entry['domain']} | {entry['trials_done']}/"
            f"{entry['trials_total']} | {entry['cpu_s_done'] / 3600:.2f} | "
            f"{entry['cpu_s_projected'] / 3600:.2f} | {entry['groups_not_measured']} |"
        )
    wall = total_projected / args.workers
    unmeasured = sum(r["projected_from"] == "nothing measured" for s in studies for r in s["rows"])
    bound = f"; a lower bound: {unmeasured} groups not measured at all" if unmeasured else ""
    for study in studies:
        for entry in study["rows"]:
            if entry.get("waits_for"):
                print(
                    f"{study['study']}: stage {entry['group'][0]} not projected: its trials are "
                    f"known only once {', '.join(entry['waits_for'])} is complete, and none ran"
                )
    print(
        f"\nprojected: {total_projected / 3600:.2f} CPU h, {wall / 3600:.2f} h of wall time on "
        f"{args.workers} workers (* : cells not yet measured borrow their group's mean{bound})"
    )
    write_json(
        args.out,
        {
            "command": command_line("benchmarks.bench_reproduction", argv),
            "machine": finish_machine(machine),
            "profile": args.profile,
            "workers": args.workers,
            "projected_cpu_s": total_projected,
            "projected_wall_s": wall,
            "groups_not_measured": unmeasured,
            "by_domain": by_domain,
            "studies": studies,
        },
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
