"""The structural protocols every policy satisfies.

A policy is anything with ``predict`` and ``controller`` (structural typing: no base class needed).
Inputs are raw temporal windows; normalisation happens inside the policy and every returned
quantity is in action units.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from torch import Tensor

from models.predictive import PredictiveDistribution

__all__ = ["Controller", "PredictivePolicy"]


@runtime_checkable
class Controller(Protocol):
    """A fixed set of posterior draws evaluated fast, for the control loop.

    Built once by :meth:`PredictivePolicy.controller` (weight draws, dropout masks or ensemble
    members are drawn then and frozen), then called every control step on one observation or on a
    batch of parallel episodes as one batched computation.
    """

    num_samples: int

    def __call__(self, inputs: Tensor) -> PredictiveDistribution:
        """Predict for `B x D` raw inputs with the frozen draws; returns a `B x A` distribution."""
        ...


@runtime_checkable
class PredictivePolicy(Protocol):
    """What every policy family (BBB, MC-dropout, GP, deep ensemble, ...) provides."""

    input_dim: int
    action_dim: int

    def predict(
        self, inputs: Tensor, *, num_samples: int, seed: int | None = None
    ) -> PredictiveDistribution:
        """Posterior predictive for `N x D` raw inputs.

        Args:
            inputs: `N x D` raw (unnormalised) inputs.
            num_samples: number of posterior draws `S` (>= 1); families with a closed-form
                predictive still return `S` samples.
            seed: if given, a non-negative integer (``models.validation.check_seed``: a float,
                bool or string is a ``TypeError``, a negative one a ``ValueError``); the draws are
                a deterministic function of it and the global RNG state is left untouched.

        Returns:
            `N x A` predictive distribution in action units, with `S x N x A` samples.
        """
        ...

    def controller(self, *, num_samples: int, seed: int) -> Controller:
        """Freeze `num_samples` posterior draws into a fast :class:`Controller`.

        ``seed`` is required and checked like ``predict``'s (``None`` is refused: the frozen
        draws must be reproducible).
        """
        ...
