"""The reproduction's step budgets (``studies.budgets``): every study's paper profile trains by
fixed steps, the same per domain in every study, and a step budget's fit costs the same at any
data size."""

from __future__ import annotations

import pytest

from studies.budgets import PAPER_BUDGETS, paper_budgets
from studies.config import resolve_config
from studies.registry import get_study
from studies.uncertainty_reward.config import DomainSettings
from studies.uncertainty_reward.trial import make_policy, svi_budget, thakur2019_budget

STUDIES = ("uncertainty_reward", "scaling", "query_efficiency")


@pytest.mark.parametrize("name", STUDIES)
def test_every_paper_profile_trains_by_the_shared_step_budgets(name):
    study = get_study(name)
    config = resolve_config(study.config_class, profile=study.profiles["paper"])
    for domain in config.domains:
        section = config.section(domain)
        sections = {
            "SlidingBlock": "sliding_block",
            "Furuta": "furuta",
            "HalfCheetah": "half_cheetah",
            "Swimmer": "swimmer",
        }
        budget = PAPER_BUDGETS[sections[domain]]
        for field, steps in budget.items():
            if hasattr(section, field):
                assert getattr(section, field) == steps, (name, domain, field)
        assert section.bnn_steps > 0 and section.thakur2019_steps > 0


def test_a_step_budget_is_the_same_steps_whatever_the_data_size():
    section = DomainSettings(bnn_steps=300, thakur2019_steps=200, thakur2019_batch_size=64)
    svi, thakur = svi_budget(section), thakur2019_budget(section)
    assert (svi.num_steps, svi.batch_size) == (300, section.bnn_batch_size)
    assert (thakur.num_steps, thakur.batch_size, thakur.num_minibatches) == (200, 64, None)
    # The original's rule where no step budget is set: epochs of 20 minibatches of N / 20 rows.
    original = thakur2019_budget(DomainSettings(thakur2019_epochs=7))
    assert (original.num_epochs, original.num_minibatches, original.num_steps) == (7, 20, None)
    _, _, fit_config = make_policy("bbb", section, 4, 1, 10_000)
    assert fit_config.num_steps == 300


def test_budgets_keep_only_the_fields_a_study_has():
    from studies.query_efficiency.config import DomainSettings as QESettings

    merged = paper_budgets(QESettings, ["half_cheetah"], half_cheetah={"bnn_steps": 5})
    assert merged["half_cheetah"]["bnn_steps"] == 5  # the study's own setting wins
    assert "ensemble_steps" not in merged["half_cheetah"]  # that study fits no ensemble
