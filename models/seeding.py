"""The one place that seeds every global random number generator."""

from __future__ import annotations

import random

import numpy as np
import pyro
import torch

from checks import check_seed

__all__ = ["seed_everything"]


def seed_everything(seed: int) -> None:
    """Seed Python's ``random``, NumPy's legacy global RNG, torch and Pyro with ``seed``.

    Code in this project takes explicit seeds or generators wherever it can; this covers the
    libraries (Pyro, torch initialisers) that draw from global state.

    Raises:
        TypeError: ``seed`` is not an integer; ValueError: it is negative (see ``check_seed``).
    """
    seed = check_seed(seed, "seed_everything")
    random.seed(seed)
    # Legacy global RNG on purpose: third-party code (SB3, sklearn defaults) draws from it.
    np.random.seed(seed % 2**32)  # noqa: NPY002
    torch.manual_seed(seed)
    pyro.set_rng_seed(seed)
