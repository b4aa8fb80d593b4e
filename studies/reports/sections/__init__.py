"""Each study's part of its report, registered by study name.

A study's report module (``SECTION_MODULES[name]``) defines

* ``sections(run: RunResult) -> Sequence[Section]``: what was asked and how (from the manifest's
  config), headline statistics with intervals, tables and figures; it must cope with a run that
  is incomplete or has failed trials (tables missing or short), saying so in a note, since the
  runner reports after every sitting;
* ``headline(run: RunResult) -> Sequence[Statistic]``: the few numbers the index page lists for
  the run (cheap: no figures).

The modules live here rather than in the study modules so that trials, which import the study in
every worker, never import matplotlib. A study without a module gets the generic report: the
manifest and every table.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from types import ModuleType

from studies.reports.model import Section, Statistic
from studies.store import RunResult

__all__ = ["SECTION_MODULES", "study_headline", "study_sections"]

SECTION_MODULES: dict[str, str] = {
    "query_efficiency": "studies.reports.sections.query_efficiency",
    "toy": "studies.reports.sections.toy",
    "scaling": "studies.reports.sections.scaling",
    "uncertainty_reward": "studies.reports.sections.uncertainty_reward",
}
"""``{study name: module}`` of every study that has its own report sections."""


def _module(study: str) -> ModuleType | None:
    name = SECTION_MODULES.get(study)
    return None if name is None else importlib.import_module(name)


def study_sections(run: RunResult) -> list[Section]:
    """The study's own sections of ``run``'s report (none for a study without a module)."""
    module = _module(run.manifest["study"])
    if module is None:
        return []
    sections = list(module.sections(run))
    _check_items(sections, Section, f"{module.__name__}.sections")
    return sections


def study_headline(run: RunResult) -> list[Statistic]:
    """The study's headline numbers for the index page (none for a study without a module)."""
    module = _module(run.manifest["study"])
    if module is None:
        return []
    statistics = list(module.headline(run))
    _check_items(statistics, Statistic, f"{module.__name__}.headline")
    return statistics


def _check_items(values: Sequence[object], kind: type, where: str) -> None:
    for value in values:
        if not isinstance(value, kind):
            raise TypeError(
                f"{where} must return {kind.__name__} objects, got {type(value).__name__}"
            )
