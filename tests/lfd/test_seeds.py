"""Seeds derived from a run seed and names (lfd.seeds)."""

from __future__ import annotations

import numpy as np
import pytest

from lfd.seeds import derive_seed


def test_derive_seed_is_stable_and_distinguishes_parts():
    assert derive_seed(0, "demos", "x", 1) == derive_seed(0, "demos", "x", 1)
    assert derive_seed(0, "demos", "x", 1) != derive_seed(0, "demos", "x", 2)
    assert 0 <= derive_seed(123, "a") < 2**31


def test_derive_seed_refuses_parts_it_would_truncate():
    """A float or bool part is a TypeError (``int()`` would make 1.5 and True seed 1), a negative
    one a ValueError; NumPy integers are integers."""
    with pytest.raises(TypeError, match="derive_seed"):
        derive_seed(1.5, "fit")
    with pytest.raises(TypeError, match="derive_seed"):
        derive_seed(True, "fit")
    with pytest.raises(ValueError, match="derive_seed"):
        derive_seed(-1, "fit")
    with pytest.raises(TypeError, match="derive_seed: parts must be an integer"):
        derive_seed(0, "fit", 2.0)
    assert derive_seed(np.int64(3), "fit") == derive_seed(3, "fit")
