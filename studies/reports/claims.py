"""The paper's claims beside what a reproduction measured: the ``README.md`` of ``reports/paper``.

A study's report module (:mod:`studies.reports.sections`) may define
``claims(run: RunResult) -> Sequence[Claim]``: each claim of the paper that its study tests, in
the paper's words, what the paper (or the original code's released plots) reported, and what the
run measured, with its interval, worded from the run's tables so that a run that contradicts the
paper says so. :func:`claims_markdown` renders them, with each run's provenance, from the
Markdown template ``studies/templates/paper_readme.md``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from jinja2 import Environment, FileSystemLoader, StrictUndefined

from studies.reports.model import format_value
from studies.reports.render import TEMPLATES_DIR, describe_commit, describe_machine, format_time
from studies.store import RunResult, sittings_wall_s

__all__ = ["VERDICTS", "Claim", "claims_markdown", "study_claims"]

VERDICTS = ("holds", "partly holds", "does not hold", "not measured")
"""How a claim came out: ``holds`` (the interval supports it), ``partly holds`` (on some domains
or families, not others), ``does not hold`` (the interval contradicts it or does not support
it), ``not measured`` (the run lacks what the claim needs)."""


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims and what a run measured of it.

    Attributes:
        claim: the claim, in a sentence.
        paper: what the paper (or the original code's plots) reported.
        measured: what the run measured, with intervals (Markdown, one paragraph).
        verdict: one of :data:`VERDICTS`.
        why: where unsure disagrees, the reason if known (empty otherwise).
    """

    claim: str
    paper: str
    measured: str
    verdict: str
    why: str = ""

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"claim verdict must be one of {VERDICTS}, got {self.verdict!r}")


def study_claims(run: RunResult) -> list[Claim]:
    """The claims ``run``'s study tests (none where its report module has no ``claims``)."""
    from studies.reports.sections import SECTION_MODULES

    name = SECTION_MODULES.get(run.manifest["study"])
    if name is None:
        return []
    import importlib

    module = importlib.import_module(name)
    hook = getattr(module, "claims", None)
    if hook is None:
        return []
    claims = list(hook(run))
    for claim in claims:
        if not isinstance(claim, Claim):
            raise TypeError(f"{name}.claims must return Claim objects, got {type(claim).__name__}")
    return claims


def _environment() -> Environment:
    # Markdown, not HTML: nothing to escape, and the measured text carries its own emphasis.
    environment = Environment(
        loader=FileSystemLoader(TEMPLATES_DIR),
        autoescape=False,
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    environment.filters["value"] = format_value
    environment.filters["when"] = format_time
    return environment


def _trial_seconds(run: RunResult, field: str) -> float:
    records = run.manifest.get("trial_records", {}).values()
    return float(sum(r.get(field) or 0.0 for r in records))


def claims_markdown(
    runs: Sequence[RunResult], *, base: Path | str, pending: Sequence[tuple[str, str]] = ()
) -> str:
    """The reproduction's README: every run's claims, provenance and time; links relative to
    ``base`` (the directory the README is written to). ``pending``: ``(study, where its run
    stands)`` for each study of the reproduction not finished yet, listed as not measured."""
    rows = []
    for run in runs:
        manifest = run.manifest
        rows.append(
            {
                "study": manifest["study"],
                "profile": manifest.get("profile"),
                "report": Path(
                    os.path.relpath(run.path / "report" / "index.html", base)
                ).as_posix(),
                "commit": describe_commit(manifest.get("git")),
                "machine": describe_machine(manifest.get("machine")),
                "finished": manifest.get("finished"),
                "trials": manifest.get("trials", {}),
                "sittings": len(manifest.get("sittings", [])),
                "wall_h": sittings_wall_s(run.manifest) / 3600.0,
                "cpu_h": _trial_seconds(run, "cpu_time_s") / 3600.0,
                "claims": study_claims(run),
            }
        )
    return (
        _environment()
        .get_template("paper_readme.md")
        .render(runs=rows, pending=[{"study": name, "status": status} for name, status in pending])
    )
