"""``models.seeding.seed_everything``: the one place that seeds every global RNG."""

from __future__ import annotations

import random

import numpy as np
import pyro
import pytest
import torch

from models.seeding import seed_everything


def _draws() -> tuple[float, ...]:
    normal = pyro.distributions.Normal(0.0, 1.0)
    legacy = np.random.rand()  # noqa: NPY002 (the legacy global RNG is what it seeds)
    return random.random(), legacy, torch.rand(1).item(), pyro.sample("x", normal).item()


def test_seed_everything_makes_every_global_rng_repeat():
    seed_everything(5)
    first = _draws()
    seed_everything(5)
    assert _draws() == first
    seed_everything(6)
    assert all(a != b for a, b in zip(_draws(), first, strict=True))


@pytest.mark.parametrize(
    ("seed", "error", "message"),
    [
        (True, TypeError, r"seed_everything: seed .*True"),
        (-2, ValueError, r"seed_everything: seed .*-2"),
        (1.0, TypeError, r"seed_everything: seed .*1.0 \(float\)"),
    ],
)
def test_seed_everything_refuses_what_is_not_a_non_negative_integer(seed, error, message):
    with pytest.raises(error, match=message):
        seed_everything(seed)
