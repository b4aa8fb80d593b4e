"""Offline replay of the detector over a dense settings grid from a run's recorded probes.

A detector run records every probe's sigma_t trace and the trained contexts' mean sigma_t behind
its Omega (:class:`lfd.ledger.VisitRecord`). Replaying another ``(c, m, t_start, Omega rule)``
on those traces (:func:`lfd.ledger.replay_visits`) says where that setting would have fired.

Where it is exact. Up to and including the first probe whose replayed decision differs from the
recorded one (the *divergence*), the replayed learner would have met the same probes with the
same policy and the same trained contexts (demonstrations and fit seeds depend on the requests
made, not on the setting; Omega is recombined with the replayed rule from the same per-context
means), so its decisions there, and its requests up to there, are exactly what a live run would
make. A probe that stopped when the recorded detector fired but on which the replayed setting
had not fired by then is *censored*: what the rest of that episode would have shown is unknown,
so the divergence there has no known decision.

Where it is an approximation. After the divergence the live learner's policy differs from the
recorded one, so the recorded traces are no longer the ones it would see. The replay continues
on them anyway (each later first visit of a position whose replayed decision fires counts one
request; restarts are not re-simulated): a number to compare settings by, marked as such.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pandas as pd

from lfd.detector import DetectorConfig
from lfd.ledger import replay_visits

__all__ = ["replay_run", "replay_table"]


def replay_run(
    visits: list[Any], setting: DetectorConfig, *, max_requests_per_context: int
) -> dict[str, Any]:
    """One grid point replayed on a run's visits (see the module docstring)."""
    decisions = replay_visits(visits, setting)
    num_probes = exact = 0
    diverged = censored = False
    divergence_position = -1
    requests: list[int] = []
    counts: dict[str, int] = {}
    for visit, (fired, step) in zip(visits, decisions, strict=True):
        if not visit.trace.size:  # the unconditional first training: the same for every setting
            if visit.requested and not diverged:
                requests.append(visit.position)
                counts[visit.context_id] = counts.get(visit.context_id, 0) + 1
            continue
        num_probes += 1
        if diverged:
            if (
                fired
                and visit.attempt == 0
                and counts.get(visit.context_id, 0) < (max_requests_per_context)
            ):
                requests.append(visit.position)
                counts[visit.context_id] = counts.get(visit.context_id, 0) + 1
            continue
        if fired == visit.fired:
            exact += 1
            if visit.requested:
                requests.append(visit.position)
                counts[visit.context_id] = counts.get(visit.context_id, 0) + 1
            continue
        diverged = True
        divergence_position = visit.position
        if visit.fired and not fired and step < 0:
            censored = True  # the recorded probe stopped before the replayed setting decided
            continue
        exact += 1  # the divergent decision itself is exact
        if fired and counts.get(visit.context_id, 0) < max_requests_per_context:
            requests.append(visit.position)
            counts[visit.context_id] = counts.get(visit.context_id, 0) + 1
    return {
        "num_probes": num_probes,
        "num_probes_exact": exact,
        "exact": not diverged,
        "censored": censored,
        "divergence_position": divergence_position,
        "replay_num_requests": len(requests),
        "replay_requested_positions": ";".join(str(p) for p in requests),
    }


def replay_table(
    result: Any, config: Any, *, horizon: int, protocol: str, max_requests_per_context: int
) -> pd.DataFrame:
    """Every grid point of ``config``'s replay axes on one detector run (``is_replay`` rows)."""
    own = result.probe
    rows = []
    grid = itertools.product(
        config.replay_c, config.replay_m, config.replay_t_start, config.replay_omega_rules
    )
    for c, m, t_start, rule in grid:
        if m > horizon or t_start > horizon:
            continue
        if protocol == "thakur2019-code" and rule != "max":
            continue  # that protocol's Omega is the max by definition
        setting = DetectorConfig(c=c, m=m, t_start=t_start, omega_rule=rule)
        rows.append(
            {
                "replay_c": float(c),
                "replay_m": int(m),
                "replay_t_start": int(t_start),
                "replay_omega_rule": rule,
                "is_replay": True,
                "is_own_setting": setting == own,
                **replay_run(
                    result.ledger.visits,
                    setting,
                    max_requests_per_context=(
                        max_requests_per_context if protocol == "paper" else 1
                    ),
                ),
            }
        )
    frame = pd.DataFrame(rows)
    frame["replay_m"] = frame["replay_m"].astype(np.int64)
    return frame
