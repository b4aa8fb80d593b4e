"""The one predictive-distribution contract shared by every policy family.

A policy's prediction for ``N`` input rows and ``A`` action dimensions is a
:class:`PredictiveDistribution`. Everything downstream (the detector, the metrics, the studies)
reads only this object, so a new policy family needs nothing but a ``predict`` that returns one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch
from torch import Tensor

__all__ = ["PredictiveDistribution"]


@dataclass(frozen=True)
class PredictiveDistribution:
    """Predictive distribution of actions for a batch of inputs.

    All quantities are in action units (de-normalised by the policy).

    Attributes:
        mean: `N x A` predictive mean; the action a controller applies.
        std: `N x A` total predictive standard deviation (epistemic and aleatoric).
        samples: optional `S x N x A` draws from the predictive, sample dimension first, observation
            noise included.
        epistemic_std: optional `N x A` standard deviation of the noiseless output across posterior
            draws (dropout masks, ensemble members, or the GP's latent function).
    """

    mean: Tensor
    std: Tensor
    samples: Tensor | None = None
    epistemic_std: Tensor | None = None

    def __post_init__(self) -> None:
        mean, std = self.mean, self.std
        for name in ("mean", "std", "samples", "epistemic_std"):
            value = getattr(self, name)
            if not isinstance(value, Tensor) and (value is not None or name in ("mean", "std")):
                raise TypeError(
                    f"PredictiveDistribution: {name} must be a torch tensor, got "
                    f"{type(value).__name__}"
                )
        if not mean.is_floating_point():
            raise ValueError(
                f"PredictiveDistribution: mean must be a floating-point tensor, got {mean.dtype}"
            )
        if mean.dim() != 2:
            raise ValueError(
                f"PredictiveDistribution: mean must be N x A, got shape {tuple(mean.shape)}"
            )
        if std.shape != mean.shape:
            raise ValueError(
                "PredictiveDistribution: std must have the shape of mean "
                f"{tuple(mean.shape)}, got {tuple(std.shape)}"
            )
        if self.samples is not None and (
            self.samples.dim() != 3 or self.samples.shape[1:] != mean.shape
        ):
            raise ValueError(
                "PredictiveDistribution: samples must be S x N x A with N x A = "
                f"{tuple(mean.shape)}, got {tuple(self.samples.shape)}"
            )
        if self.epistemic_std is not None and self.epistemic_std.shape != mean.shape:
            raise ValueError(
                "PredictiveDistribution: epistemic_std must have the shape of mean "
                f"{tuple(mean.shape)}, got {tuple(self.epistemic_std.shape)}"
            )
        for name in ("std", "samples", "epistemic_std"):
            value = getattr(self, name)
            if value is None:
                continue
            if value.dtype != mean.dtype:
                raise ValueError(
                    f"PredictiveDistribution: {name} dtype {value.dtype} differs from mean "
                    f"dtype {mean.dtype}"
                )
            if value.device != mean.device:
                raise ValueError(
                    f"PredictiveDistribution: {name} is on {value.device}, mean on {mean.device}"
                )
        _check_std("std", std)
        if self.epistemic_std is not None:
            _check_std("epistemic_std", self.epistemic_std)

    @classmethod
    def _from_checked(
        cls, mean: Tensor, std: Tensor, epistemic_std: Tensor | None = None
    ) -> PredictiveDistribution:
        """Build without :meth:`__post_init__`'s checks, for producers that establish them.

        Only for the frozen controllers' control-loop path, whose outputs have the shape, dtype
        and device of ``mean`` by construction and whose stds are square roots (or hypots of a
        square root and a noise std), so >= 0 unless NaN, and which have checked the total std
        to be finite; the full checks cost about as much as the rest of the controller's
        overhead. Everything else constructs normally.
        """
        given = {"mean": mean, "std": std, "epistemic_std": epistemic_std}
        pd = object.__new__(cls)
        for name, default in _FIELD_DEFAULTS:
            object.__setattr__(pd, name, given.get(name, default))
        return pd

    @property
    def num_rows(self) -> int:
        """`N`, the number of input rows."""
        return self.mean.shape[0]

    @property
    def action_dim(self) -> int:
        """`A`, the number of action dimensions."""
        return self.mean.shape[1]

    @property
    def variance(self) -> Tensor:
        """`N x A` total predictive variance."""
        return self.std.square()

    def uncertainty(self) -> Tensor:
        """The paper's scalar uncertainty sigma_t per row: the mean over action dims of ``std``.

        Returns:
            `N` tensor.
        """
        return self.std.mean(dim=-1)

    def epistemic_uncertainty(self) -> Tensor:
        """Mean over action dims of ``epistemic_std`` (`N`); raises if the policy gave none."""
        if self.epistemic_std is None:
            raise ValueError("this predictive distribution carries no epistemic_std")
        return self.epistemic_std.mean(dim=-1)

    def log_prob(self, actions: Tensor) -> Tensor:
        """Log density of ``actions`` under the Gaussian with this mean and total std.

        The action dimensions are treated as independent (the diagonal Gaussian every policy here
        reports), so the result is the sum of the per-dimension log densities.

        Args:
            actions: `N x A` actions, or `A` for a single row broadcast over N (any other
                shape is a ``ValueError``).

        Returns:
            `N` tensor of log densities.
        """
        try:
            actions = torch.as_tensor(actions, dtype=self.mean.dtype, device=self.mean.device)
        except (TypeError, ValueError, RuntimeError) as err:
            raise ValueError(
                f"log_prob: actions must be numeric, got {type(actions).__name__}"
            ) from err
        if actions.shape != self.mean.shape and actions.shape != (self.action_dim,):
            raise ValueError(
                f"log_prob: actions must be N x A = {tuple(self.mean.shape)} or A = "
                f"({self.action_dim},), got {tuple(actions.shape)}"
            )
        var = self.variance
        return (
            -0.5 * ((actions - self.mean).square() / var + var.log() + math.log(2 * math.pi))
        ).sum(-1)

    def to(self, dtype: torch.dtype | None = None, device: torch.device | None = None):
        """Return a copy with every tensor moved to ``dtype`` / ``device``."""

        def move(t: Tensor | None) -> Tensor | None:
            return None if t is None else t.to(dtype=dtype, device=device)

        return PredictiveDistribution(
            mean=move(self.mean),
            std=move(self.std),
            samples=move(self.samples),
            epistemic_std=move(self.epistemic_std),
        )


#: ``(name, default)`` of every field, for :meth:`PredictiveDistribution._from_checked`.
_FIELD_DEFAULTS = tuple((field.name, field.default) for field in fields(PredictiveDistribution))


def _check_std(name: str, value: Tensor) -> None:
    """A standard deviation must be finite and >= 0 (NaN fails both comparisons)."""
    if value.numel() == 0:
        return
    # One reduction and two Python floats: this runs on every control step (a few us).
    low, high = torch.aminmax(value)
    low, high = low.item(), high.item()
    if low >= 0 and high < math.inf:
        return
    finite = torch.isfinite(value.detach())
    if not finite.all():
        rows = (~finite).any(-1).nonzero().flatten()[:5].tolist()
        raise ValueError(
            f"PredictiveDistribution: {name} contains NaN or inf (first bad rows: {rows})"
        )
    rows = (value.detach() < 0).any(-1).nonzero().flatten()[:5].tolist()
    raise ValueError(
        f"PredictiveDistribution: {name} must be >= 0, got {low:.6g} (first bad rows: {rows})"
    )
