"""What the reproduction's trials cost on this machine, against what they cost on the machines
that ran them: a rerun of a sample of the published trials, per sitting.

The reproduction's sittings ran on the machines of their developer sessions, and machines that
report the same CPU model and core count differ in speed: a trial's recorded CPU time says what
it cost where it ran, not what it costs here. A sitting records its commit and ran on one
machine, so the trials of the published studies under ``--published-dir`` are grouped by the
commit their records name (studies that ran side by side in one sitting share it). From each
commit, ``--per-sitting`` trials are drawn with replacement, each with probability in proportion
to its recorded CPU time, and rerun with their recorded seeds and keys, ``--workers`` at once
(both cores busy, as in the sittings), without the content cache. A trial's ``speed`` is its
recorded CPU time over its CPU time now, above 1 where its sitting's machine was slower.

Drawn in proportion to CPU time, the mean of ``1 / speed`` over a commit's draws estimates the
ratio of its trials' CPU time here to their recorded CPU time, without bias (the trials that
weigh most in the total are the ones most often drawn): a commit's trials cost here their
recorded total times that mean. A commit with no draw takes the mean over every draw (and is
named). The interval is a percentile bootstrap that resamples each commit's draws on their own
(``scipy.stats.bootstrap``, one sample per commit). Only a first stage's trials (keys from the
config alone) can be rerun, and none that its study's fit table marks as cached (it cost a read
where it ran and would cost a fit here), nor one recorded below ``--min-trial-s`` (timer noise)
or above ``--max-trial-s`` (the rerun's own budget); the share of CPU time that could be drawn
is reported. The runner's own time (storing, tables, reports) is not in these totals:
``bench_reproduction`` measures it.

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_machine_speed

Prints Markdown tables and writes JSON with its command (default
``benchmarks/results/machine_speed.json``).
"""

from __future__ import annotations

import argparse
import json
import random
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

from benchmarks.bench_reproduction import _cached_trials
from checks.cli import CommandParser, integer, number, output_file, run_command

PROG = "python -m benchmarks.bench_machine_speed"
REPO_ROOT = Path(__file__).resolve().parents[1]


class NotPublished(ValueError):
    """A directory under ``--published-dir`` is not a published study (one line)."""


def _published(published_dir: Path) -> dict[str, Path]:
    """The published studies under ``published_dir`` (``<study>/manifest.json``), by name."""
    found = {}
    for d in sorted(published_dir.iterdir()):
        if d.name.startswith(".") or not (d / "manifest.json").is_file():
            continue
        try:
            manifest = json.loads((d / "manifest.json").read_text())
            name, records = manifest["study"], manifest["trial_records"]
            if not isinstance(name, str) or not isinstance(records, dict):
                raise TypeError("study or trial_records of the wrong type")
        except (OSError, ValueError, KeyError, TypeError) as err:
            reason = f"{type(err).__name__}: {err}"
            raise NotPublished(f"{d} is not a published study: {reason}") from None
        found[name] = d
    return found


def first_stage_tasks(study_dir: Path) -> dict[str, Any]:
    """The published study's first-stage trials as the runner's tasks, by trial id: the manifest's
    config expanded into the stage's keys (the ids are matched, not parsed), each with the seed
    its trial record names."""
    from studies.config import resolve_config
    from studies.engines import TrialTask
    from studies.registry import get_study
    from studies.study import trial_id

    manifest = json.loads((study_dir / "manifest.json").read_text())
    study = get_study(manifest["study"])
    stage = study.stages[0]
    config = resolve_config(study.config_class, profile=manifest["config"])
    records = manifest["trial_records"]
    tasks = {}
    for key in stage.keys(config, {}):
        tid = trial_id(stage.name, key)
        if tid in records:
            tasks[tid] = TrialTask(
                study=study.name,
                config=manifest["config"],
                stage=stage.name,
                key=dict(key),
                seed=int(records[tid]["seed"]),
                tid=tid,
            )
    return tasks


