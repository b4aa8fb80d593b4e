"""What the scaling study's paper profile would cost: whole trials of it, timed, and the grid's
total extrapolated from them.

The paper profile (every domain, k up to 10, n = 200, 2,000 and 20,000, six families, five seeds)
is too long to run here, so this runs one seed's trial of each requested (domain, family, n) at
the domain's largest k, exactly as the runner would (the paper config, no cache), and records its
wall and CPU time. The estimate of the whole grid takes each cell's time from

1. the measured trial of the same domain, family and n, else
2. the same domain and family measured at n = 2,000, times the ratio of the sliding block's
   measured times for that family at n and at 2,000 (how the family's trial grows with n; BBB's
   ratio for MC-dropout where its own was not measured: both train a fixed number of epochs of
   fixed-size minibatches), else
3. the same domain's BBB trial at that n (or at 2,000, scaled as in 2), times the sliding block's
   ratio of the family to BBB at that n (the sliding block's cells themselves by rules 1 and 2),

for every k and seed of the grid. Taking the largest k's time for every k makes the estimate an
upper bound along k (smaller windows are cheaper). The estimate adds CPU seconds: every trial
runs on one thread, so its CPU time is what its wall time would be on a quiet machine, while the
wall time here swings with the other jobs on the machine (both are recorded, and the wall-time
total beside it). Trials run one after another in this process; the runner's ``--workers W``
divides the total by about W.

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_scaling_paper \\
        --domains SlidingBlock --out benchmarks/results/scaling_paper.json
    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_scaling_paper \\
        --domains Swimmer HalfCheetah Furuta --num-windows 2000 \\
        --out benchmarks/results/scaling_paper.json

A second call adds its cells to the file's (same config), so the sample can be measured in parts;
every call rewrites the estimate from all the cells measured so far (``--no-measure``: only that).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from checks.cli import CommandParser, output_file, run_command

PROG = "python -m benchmarks.bench_scaling_paper"
REFERENCE_DOMAIN = "SlidingBlock"
REFERENCE_N = 2000
SVI_FAMILIES = ("bbb", "mc_dropout")
"""Families fitted by SVI for a fixed number of epochs of fixed-size minibatches: their trials
grow with n alike, so one whose growth on the sliding block was not measured takes BBB's
(thakur2019 is not one: it splits the data into 20 minibatches whatever n is)."""


def _cell_key(domain: str, family: str, n: int) -> str:
    return f"{domain}/{family}/{n}"


def measure(config, domain: str, family: str, n: int) -> dict:
    """One seed's trial of the paper profile at the domain's largest k: wall and CPU seconds."""
    from studies.scaling.trial import run_trial
    from studies.study import TrialContext

    window = max(config.section(domain).windows)
    key = {"domain": domain, "window": window, "num_windows": n, "family": family, "seed_index": 0}
    wall, cpu = time.perf_counter(), time.process_time()
    output = run_trial(config, key, TrialContext(seed=0, upstream={}, cache=None))
    cost = output.tables["cost"].iloc[0]
    return {
        "domain": domain,
        "family": family,
        "num_windows": n,
        "window": window,
        "model": str(cost["model"]),
        "wall_s": time.perf_counter() - wall,
        "cpu_s": time.process_time() - cpu,
        "tuning_time_s": float(cost["tuning_time_s"]),
    }


def cell_time(
    cells: dict, domain: str, family: str, n: int, *, measure: str = "cpu_s"
) -> tuple[float, str] | None:
    """A cell's trial time (``measure``: ``cpu_s`` or ``wall_s``) by the rules of the module
    docstring, and which rule gave it."""

    def get(d: str, f: str, size: int) -> float | None:
        cell = cells.get(_cell_key(d, f, size))
        return None if cell is None else cell[measure]

    def growth(f: str) -> float | None:
        at_n, at_ref = get(REFERENCE_DOMAIN, f, n), get(REFERENCE_DOMAIN, f, REFERENCE_N)
        if (at_n is None or at_ref is None) and f in SVI_FAMILIES and f != "bbb":
            return growth("bbb")
        return None if at_n is None or at_ref is None else at_n / at_ref

    measured = get(domain, family, n)
    if measured is not None:
        return measured, "measured"
    base, ratio = get(domain, family, REFERENCE_N), growth(family)
    if base is not None and ratio is not None:
        return base * ratio, f"{domain} at n = {REFERENCE_N:,} x sliding-block growth"
    bbb = get(domain, "bbb", n)
    if bbb is None:
        bbb_base, bbb_growth = get(domain, "bbb", REFERENCE_N), growth("bbb")
        bbb = None if bbb_base is None or bbb_growth is None else bbb_base * bbb_growth
    if domain == REFERENCE_DOMAIN or bbb is None:
        return None
    # The sliding block's own cells, by rules 1 and 2 (its thakur2019 at n = 20,000 is scaled).
    ref_family = cell_time(cells, REFERENCE_DOMAIN, family, n, measure=measure)
    ref_bbb = cell_time(cells, REFERENCE_DOMAIN, "bbb", n, measure=measure)
    if ref_family is not None and ref_bbb is not None and ref_bbb[0]:
        return bbb * ref_family[0] / ref_bbb[0], f"{domain} BBB x sliding-block {family}/BBB"
    return None


def estimate(config, cells: dict) -> dict:
    """The paper grid's total on one worker (CPU seconds, and wall seconds as measured here),
    per domain, with the cells no rule could fill."""
    per_domain, wall, missing = {}, 0.0, []
    for domain in config.domains:
        section = config.section(domain)
        total = 0.0
        for family in section.families:
            for n in section.num_windows:
                found = cell_time(cells, domain, family, n)
                if found is None:
                    missing.append(_cell_key(domain, family, n))
                    continue
                repeats = len(section.windows) * config.num_seeds
                total += found[0] * repeats
                wall += cell_time(cells, domain, family, n, measure="wall_s")[0] * repeats
        per_domain[domain] = total
    return {
        "per_domain_s": per_domain,
        "total_s": sum(per_domain.values()),
        "total_wall_s": wall,
        "unfilled_cells": missing,
        "num_trials": sum(
            len(config.section(d).windows)
            * len(config.section(d).num_windows)
            * len(config.section(d).families)
            * config.num_seeds
            for d in config.domains
        ),
    }


def _run(args, argv) -> int:
    from benchmarks.machine import describe_machine, finish_machine
    from studies.config import resolve_config
    from studies.registry import get_study

    study = get_study("scaling")
    config = resolve_config(study.config_class, profile=study.profiles["paper"])
    out = Path(args.out)
    record = json.loads(out.read_text()) if out.exists() else {"cells": {}}
    cells = record["cells"]
    command = " ".join(
        ["OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_scaling_paper", *argv]
    )
    record.setdefault("commands", []).append(command)
    record["machine"] = describe_machine()
    for domain in [] if args.no_measure else args.domains or config.domains:
        section = config.section(domain)
        for n in args.num_windows or section.num_windows:
            for family in args.families or section.families:
                cell = measure(config, domain, family, n)
                cells[_cell_key(domain, family, n)] = cell
                print(
                    f"{domain:12s} {family:14s} n={n:6d} k={cell['window']:2d} "
                    f"{cell['model']:10s} wall {cell['wall_s']:8.1f} s  cpu {cell['cpu_s']:8.1f} s",
                    flush=True,
                )
                record["estimate"] = estimate(config, cells)
                out.parent.mkdir(parents=True, exist_ok=True)
                out.write_text(json.dumps(record, indent=2) + "\n")
    record["machine"] = finish_machine(record["machine"])
    result = estimate(config, cells)
    record["estimate"] = result
    out.write_text(json.dumps(record, indent=2) + "\n")
    hours = result["total_s"] / 3600
    print(
        f"paper profile: {result['num_trials']} trials, about {hours:.1f} h on one worker "
        f"({hours / 2:.1f} h with --workers 2); unfilled cells: {len(result['unfilled_cells'])}"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    import sys

    argv = sys.argv[1:] if argv is None else argv
    parser = CommandParser(prog=PROG, description=__doc__.split("\n\n")[0])
    from studies.scaling.config import DOMAINS, FAMILIES

    parser.add_argument(
        "--domains", nargs="*", choices=DOMAINS, default=None, help="domains to measure"
    )
    parser.add_argument(
        "--families", nargs="*", choices=FAMILIES, default=None, help="families to measure"
    )
    parser.add_argument(
        "--num-windows", nargs="*", type=int, default=None, help="sizes n to measure"
    )
    parser.add_argument(
        "--out",
        type=output_file(".json"),
        default="benchmarks/results/scaling_paper.json",
        help="JSON of the cells measured and the estimate (added to if it exists)",
    )
    parser.add_argument(
        "--no-measure",
        action="store_true",
        help="measure nothing: rewrite the estimate from the cells already in --out",
    )
    args = parser.parse_args(argv)
    return run_command(PROG, lambda: _run(args, argv))


if __name__ == "__main__":
    raise SystemExit(main())
