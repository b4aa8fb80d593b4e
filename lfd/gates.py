"""When a learner requests demonstrations: the gates :func:`lfd.learner.run_learner` takes.

* :class:`DetectorGate`: the paper's mechanism. The current policy acts with its predictive mean
  and the :class:`~lfd.detector.UncertaintyDetector` watches sigma_t; when it fires, the episode
  is abandoned and a request is made. Protocol ``"paper"`` (Algorithm 1) then restarts the episode
  in the same context and keeps probing (up to ``max_requests_per_context``); protocol
  ``"thakur2019-code"`` (what the original code did) gives each context one probe and moves on.
* :class:`AlwaysGate`: the naive learner, requesting on every context.
* :class:`ScheduleGate`: requests at given positions, a position repeated to request there several
  times (the random-request baseline with the budget of an active run:
  :func:`matching_random_schedule`, :func:`random_request_positions`).
* :class:`OracleGate`: requests exactly when the current policy's mean episode reward on the
  context falls below a stated fraction of the expert's on the same seeded episodes.
* :class:`QuantileGate`: the detector's probe with ThriftyDAgger's novelty threshold, the
  ``1 - target_rate`` quantile of the policy's sigma_t on its own training windows.
* :class:`ConformalGate`: the detector's probe with a conformal threshold on the episode score
  (:mod:`lfd.conformal`), recalibrated after every fit on fresh episodes of the trained contexts,
  so that on a trained context it fires with probability at most ``alpha``.

The detector, quantile and conformal gates are the *probing* gates (:data:`ProbingGate`): they
share the probe episode, the two protocols and the cap on requests per context, and differ only
in the threshold the smoothed sigma_t is compared against after each fit.

Every gate requests on the first context of a sequence (there is no policy before it).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from checks import check_choice, check_int, check_number, check_seed
from lfd.detector import DetectorConfig
from lfd.results import LearnerResult

__all__ = [
    "AlwaysGate",
    "ConformalGate",
    "DetectorGate",
    "Gate",
    "OracleGate",
    "ProbingGate",
    "QuantileGate",
    "ScheduleGate",
    "matching_random_schedule",
    "random_request_positions",
]


@dataclass(frozen=True, kw_only=True)
class DetectorGate:
    """The paper's uncertainty gate."""

    detector: DetectorConfig
    protocol: Literal["paper", "thakur2019-code"] = "paper"
    """``"paper"``: restart the episode in the same context after a request (Algorithm 1);
    ``"thakur2019-code"``: one probe episode per context, no restart (the original code)."""
    max_requests_per_context: int = 3
    """Paper protocol only: cap on requests at one position, so a context the policy never
    becomes confident on cannot loop forever."""

    def __post_init__(self) -> None:
        if not isinstance(self.detector, DetectorConfig):
            raise TypeError(
                f"DetectorGate: detector must be a DetectorConfig, got "
                f"{type(self.detector).__name__}"
            )
        check_choice("DetectorGate", "protocol", self.protocol, ("paper", "thakur2019-code"))
        check_int(
            "DetectorGate", "max_requests_per_context", self.max_requests_per_context, minimum=1
        )
        if self.protocol == "thakur2019-code" and self.detector.omega_rule != "max":
            raise ValueError(
                "DetectorGate: protocol 'thakur2019-code' is the original code's protocol, whose "
                "Omega is the max over the trained contexts; pass DetectorConfig(omega_rule='max') "
                f"(got omega_rule={self.detector.omega_rule!r}), or build the gate with "
                "DetectorGate.thakur2019_code(c=..., m=..., t_start=...)"
            )

    @classmethod
    def thakur2019_code(cls, *, c: float = 1.5, m: int = 50, t_start: int = 1) -> DetectorGate:
        """The original code's gate: one probe per context, no restart, Omega = max.

        The defaults are :class:`~lfd.detector.DetectorConfig`'s (the original ``Detector``
        class's c = 1.5, m = 50). The original's MuJoCo runs used ``t_start = 200`` of 1000-step
        episodes and, for its proof of concept, c = 7 (HalfCheetah) or 20 (Swimmer) with m = 200.
        """
        return cls(
            detector=DetectorConfig(c=c, m=m, t_start=t_start, omega_rule="max"),
            protocol="thakur2019-code",
        )

    @property
    def name(self) -> str:
        return "active"

    @property
    def probe(self) -> DetectorConfig:
        """The smoothing and start of the probe's decisions (with ``c``, compared to Omega)."""
        return self.detector