def trial_rows(published_dir: Path) -> list[dict[str, Any]]:
    """Every published trial: study, id, commit, recorded CPU seconds, and its task where it can
    be rerun (first stage, not cached), else ``None``."""
    rows = []
    for name, study_dir in _published(published_dir).items():
        records = json.loads((study_dir / "manifest.json").read_text())["trial_records"]
        tasks = first_stage_tasks(study_dir)
        cached = _cached_trials(study_dir, name)
        for tid in sorted(records):
            task = tasks.get(tid)
            rows.append(
                {
                    "study": name,
                    "tid": tid,
                    "commit": records[tid]["git_commit"],
                    "cpu_s": float(records[tid].get("cpu_time_s") or 0.0),
                    "task": None if task is None or cached(task.key) else task,
                }
            )
    return rows


def drawable(row: dict[str, Any], min_s: float, max_s: float) -> bool:
    """Whether :func:`draw` may draw ``row``: it can be rerun, within the recorded CPU bounds."""
    return row["task"] is not None and min_s <= row["cpu_s"] <= max_s


def draw(
    rows: list[dict[str, Any]], *, per_sitting: int, min_s: float, max_s: float
) -> dict[str, list[dict[str, Any]]]:
    """Per commit, ``per_sitting`` rows drawn with replacement among those that can be rerun and
    were recorded within ``[min_s, max_s]`` CPU seconds, in proportion to their CPU time; the
    generator is seeded by the commit, so the same published runs give the same draws."""
    eligible: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        if drawable(row, min_s, max_s):
            eligible[row["commit"]].append(row)
    return {
        commit: random.Random(commit).choices(
            candidates, weights=[r["cpu_s"] for r in candidates], k=per_sitting
        )
        for commit, candidates in sorted(eligible.items())
    }


def rerun(tasks: list[Any], workers: int, warm_up: list[Any] = ()) -> dict[str, Any]:
    """Run ``tasks`` on the runner's engine, ``workers`` at once; payloads by trial id.

    A worker's first trial runs slower than the same trial later in its life (imports, first
    allocations, MuJoCo models compiled per process; measured in benchmarks/README.md, "The
    machines"), so each worker first runs one ``warm_up`` task unmeasured (pass ``workers`` of
    them, the cheapest)."""
    from studies.engines import make_engine

    engine = make_engine(workers=workers)
    payloads = {}
    try:
        warming = {engine.submit(task): task for task in warm_up}
        while warming:
            for future in engine.wait(warming):
                engine.result(future, warming.pop(future))
        queue, in_flight = list(tasks), {}
        while queue or in_flight:
            while queue and len(in_flight) < workers:
                task = queue.pop(0)
                in_flight[engine.submit(task)] = task
            for future in engine.wait(in_flight):
                task = in_flight.pop(future)
                payloads[task.tid] = engine.result(future, task)
    finally:
        engine.close()
    return payloads


def recorded_cpu(rows: list[dict[str, Any]]) -> dict[tuple[str, str], float]:
    """The rows' recorded CPU seconds summed per (study, commit): what :func:`here_totals`
    scales, gathered once rather than once per bootstrap resample."""
    totals: dict[tuple[str, str], float] = defaultdict(float)
    for row in rows:
        totals[(row["study"], row["commit"])] += row["cpu_s"]
    return dict(totals)


def here_totals(
    recorded: dict[tuple[str, str], float],
    inverse_speeds: dict[str, list[float]],
    studies: list[str],
) -> list[float]:
    """CPU seconds here per study (in ``studies``' order), then their sum: each commit's
    recorded CPU seconds (:func:`recorded_cpu`) times the mean of its draws' ``1 / speed`` (the
    mean over every draw where a commit has none)."""
    pooled = [v for values in inverse_speeds.values() for v in values]
    fallback = sum(pooled) / len(pooled)
    factor = {c: sum(v) / len(v) for c, v in inverse_speeds.items() if v}
    totals = dict.fromkeys(studies, 0.0)
    for (study, commit), cpu in recorded.items():
        totals[study] += cpu * factor.get(commit, fallback)
    out = [totals[name] for name in studies]
    return [*out, sum(out)]


