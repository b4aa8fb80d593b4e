"""The registered studies, by name; a study's module is imported only when it is used.

``python -m studies list`` and every ``--help`` read this table without importing a study (real
studies import torch, which takes seconds).
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["STUDIES", "get_study", "list_studies"]

STUDIES: dict[str, tuple[str, str]] = {
    "toy": (
        "studies.toy",
        "runner self-test: Monte Carlo ball volumes and a budget-matched Halton baseline",
    ),
    "uncertainty_reward": (
        "studies.uncertainty_reward",
        "does uncertainty predict reward? sigma_d against r_d, failure detection, calibration",
    ),
    "query_efficiency": (
        "studies.query_efficiency",
        "how many demonstrations the gate saves against every baseline; a conformal gate",
    ),
    "scaling": (
        "studies.scaling",
        "GP against BNN as k and n grow, measured fairly: accuracy, fit time, memory, latency",
    ),
}
"""``{name: (module, one-line description)}``; the module defines ``STUDY``."""


def list_studies() -> list[str]:
    """Names of the registered studies, sorted."""
    return sorted(STUDIES)


def get_study(name: str) -> Any:
    """Import and return the :class:`~studies.study.Study` registered as ``name``.

    Raises:
        KeyError: ``name`` is not registered (the message lists the studies).
    """
    try:
        module_name, _ = STUDIES[name]
    except KeyError:
        raise KeyError(f"unknown study {name!r}; studies: {', '.join(list_studies())}") from None
    study = importlib.import_module(module_name).STUDY
    if getattr(study, "name", None) != name:
        raise TypeError(f"{module_name}.STUDY must be the Study named {name!r}")
    return study