Protocol = Literal["paper", "thakur2019-code"]


def _check_probing(owner: str, gate: QuantileGate | ConformalGate) -> None:
    check_int(owner, "m", gate.m, minimum=1)
    check_int(owner, "t_start", gate.t_start, minimum=1)
    check_choice(owner, "protocol", gate.protocol, ("paper", "thakur2019-code"))
    check_int(owner, "max_requests_per_context", gate.max_requests_per_context, minimum=1)


@dataclass(frozen=True, kw_only=True)
class QuantileGate:
    """ThriftyDAgger's novelty gate (Hoque et al., CoRL 2021): after every fit the threshold is
    the ``1 - target_rate`` quantile of the policy's sigma_t on all of its training windows
    (:func:`lfd.conformal.quantile_threshold`); a probe fires when its smoothed sigma_t exceeds it.

    ThriftyDAgger compares the per-state novelty (``m = 1``); a larger ``m`` and ``t_start`` use
    the detector's smoothing, so that against :class:`DetectorGate` only the threshold differs.
    """

    target_rate: float = 0.05
    """Fraction of training windows whose sigma_t lies above the threshold."""
    m: int = 1
    t_start: int = 1
    protocol: Protocol = "paper"
    max_requests_per_context: int = 3

    def __post_init__(self) -> None:
        rate = check_number("QuantileGate", "target_rate", self.target_rate, positive=True)
        if rate >= 1:
            raise ValueError(f"QuantileGate: target_rate must be in (0, 1), got {rate}")
        _check_probing("QuantileGate", self)

    @property
    def name(self) -> str:
        return "quantile"

    @property
    def probe(self) -> DetectorConfig:
        return DetectorConfig(c=1.0, m=self.m, t_start=self.t_start)


@dataclass(frozen=True, kw_only=True)
class ConformalGate:
    """A gate with a guaranteed false-alarm rate on the contexts trained so far.

    After every fit, ``num_calibration_episodes`` fresh episodes of every trained context (seeds
    from the run seed, ``"calibration"`` and the fit's number) are scored with the detector's
    episode score (:func:`lfd.conformal.episode_scores`: the largest smoothed sigma_t from
    ``t_start`` on), pooled, and the threshold becomes their conformal quantile
    (:func:`lfd.conformal.conformal_threshold`). A probe fires when its smoothed sigma_t exceeds
    the threshold, so a fresh episode of a trained context, drawn as the calibration's were (each
    trained context equally likely), fires with probability at most ``alpha``. With fewer than
    ``ceil(1 / alpha) - 1`` pooled episodes no finite threshold has that guarantee and the gate
    never fires.
    """

    alpha: float = 0.1
    """The false-alarm rate on trained contexts that the threshold guarantees (replaces ``c``)."""
    num_calibration_episodes: int = 10
    """Fresh calibration episodes per trained context after every fit."""
    m: int = 50
    t_start: int = 1
    protocol: Protocol = "paper"
    max_requests_per_context: int = 3

    def __post_init__(self) -> None:
        alpha = check_number("ConformalGate", "alpha", self.alpha, positive=True)
        if alpha >= 1:
            raise ValueError(f"ConformalGate: alpha must be in (0, 1), got {alpha}")
        check_int(
            "ConformalGate", "num_calibration_episodes", self.num_calibration_episodes, minimum=1
        )
        _check_probing("ConformalGate", self)

    @property
    def name(self) -> str:
        return "conformal"

    @property
    def probe(self) -> DetectorConfig:
        return DetectorConfig(c=1.0, m=self.m, t_start=self.t_start)


@dataclass(frozen=True, kw_only=True)
class AlwaysGate:
    """The naive learner: request demonstrations on every context of the sequence."""

    @property
    def name(self) -> str:
        return "naive"


