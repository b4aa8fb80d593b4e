"""Fixtures shared by the model tests."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

from models.policy import Policy
from tests.models.policy_factories import POLICY_FACTORIES

#: The dims of the policies :func:`fitted_policy` fits (``make_training_data``'s problem).
INPUT_DIM, ACTION_DIM = 3, 2


@pytest.fixture(scope="session")
def fitted_policy() -> Callable[..., Policy]:
    """``fitted_policy(name, dtype=torch.float64)``: the family's factory policy, `3 -> 2`,
    fitted with seed 0 on ``make_training_data``, once per (family, dtype) and worker.

    The policies are shared, so a test that changes one (its modes, its weights) restores it.
    """
    cache: dict[tuple[str, torch.dtype], Policy] = {}

    def get(name: str, dtype: torch.dtype = torch.float64) -> Policy:
        key = (name, dtype)
        if key not in cache:
            cache[key] = POLICY_FACTORIES[name].fitted(
                input_dim=INPUT_DIM, action_dim=ACTION_DIM, dtype=dtype, seed=0
            )
        return cache[key]

    return get