def interval(
    rows: list[dict[str, Any]],
    inverse_speeds: dict[str, list[float]],
    studies: list[str],
    *,
    confidence_level: float,
    resamples: int,
) -> tuple[list[float], list[float]]:
    """A percentile bootstrap of :func:`here_totals` that resamples each commit's draws on their
    own (a commit with one draw is held fixed: it has no spread to resample)."""
    import numpy as np
    from scipy.stats import bootstrap

    recorded = recorded_cpu(rows)
    varied = sorted(c for c, v in inverse_speeds.items() if len(v) >= 2)
    fixed = {c: v for c, v in inverse_speeds.items() if c not in varied}
    if not varied:
        point = here_totals(recorded, inverse_speeds, studies)
        return point, point

    def statistic(*samples: Any, axis: int = -1) -> Any:
        samples = [np.asarray(s) for s in samples]
        batch = samples[0].shape[:-1]
        out = np.empty((len(studies) + 1, *batch))
        for index in np.ndindex(*batch):
            speeds = {c: list(s[index]) for c, s in zip(varied, samples, strict=True)}
            out[(slice(None), *index)] = here_totals(recorded, {**fixed, **speeds}, studies)
        return out

    result = bootstrap(
        tuple(np.asarray(inverse_speeds[c]) for c in varied),
        statistic,
        n_resamples=resamples,
        confidence_level=confidence_level,
        method="percentile",
        random_state=0,
    )
    return list(result.confidence_interval.low), list(result.confidence_interval.high)


