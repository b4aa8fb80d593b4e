"""The reproduction's training budgets: one fixed number of optimiser steps per family and domain,
shared by the ``paper`` profiles of the three studies.

The original code trained for epochs (10,001 of 20 minibatches for active learning), so its
steps, and with ``num_minibatches`` its rows per step, grow with the data: a HalfCheetah fit on
5,000 windows took about 97 minutes here, and a query-efficiency run refits ever more data after
every request. The paper profiles train every SGD family for a fixed number of steps on
fixed-size minibatches instead, the same at any data size, so a fit's cost is the same on one
context as on ten. The exact GP keeps its L-BFGS iterations on the whole data (up to
``exact_gp_max_points`` windows; the sparse GP's budget above).

How the numbers were chosen (``python -m benchmarks.bench_convergence``; results and commands in
``benchmarks/results/convergence.json``, the reading in ``benchmarks/README.md``, "Training
budgets"): each family was fitted on one and on ten contexts of expert demonstrations at 1,000
to 16,000 steps and scored on held-out expert windows; a budget is the one past which doubling
it changed the held-out error little against its cost. Every run's fits keep their loss curves
and late improvement (the reports' "Training budgets" sections), so a reader can check each fit
reached a plateau.

Each entry is merged into a study's paper profile section, keeping only the fields that study's
section has (the query-efficiency study fits only BBB and thakur2019).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import fields
from typing import Any

__all__ = ["PAPER_BUDGETS", "paper_budgets"]

_MUJOCO = {
    "bnn_steps": 8000,
    "thakur2019_steps": 8000,
    "thakur2019_batch_size": 256,
    "ensemble_steps": 8000,
    "sparse_gp_steps": 500,
}

PAPER_BUDGETS: dict[str, dict[str, int]] = {
    "sliding_block": {
        "bnn_steps": 4000,
        "thakur2019_steps": 6000,
        "thakur2019_batch_size": 128,
        "ensemble_steps": 4000,
        "sparse_gp_steps": 1000,
        "exact_gp_steps": 100,
    },
    "furuta": {
        "bnn_steps": 4000,
        "thakur2019_steps": 4000,
        "thakur2019_batch_size": 256,
        "ensemble_steps": 4000,
        "sparse_gp_steps": 1000,
        "exact_gp_steps": 100,
    },
    "half_cheetah": dict(_MUJOCO),
    "swimmer": dict(_MUJOCO),
}
"""Per config section: the step budgets of the paper profiles."""


def paper_budgets(section_class: type, sections: Iterable[str], **extra: Mapping[str, Any]) -> dict:
    """``{section: budget overrides}`` for a study's paper profile: :data:`PAPER_BUDGETS` cut to
    the fields ``section_class`` has, merged with ``extra[section]`` (which wins)."""
    names = {f.name for f in fields(section_class)}
    out = {}
    for section in sections:
        budget = {k: v for k, v in PAPER_BUDGETS[section].items() if k in names}
        out[section] = {**budget, **dict(extra.get(section, {}))}
    return out
