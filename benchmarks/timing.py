"""Helpers shared by the benchmarks: rotating rounds, the command line, JSON out, old revisions.

A ratio means much only when its two sides are measured side by side, as medians of repeated
measurements. Timing each variant in its own back-to-back block lets machine load that comes and
goes (this is a shared machine) fall on one variant and not the other, so the benchmarks time in
**rotating rounds** (:func:`time_rotating`): every round times each variant once, as one block of
calls (a number of calls chosen per variant so that a block takes about ``block_seconds``), the
order rotating from round to round so that no variant always runs first; ``rounds`` rounds; per
variant the median over rounds of the seconds per call. A ratio is reported both as the ratio of the
two medians and as the median of the per-round ratios (:meth:`RotatingTimes.ratio`): the two agree
when the load is steady, and the second is the steadier under load that changes between rounds.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import timeit
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from envs.atomic import atomic_write_text


@dataclass(frozen=True)
class RotatingTimes:
    """Seconds per call of each variant in every round of :func:`time_rotating`."""

    rounds: int
    block_seconds: float
    calls_per_block: dict[str, int]
    per_round: dict[str, list[float]]
    """Seconds per call (block time / calls), in round order, per variant."""

    def median(self, name: str) -> float:
        return statistics.median(self.per_round[name])

    def medians(self) -> dict[str, float]:
        return {name: self.median(name) for name in self.per_round}

    def ratio(self, numerator: str, denominator: str) -> dict[str, float]:
        """``numerator`` / ``denominator``: of the medians, and the median of per-round ratios."""
        rounds = [
            a / b
            for a, b in zip(self.per_round[numerator], self.per_round[denominator], strict=True)
        ]
        return {
            "of_medians": self.median(numerator) / self.median(denominator),
            "median_of_rounds": statistics.median(rounds),
            "min_of_rounds": min(rounds),
            "max_of_rounds": max(rounds),
        }

    def to_json(self) -> dict[str, Any]:
        return {
            "statistic": f"median over {self.rounds} rotating rounds of seconds per call",
            "rounds": self.rounds,
            "block_seconds": self.block_seconds,
            "calls_per_block": dict(self.calls_per_block),
            "seconds_per_round": {name: list(times) for name, times in self.per_round.items()},
        }


def time_block(fn: Callable[[], Any], number: int) -> float:
    """Seconds per call over one block of ``number`` calls (``timeit``: garbage collection off)."""
    return timeit.Timer(fn).timeit(number) / number


def calibrate_calls(fn: Callable[[], Any], block_seconds: float, *, warmup: int = 2) -> int:
    """Calls per block so that a block of ``fn`` takes about ``block_seconds`` (at least 1).

    Runs ``warmup`` untimed calls, then times blocks of 1, 10, 100, ... calls until one takes at
    least a fifth of ``block_seconds``, and scales from there. A call slower than
    ``block_seconds`` gives 1 after a single timed call.
    """
    for _ in range(warmup):
        fn()
    number = 1
    while True:
        seconds = time_block(fn, number) * number
        if seconds >= block_seconds / 5 or number >= 10**6:
            break
        number *= 10
    return max(1, round(block_seconds * number / max(seconds, 1e-9)))


def time_rotating(
    fns: Mapping[str, Callable[[], Any]],
    *,
    rounds: int,
    block_seconds: float = 0.03,
    warmup: int = 2,
    calls: Mapping[str, int] | None = None,
    log: Callable[[str], None] | None = None,
) -> RotatingTimes:
    """Time every function once per round, for ``rounds`` rounds, in rotating order.

    Args:
        fns: the variants, by name (each called with no arguments).
        rounds: rounds; every variant is timed once per round.
        block_seconds: target wall time of one block (the calls per block are calibrated per
            variant, after ``warmup`` untimed calls).
        warmup: untimed calls of each variant before its calibration.
        calls: calls per block for some variants, given instead of calibrated (no warm-up and
            no calibration for those: for calls so slow that one is a block, and first-call
            effects are negligible next to them).
        log: gets one line per round (``None``: silent).
    """
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 1:
        raise ValueError(f"time_rotating: rounds must be an int >= 1, got {rounds!r}")
    if not block_seconds > 0:
        raise ValueError(f"time_rotating: block_seconds must be > 0, got {block_seconds!r}")
    given = dict(calls or {})
    unknown = sorted(set(given) - set(fns))
    if unknown:
        raise ValueError(f"time_rotating: calls names unknown variants {unknown}")
    numbers = {
        name: given[name] if name in given else calibrate_calls(fn, block_seconds, warmup=warmup)
        for name, fn in fns.items()
    }
    names = list(fns)
    per_round: dict[str, list[float]] = {name: [] for name in names}
    for r in range(rounds):
        shift = r % len(names)
        for name in names[shift:] + names[:shift]:
            per_round[name].append(time_block(fns[name], numbers[name]))
        if log is not None:
            log(
                f"  round {r + 1}/{rounds}: "
                + ", ".join(f"{n} {1e3 * per_round[n][-1]:.3f} ms" for n in names)
            )
    return RotatingTimes(rounds, block_seconds, numbers, per_round)


def command_line(program: str, argv: Sequence[str] | None) -> str:
    """The command that reproduces a run: ``program`` and its arguments (``sys.argv`` if
    ``argv`` is ``None``)."""
    args = sys.argv[1:] if argv is None else list(argv)
    return " ".join([program, *args])


def write_json(path: str | Path, data: Any, *, indent: int = 2, allow_nan: bool = False) -> Path:
    """Write a benchmark's results atomically (no half-written JSON if a run is stopped)."""
    return atomic_write_text(path, json.dumps(data, indent=indent, allow_nan=allow_nan) + "\n")


def load_module_at(revision: str, path: str) -> types.ModuleType:
    """A repository file as of a git revision, as a separate module beside today's.

    Our own file from our own history (not untrusted input); the module imports today's
    dependencies.
    """
    source = subprocess.run(
        ["git", "show", f"{revision}:{path}"],
        capture_output=True,
        text=True,
        check=True,
        cwd=Path(__file__).resolve().parents[1],  # the repository
    ).stdout
    name = f"{path.removesuffix('.py').replace('/', '_')}_at_{revision.replace('~', '_')}"
    module = types.ModuleType(name)
    module.__file__ = f"{revision}:{path}"
    sys.modules[name] = module  # dataclasses look their module up while building classes
    exec(compile(source, module.__file__, "exec"), module.__dict__)
    return module
