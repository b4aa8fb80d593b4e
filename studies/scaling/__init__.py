"""GP against BNN as the input grows, measured fairly: accuracy and cost against the window size
``k`` (the input dimension) and the demonstration size ``n``, per policy family.

The paper (Thakur et al., ICRA 2019, Fig. 2) claims that the GP falls behind the BNN as the
temporal window, and so the input dimension, grows. The original comparison evaluated its GP on
test inputs shifted by one step against its training windows and gave the two models different
budgets. This study redoes it:

* Trials: domain x k x n x family x seed. Each trial draws ``n`` training windows from expert
  demonstrations of the domain's nominal context (the same windows for every family of a seed),
  fits each of the family's tuning candidates (as many for every family: kernels for the GPs,
  learning rates for the networks), keeps the best on validation episodes, then scores it on
  held-out expert episodes and at the states it visits itself in every evaluation context, and
  times its fit and its controller step. The exact GP is exact up to ``exact_gp_max_points``
  windows and the sparse GP above (the ``model`` column says which ran).
* Tables per trial: ``accuracy`` (per evaluation context), ``cost``, ``tuning``.
* Aggregates (:mod:`studies.scaling.analysis`): ``slopes`` (log-log growth of fit time and step
  latency with n and with the input dimension, per family) and ``gp_vs_bnn`` (the Fig. 2 claim:
  the GP's log error minus the BNN's per k, and its change as k grows), with intervals that
  resample seeds.

Run: ``python -m studies run scaling --profile default --workers 2``. The schemas are in
``reports/README.md``.
"""

from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from studies.scaling.analysis import gp_vs_bnn_table, slopes_table
from studies.scaling.config import DOMAIN_SECTIONS, PROFILES, ScalingConfig
from studies.scaling.schemas import NAME, SCHEMAS
from studies.scaling.trial import run_trial, trial_keys
from studies.study import Stage, Study

__all__ = ["NAME", "STUDY", "ScalingConfig", "aggregate"]


def aggregate(config: ScalingConfig, tables: Mapping[str, pd.DataFrame]) -> dict[str, pd.DataFrame]:
    """The slopes and gp_vs_bnn tables from the stored cost and accuracy tables."""
    common = {
        "num_resamples": config.bootstrap_resamples,
        "confidence_level": config.confidence_level,
        "seed": config.seed,
    }
    return {
        "slopes": slopes_table(tables["cost"], **common),
        "gp_vs_bnn": gp_vs_bnn_table(
            tables["accuracy"],
            gp_family=config.claim_gp_family,
            bnn_family=config.claim_bnn_family,
            **common,
        ),
    }


STUDY = Study(
    name=NAME,
    config_class=ScalingConfig,
    profiles=PROFILES,
    stages=(Stage("trial", trial_keys, run_trial),),
    schemas=SCHEMAS,
    axes=(
        "num_seeds",
        "domains",
        *(
            f"{section}.{field}"
            for section in DOMAIN_SECTIONS.values()
            for field in ("families", "windows", "num_windows")
        ),
    ),
    aggregate=aggregate,
)
