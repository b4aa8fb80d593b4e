"""The demonstration-request ledger: why each request was made and what it added.

Two plain tables, kept as lists of frozen records and exported as columns (lfd does not import
pandas; the studies turn the columns into DataFrames and write them out):

* :class:`RequestRecord`, one per demonstration request: the context, the step and the smoothed
  uncertainty that triggered it, Omega, c, m, what was added, the dataset size after, fit time and
  seed.
* :class:`VisitRecord`, one per probe episode of a context: whether the detector fired, where, and
  with which uncertainty, so any gating rule can be replayed offline (:func:`replay_visits`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from lfd.detector import DetectorConfig, compute_omega, replay_detector

__all__ = ["Ledger", "RequestRecord", "VisitRecord", "records_to_columns", "replay_visits"]


@dataclass(frozen=True, kw_only=True)
class RequestRecord:
    """One demonstration request."""

    request_index: int
    """0-based index of the request in the run."""
    position: int
    """Position of the context in the context sequence."""
    context_id: str
    context_label: str | None
    reason: str
    """``"first"`` (the first context is always trained), ``"detector"``, ``"naive"``,
    ``"random"`` or ``"oracle"``."""
    step: int
    """0-based step of the probe episode at which it fired (-1 when no probe triggered it)."""
    smoothed_uncertainty: float
    """Smoothed sigma at the firing step (NaN when no probe triggered it)."""
    omega: float
    c: float
    m: int
    num_episodes_added: int
    num_windows_added: int
    dataset_size_after: int
    """Number of training windows after adding the demonstrations."""
    fit_time_s: float
    fit_seed: int
    demo_seed: int
    retrain: str
    """How this fit started: ``"scratch"`` (a fresh policy: always the first fit, and every fit
    with ``retrain="scratch"``) or ``"warm"`` (continued from the current policy)."""
    omega_after: float
    """Omega recomputed after this retraining."""
    threshold: float = float("nan")
    """The probing gate's threshold in force when the request was made (``c * Omega`` for the
    detector; NaN for the other gates and the first request)."""
    threshold_after: float = float("nan")
    """The probing gate's threshold after this retraining (NaN for the other gates)."""


@dataclass(frozen=True, kw_only=True)
class VisitRecord:
    """One visit of a sequence position: how the gate decided whether to request.

    Every gate writes one record per position (the paper protocol one per attempt, a schedule one
    per request). Fields that a gate does not use hold -1 / NaN: a probe's fields are filled by
    the detector gate, the rewards by the detector gate (the probe) and the oracle (policy and
    expert means).
    """

    visit_index: int
    position: int
    attempt: int
    """0 for the first visit of this position; >0 for restarts after a request (paper
    protocol) and for the further requests of a schedule that lists the position again."""
    context_id: str
    context_label: str | None
    gate: str
    """``"active"``, ``"naive"``, ``"random_requests"``, ``"oracle"`` or ``"first"`` (the
    unconditional first training)."""
    requested: bool
    """Whether a request followed this visit."""
    omega: float
    """Omega in force during the visit."""
    omega_inputs: np.ndarray = field(repr=False, compare=False)
    """The trained contexts' mean sigma_t that ``omega`` combines (empty before the first
    training), kept so that a replay can recombine them with another Omega rule."""
    fired: bool
    """Whether the detector fired on the probe (False without a probe)."""
    fire_step: int
    """0-based step at which the detector fired, -1 if it did not."""
    smoothed_at_fire: float
    num_steps: int
    """Steps the probe executed (it stops when the detector fires; 0 without a probe)."""
    episode_reward: float
    """The probe's reward over its executed steps, or the oracle's mean policy reward."""
    reference_reward: float
    """The oracle's mean expert reward on the same seeded episodes (NaN otherwise)."""
    episode_seed: int
    trace: np.ndarray = field(repr=False, compare=False)
    """Per-step sigma_t of the probe (empty without a probe), kept for offline replay."""
    threshold: float = float("nan")
    """What the probe's smoothed sigma_t was compared against (``c * Omega`` for the detector,
    the quantile or conformal threshold for those gates; NaN without a probe)."""
    num_requests_before: int = 0
    """Requests made before this visit: the policy in force is the one after that many."""


def records_to_columns(records: Sequence[object]) -> dict[str, np.ndarray]:
    """Columns of a list of records (one row per record; array fields are left out)."""
    if not records:
        return {}
    names = [
        f.name
        for f in fields(records[0])  # type: ignore[arg-type]
        if not isinstance(getattr(records[0], f.name), np.ndarray)
    ]
    rows = [asdict(r) for r in records]  # type: ignore[call-overload]
    return {name: np.array([row[name] for row in rows]) for name in names}


@dataclass
class Ledger:
    """The requests and visits of one learner run."""

    requests: list[RequestRecord] = field(default_factory=list)
    visits: list[VisitRecord] = field(default_factory=list)

    @property
    def num_requests(self) -> int:
        return len(self.requests)

    def requested_positions(self) -> list[int]:
        """Sequence positions of the requests, in order."""
        return [r.position for r in self.requests]

    def request_columns(self) -> dict[str, np.ndarray]:
        return records_to_columns(self.requests)

    def visit_columns(self) -> dict[str, np.ndarray]:
        return records_to_columns(self.visits)


def replay_visits(visits: Sequence[VisitRecord], config: DetectorConfig) -> list[tuple[bool, int]]:
    """Replay a detector setting on the recorded probes of a run, without simulating again.

    Each probe is replayed with the Omega in force during it, recombined from the same trained
    contexts' mean uncertainties with ``config.omega_rule``, so with the run's own settings this
    reproduces its decisions exactly. With other settings (``c``, ``m``, ``t_start`` or the Omega
    rule) it answers "where would this rule have fired on these traces"; the later course of the
    run (which depends on the requests) is of course not re-simulated.

    Returns:
        One ``(fired, fire_step)`` per visit; ``(False, -1)`` for visits without a probe (the
        naive learner's, the unconditional first training).
    """
    decisions = [(False, -1)] * len(visits)
    probed = [i for i, v in enumerate(visits) if v.trace.shape[0] > 0]
    if not probed:
        return decisions
    lengths = np.array([visits[i].trace.shape[0] for i in probed])
    traces = np.zeros((len(probed), int(lengths.max())))
    for row, i in enumerate(probed):
        traces[row, : lengths[row]] = visits[i].trace
    omega = np.array([compute_omega(visits[i].omega_inputs, config.omega_rule) for i in probed])
    result = replay_detector(traces, config, omega=omega, lengths=lengths)
    for row, i in enumerate(probed):
        step = int(result.fire_step[row])
        decisions[i] = (step >= 0, step)
    return decisions
