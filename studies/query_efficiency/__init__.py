"""How many demonstrations does the uncertainty gate save, and what does it cost? The paper's
Figs. 4 and 5 as a grid of seeded learner runs against every baseline, and a gate with a
guaranteed false-alarm rate.

* Stage ``learner``: domain x protocol x gate x setting x ordering x seed. The gates are the
  paper's detector (c * Omega), a conformal gate (alpha: a threshold on the detector's episode
  score with false-alarm rate at most alpha on trained contexts, :mod:`lfd.conformal`),
  ThriftyDAgger's quantile gate, naive (every context), the oracle (reward below the expert's
  bar) and random actions. Orderings: the proof-of-concept sequence and random orderings, each
  seed its own. Protocols: the paper's (restart after a request, BBB) and the original code's
  (one probe, Omega = max, its ``thakur2019`` ensemble).
* Stage ``random_requests`` (reads ``learner``): random requests with an active run's budget,
  several schedules per run on three-position sequences, one on longer orderings.
* Tables per trial: ``runs``, ``rewards`` (after every request), ``requests`` (the ledger with
  "needed" and the reward gained), ``visits``, ``traces`` (probes of the proof-of-concept runs)
  and, for detector runs, ``replay`` (a dense detector grid replayed offline on the recorded
  probes: exact up to the first divergence, approximate after; :mod:`.replay`).
* Aggregates (:mod:`.analysis`): ``paired`` (every gate against naive, paired by seed and
  ordering, t interval and exact sign-flip p), ``detection`` (precision and recall against
  "needed", the false-alarm rate on fresh trained-context episodes, detection time) and
  ``proof_of_concept`` (first and third requested, and beating naive after two requests,
  counted over seeds).

Run: ``python -m studies run query_efficiency --profile default --workers 2``. The schemas are
in ``reports/README.md``.
"""

from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from studies.query_efficiency.analysis import (
    detection_table,
    paired_table,
    proof_of_concept_table,
)
from studies.query_efficiency.config import DOMAIN_SECTIONS, PROFILES, QueryEfficiencyConfig
from studies.query_efficiency.schemas import NAME, SCHEMAS
from studies.query_efficiency.trial import (
    learner_keys,
    random_request_keys,
    run_learner_trial,
    run_random_requests_trial,
)
from studies.study import Stage, Study

__all__ = ["NAME", "STUDY", "QueryEfficiencyConfig", "aggregate"]


def aggregate(
    config: QueryEfficiencyConfig, tables: Mapping[str, pd.DataFrame]
) -> dict[str, pd.DataFrame]:
    """The paired, detection and proof-of-concept tables from the stored runs and visits."""
    level = config.confidence_level
    runs = tables["runs"]
    return {
        "paired": paired_table(runs, level=level),
        "detection": detection_table(runs, tables["visits"], level=level),
        "proof_of_concept": proof_of_concept_table(runs, level=level),
    }


STUDY = Study(
    name=NAME,
    config_class=QueryEfficiencyConfig,
    profiles=PROFILES,
    stages=(
        Stage("learner", learner_keys, run_learner_trial),
        Stage(
            "random_requests", random_request_keys, run_random_requests_trial, reads=("learner",)
        ),
    ),
    schemas=SCHEMAS,
    axes=(
        "num_seeds",
        "domains",
        "protocols",
        "gates",
        *(
            f"{s}.{f}"
            for s in DOMAIN_SECTIONS.values()
            for f in ("num_orderings", "alphas", "quantile_rates")
        ),
    ),
    aggregate=aggregate,
)
