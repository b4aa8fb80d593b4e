"""Seeds of a learner run: every demonstration, fit, probe and evaluation seed derives from one."""

from __future__ import annotations

import zlib

import numpy as np

from checks import check_int

__all__ = ["derive_seed"]


def derive_seed(*parts: int | str) -> int:
    """A 31-bit seed derived deterministically from integers and strings (stable across runs)."""
    words = []
    for p in parts:
        if isinstance(p, str):
            words.append(zlib.crc32(p.encode()))
            continue
        # No int() on anything else: it would silently turn 1.5 or True into seed 1.
        words.append(check_int("derive_seed", "parts", p, minimum=0))
    return int(np.random.SeedSequence(words).generate_state(1)[0] & 0x7FFFFFFF)
