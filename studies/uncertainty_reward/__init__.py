"""Does a policy's uncertainty predict its reward? sigma_d against r_d, failure detection, and
calibration, on every domain and policy family.

The paper (Thakur et al., ICRA 2019, Fig. 3b) shows on the physical Furuta pendulum that the
summed predictive uncertainty ``sigma_d = sum_t sigma_t`` of an episode rises as its summed
reward ``r_d`` falls, so that uncertainty can stand in for the reward a learner cannot see; it
never computes the relation as a number. This study measures it:

* Trials: domain x policy family x training setting (demonstrations of one context, or of a set
  of contexts) x seed. Each trial fits the family on expert demonstrations (windows of k = 2
  states), then acts with its predictive mean in seeded episodes of every evaluation context (the
  listed contexts and, on the low-dimensional domains, a dense continuum of contexts between and
  beyond them); the context's expert runs the same start states.
* Tables per trial: ``episodes`` (r_d, the expert's r_d, the optimum, success, sigma_d in several
  forms, the detector's decision at c * Omega), ``fits``, ``calibration`` and
  ``calibration_states`` (the posterior predictive against the expert's action at visited
  states), and an ``.npz`` artifact of posterior-predictive draws.
* Aggregates over all trials (:mod:`studies.uncertainty_reward.analysis`): ``correlation``
  (Pearson and Spearman of sigma_d against r_d, against the regret to the expert on the same start
  and its ratio, and the partial correlation given the expert's r_d: a raw correlation can be
  strong only because some contexts are hard for anyone), ``detection`` (ROC-AUC and PR-AUC of
  sigma_d for failed episodes, beside a distance-from-training and an expert-difficulty baseline,
  and the detector's own rates) and ``signals`` (epistemic or total std, summed or smoothed).

Run: ``python -m studies run uncertainty_reward --profile default --workers 2``. The schemas are
in ``reports/README.md``.
"""

from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from studies.study import Stage, Study
from studies.uncertainty_reward.analysis import (
    DetectionSettings,
    correlation_table,
    detection_table,
    signals_table,
)
from studies.uncertainty_reward.config import (
    DOMAIN_SECTIONS,
    PROFILES,
    UncertaintyRewardConfig,
)
from studies.uncertainty_reward.schemas import NAME, SCHEMAS
from studies.uncertainty_reward.trial import run_trial, trial_keys

__all__ = ["NAME", "STUDY", "UncertaintyRewardConfig", "aggregate", "detection_settings"]


def detection_settings(config: UncertaintyRewardConfig) -> dict[str, DetectionSettings]:
    """Each domain's failure rule and detector, from its config section."""
    out = {}
    for domain in DOMAIN_SECTIONS:
        section = config.section(domain)
        out[domain] = DetectionSettings(
            failure_rule=section.failure,
            failure_fraction=section.failure_fraction,
            c=section.detector_c,
            m=section.detector_m,
            t_start=section.detector_t_start,
            omega_rule=section.detector_omega_rule,
        )
    return out


def aggregate(
    config: UncertaintyRewardConfig, tables: Mapping[str, pd.DataFrame]
) -> dict[str, pd.DataFrame]:
    """The correlation, detection and signals tables from the stored episodes."""
    episodes = tables["episodes"]
    common = {
        "num_resamples": config.bootstrap_resamples,
        "confidence_level": config.confidence_level,
        "seed": config.seed,
    }
    return {
        "correlation": correlation_table(episodes, **common),
        "detection": detection_table(episodes, settings=detection_settings(config), **common),
        "signals": signals_table(episodes, **common),
    }


STUDY = Study(
    name=NAME,
    config_class=UncertaintyRewardConfig,
    profiles=PROFILES,
    stages=(Stage("trial", trial_keys, run_trial),),
    schemas=SCHEMAS,
    axes=(
        "num_seeds",
        "domains",
        "settings",
        *(f"{section}.families" for section in DOMAIN_SECTIONS.values()),
    ),
    aggregate=aggregate,
)