@dataclass(frozen=True, kw_only=True)
class ScheduleGate:
    """Request at the given sequence positions only.

    ``positions`` must include 0 (the first context is always trained, by every learner; the
    first request there is that one). A position listed ``k`` times gets ``k`` requests in a row,
    as the paper protocol may make several at one position, so a random-request baseline can match
    an active run's budget (:func:`matching_random_schedule`): ``positions=(0, 0, 2)`` requests
    twice at position 0 and once at 2. The positions are kept sorted.
    """

    positions: tuple[int, ...]
    label: str = "random_requests"

    def __post_init__(self) -> None:
        positions = self.positions
        if isinstance(positions, str | bytes) or not isinstance(positions, Iterable):
            raise TypeError(
                f"ScheduleGate: positions must be a tuple of sequence positions, got {positions!r}"
            )
        positions = tuple(positions)
        for p in positions:
            check_int("ScheduleGate", "positions", p, minimum=0)
        if 0 not in positions:
            raise ValueError(
                "ScheduleGate: positions must include 0: the first context is always trained, so "
                f"a schedule without 0 would make one request more than it lists; got {positions}"
            )
        if not isinstance(self.label, str):
            raise TypeError(f"ScheduleGate: label must be a string, got {self.label!r}")
        object.__setattr__(self, "positions", tuple(sorted(int(p) for p in positions)))

    @property
    def name(self) -> str:
        return self.label


@dataclass(frozen=True, kw_only=True)
class OracleGate:
    """Request when the policy's mean reward on the context is below ``fraction`` of the expert's.

    "Below a fraction" is measured so that it works for negative (cost) rewards too: the policy is
    good enough iff ``r_policy >= r_expert - (1 - fraction) * |r_expert|``, on the same seeded
    episodes.
    """

    fraction: float = 0.9
    num_episodes: int = 3

    def __post_init__(self) -> None:
        check_number("OracleGate", "fraction", self.fraction, positive=True, maximum=1)
        check_int("OracleGate", "num_episodes", self.num_episodes, minimum=1)

    @property
    def name(self) -> str:
        return "oracle"


ProbingGate = DetectorGate | QuantileGate | ConformalGate
"""The gates that probe each context with the detector and request when it fires."""

Gate = DetectorGate | QuantileGate | ConformalGate | AlwaysGate | ScheduleGate | OracleGate


def random_request_positions(
    num_requests: int, num_positions: int, *, seed: int
) -> tuple[int, ...]:
    """Sorted positions of a random-request baseline with a given budget (a :class:`ScheduleGate`).

    The first position is always requested (as every learner must); up to ``num_positions - 1``
    others are drawn uniformly without replacement from the rest. A budget beyond one request per
    position (``num_requests > num_positions``, as a paper-protocol run that requested several
    times at one position may have) requests every position once and draws the remaining
    ``num_requests - num_positions`` uniformly with replacement from all positions, 0 included.
    """
    check_int("random_request_positions", "num_requests", num_requests, minimum=1)
    check_int("random_request_positions", "num_positions", num_positions, minimum=1)
    check_seed(seed, "random_request_positions")
    rng = np.random.default_rng(seed)
    distinct = min(num_requests, num_positions)
    # Drawn first and alone, so a budget within one request per position gets the same positions
    # from a seed however the budgets beyond it draw their repeats.
    rest = rng.choice(np.arange(1, num_positions), size=distinct - 1, replace=False)
    extra = rng.integers(0, num_positions, size=num_requests - distinct)
    return tuple(sorted([0, *(int(p) for p in rest), *(int(p) for p in extra)]))


def matching_random_schedule(result: LearnerResult, *, seed: int) -> ScheduleGate:
    """The random-request baseline with the budget of ``result``'s run.

    A :class:`ScheduleGate` making as many requests as the run did (its first one at position 0,
    the rest at random positions of the same sequence, see :func:`random_request_positions`), to
    be run on the same sequence.
    """
    if not isinstance(result, LearnerResult):
        raise TypeError(
            f"matching_random_schedule: result must be a LearnerResult, got {type(result).__name__}"
        )
    positions = random_request_positions(
        result.ledger.num_requests, len(result.sequence), seed=seed
    )
    return ScheduleGate(positions=positions)
