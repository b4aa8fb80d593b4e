"""What one learner run produced (:class:`LearnerResult`) and how to look up its evaluations."""

from __future__ import annotations

from dataclasses import dataclass, field

from checks import check_int
from envs.contexts import Context
from envs.rollouts import RolloutResult
from lfd.detector import DetectorConfig
from lfd.ledger import Ledger
from models.protocol import PredictivePolicy

__all__ = ["LearnerResult"]


@dataclass
class LearnerResult:
    """What one learner run produced."""

    gate: str
    sequence: list[str]
    ledger: Ledger
    omegas: list[float]
    """Omega after every retraining."""
    evaluations: list[tuple[int, int, RolloutResult]]
    """``(position, num_requests_so_far, evaluation)`` after every request and after every
    position, one entry per distinct ``(position, num_requests_so_far)``: a position that ends with
    a request is not evaluated twice, and a position without a request repeats the previous
    evaluation (the policy and the seeds are the same, so rolling out again would give the same
    result). Every evaluation uses the same seeded episodes."""
    policy: PredictivePolicy | None
    trained_contexts: list[str]
    thresholds: list[float] = field(default_factory=list)
    """A probing gate's threshold after every retraining (what the smoothed sigma_t is compared
    against: ``c * Omega`` for the detector; ``inf`` where a conformal gate never fires); empty
    for the other gates."""
    probe: DetectorConfig | None = None
    """A probing gate's detector settings (its ``m`` and ``t_start``; ``c = 1`` for the quantile
    and conformal gates, whose threshold is absolute); ``None`` for the other gates."""
    seed: int = 0
    """The run's seed (the controller's frozen draws derive from it)."""
    trained: tuple[Context, ...] = ()
    """The trained contexts themselves, in the order first trained (``trained_contexts`` holds
    their ids)."""

    def evaluation_after_requests(self, num_requests: int) -> RolloutResult:
        """The evaluation of the policy right after its ``num_requests``-th request."""
        # A bool would find the evaluation after one request (True == 1).
        check_int("LearnerResult", "num_requests", num_requests, minimum=0)
        for _, n, evaluation in self.evaluations:
            if n == num_requests:
                return evaluation
        raise ValueError(
            f"{self.gate}: no evaluation after {num_requests} requests (the run made "
            f"{self.ledger.num_requests}; evaluations are off when num_eval_episodes is 0)"
        )

    def evaluation_after_position(self, position: int) -> RolloutResult:
        """The evaluation of the policy at the end of ``position`` in the sequence."""
        check_int("LearnerResult", "position", position, minimum=0)
        found = [evaluation for p, _, evaluation in self.evaluations if p == position]
        if not found:
            raise ValueError(
                f"{self.gate}: no evaluation at position {position} (the sequence has "
                f"{len(self.sequence)}; evaluations are off when num_eval_episodes is 0)"
            )
        return found[-1]