def build_parser() -> argparse.ArgumentParser:
    parser = CommandParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--published-dir",
        type=Path,
        default=REPO_ROOT / "reports/paper",
        help="the published studies (default: reports/paper)",
    )
    parser.add_argument(
        "--per-sitting", type=integer(minimum=1), default=4, help="draws per commit (default 4)"
    )
    parser.add_argument(
        "--min-trial-s",
        type=number(positive=True),
        default=5.0,
        help="draw no trial that cost less CPU time where it ran (timer noise; default 5)",
    )
    parser.add_argument(
        "--max-trial-s",
        type=number(positive=True),
        default=1200.0,
        help="draw no trial that cost more CPU time where it ran (default 1200)",
    )
    parser.add_argument(
        "--workers", type=integer(minimum=1), default=2, help="trials at once (default 2)"
    )
    parser.add_argument(
        "--resamples", type=integer(minimum=100), default=2000, help="bootstrap resamples"
    )
    parser.add_argument(
        "--out",
        type=output_file(".json"),
        default=REPO_ROOT / "benchmarks/results/machine_speed.json",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_command(PROG, lambda: _run(args, argv))


def _fail(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


def _run(args: argparse.Namespace, argv: list[str] | None) -> int:
    from benchmarks.machine import describe_machine, finish_machine
    from benchmarks.timing import command_line, write_json

    if args.min_trial_s > args.max_trial_s:
        return _fail("--min-trial-s is above --max-trial-s")
    if not args.published_dir.is_dir():
        return _fail(f"--published-dir {args.published_dir} is not a directory")
    try:
        studies = list(_published(args.published_dir))
        if studies:
            rows = trial_rows(args.published_dir)
    except NotPublished as err:
        return _fail(str(err).splitlines()[0])
    except (KeyError, ValueError, TypeError) as err:  # a config or key the studies cannot take
        reason = (str(err).splitlines() or [""])[0]
        return _fail(f"cannot read the published studies: {type(err).__name__}: {reason}")
    if not studies:
        return _fail(f"no published study under {args.published_dir}")
    machine = describe_machine()
    draws = draw(rows, per_sitting=args.per_sitting, min_s=args.min_trial_s, max_s=args.max_trial_s)
    if not draws:
        return _fail("no trial can be rerun (see --min-trial-s, --max-trial-s)")
    unique = {r["tid"]: r for drawn in draws.values() for r in drawn}
    cheapest = sorted(unique.values(), key=lambda r: r["cpu_s"])[: args.workers]
    payloads = rerun(
        [r["task"] for r in unique.values()], args.workers, warm_up=[r["task"] for r in cheapest]
    )

    reruns, failed = {}, []
    for tid, row in unique.items():
        payload = payloads[tid]
        ok = payload.ok and payload.cpu_time_s > 0
        reruns[tid] = {
            "study": row["study"],
            "commit": row["commit"],
            "tid": tid,
            "recorded_cpu_s": row["cpu_s"],
            "now_cpu_s": payload.cpu_time_s,
            "speed": row["cpu_s"] / payload.cpu_time_s if ok else None,
            "error": payload.error or (None if ok else "no CPU time measured"),
        }
        if not ok:
            failed.append(reruns[tid])
            print(f"rerun of {tid} failed: {reruns[tid]['error']}", file=sys.stderr)
    inverse = {
        commit: [1.0 / reruns[r["tid"]]["speed"] for r in drawn if reruns[r["tid"]]["speed"]]
        for commit, drawn in draws.items()
    }
    inverse = {c: v for c, v in inverse.items() if v}
    if not inverse:
        return _fail("no rerun measured a CPU time (each failure is on a line above)")
    point = here_totals(recorded_cpu(rows), inverse, studies)
    low, high = interval(rows, inverse, studies, confidence_level=0.95, resamples=args.resamples)
    recorded = defaultdict(float)
    in_reach = defaultdict(float)
    for row in rows:
        recorded[row["study"]] += row["cpu_s"]
        if drawable(row, args.min_trial_s, args.max_trial_s):
            in_reach[row["study"]] += row["cpu_s"]
    commits = sorted({r["commit"] for r in rows})
    sittings = []
    for commit in commits:
        values = inverse.get(commit, [])
        sittings.append(
            {
                "commit": commit,
                "studies": sorted({r["study"] for r in rows if r["commit"] == commit}),
                "trials": sum(r["commit"] == commit for r in rows),
                "cpu_h_recorded": sum(r["cpu_s"] for r in rows if r["commit"] == commit) / 3600,
                "draws": len(values),
                "drawn": [r["tid"] for r in draws.get(commit, []) if reruns[r["tid"]]["speed"]],
                "cost_here_per_recorded": sum(values) / len(values) if values else None,
            }
        )
    per_study = [
        {
            "study": name,
            "trials": sum(r["study"] == name for r in rows),
            "cpu_h_recorded": recorded[name] / 3600,
            "drawable_share": in_reach[name] / recorded[name] if recorded[name] else None,
            "cpu_h_here": point[i] / 3600,
            "cpu_h_here_low": low[i] / 3600,
            "cpu_h_here_high": high[i] / 3600,
        }
        for i, name in enumerate(studies)
    ]
    result = {
        "command": command_line(PROG, argv),
        "machine": finish_machine(machine),
        "published_dir": str(args.published_dir),
        "workers": args.workers,
        "confidence_level": 0.95,
        "commits_without_draws": [c for c in commits if c not in inverse],
        "sittings": sittings,
        "studies": per_study,
        "cpu_h_recorded": sum(recorded.values()) / 3600,
        "cpu_h_here": point[-1] / 3600,
        "cpu_h_here_low": low[-1] / 3600,
        "cpu_h_here_high": high[-1] / 3600,
        "reruns": list(reruns.values()),
    }
    write_json(args.out, result)
    print("| commit | studies | trials | CPU h recorded | draws | cost here / recorded |")
    print("|---|---|---|---|---|---|")
    for s in sittings:
        ratio = "none: the mean of all" if s["draws"] == 0 else f"{s['cost_here_per_recorded']:.2f}"
        print(
            f"| `{s['commit'][:7]}` | {', '.join(s['studies'])} | {s['trials']} | "
            f"{s['cpu_h_recorded']:.2f} | {s['draws']} | {ratio} |"
        )
    print()
    print("| study | trials | CPU h recorded | share drawable | CPU h here [95% CI] |")
    print("|---|---|---|---|---|")
    for s in [
        *per_study,
        {
            "study": "all",
            "trials": len(rows),
            **{
                k: result[k]
                for k in ("cpu_h_recorded", "cpu_h_here", "cpu_h_here_low", "cpu_h_here_high")
            },
            "drawable_share": sum(in_reach.values()) / sum(recorded.values()),
        },
    ]:
        print(
            f"| {s['study']} | {s['trials']} | {s['cpu_h_recorded']:.2f} | "
            f"{s['drawable_share']:.2f} | {s['cpu_h_here']:.2f} "
            f"[{s['cpu_h_here_low']:.2f}, {s['cpu_h_here_high']:.2f}] |"
        )
    print(f"\nwrote {args.out}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
