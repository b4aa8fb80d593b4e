"""The one predictive-distribution contract shared by every policy family.

A policy's prediction for ``N`` input rows and ``A`` action dimensions is a
:class:`PredictiveDistribution`. Everything downstream (the detector, the metrics, the studies)
reads only this object, so a new policy family needs nothing but a ``predict`` that returns one.
"""

from __future__ import annotations

import math
from dataclasses import InitVar, dataclass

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

    Construction checks the fields: one that is not a tensor is a ``TypeError``; wrong shapes,
    dtypes or devices are a ``ValueError`` naming the field, and so (with ``check_values``, the
    default) is a ``std`` or ``epistemic_std`` that is negative, NaN or inf.

    Args:
        check_values: check that ``std`` and ``epistemic_std`` are finite and >= 0 (one
            ``aminmax`` per tensor). A producer that establishes this itself may pass
            ``False``: the MLP controllers do, on every control step, with one sum of the total
            std (their stds are square roots, or hypots of one with the noise std, so a finite
            total std makes both finite and >= 0). The structural checks always run.
    """

    mean: Tensor
    std: Tensor
    samples: Tensor | None = None
    epistemic_std: Tensor | None = None
    check_values: InitVar[bool] = True

    def __post_init__(self, check_values: bool) -> None:
        # Every prediction of the control loop is built here, so the common case is kept to
        # attribute comparisons (and one reduction per std); messages are worked out on failure.
        mean, std, samples, epistemic = self.mean, self.std, self.samples, self.epistemic_std
        if not (
            isinstance(mean, Tensor)
            and isinstance(std, Tensor)
            and (samples is None or isinstance(samples, Tensor))
            and (epistemic is None or isinstance(epistemic, Tensor))
        ):
            self._raise_type_error()
        shape, dtype, device = mean.shape, mean.dtype, mean.device
        if len(shape) != 2 or not mean.is_floating_point():
            self._raise_mean_error()
        for name, value in (("std", std), ("epistemic_std", epistemic)):
            if value is not None and value.shape != shape:
                raise ValueError(
                    f"PredictiveDistribution: {name} must have the shape of mean "
                    f"{tuple(shape)}, got {tuple(value.shape)}"
                )
        if samples is not None and (samples.dim() != 3 or samples.shape[1:] != shape):
            raise ValueError(
                "PredictiveDistribution: samples must be S x N x A with N x A = "
                f"{tuple(shape)}, got {tuple(samples.shape)}"
            )
        for name, value in (("std", std), ("samples", samples), ("epistemic_std", epistemic)):
            if value is not None and (value.dtype != dtype or value.device != device):
                self._raise_dtype_or_device_error(name, value)
        if check_values:
            _check_stds(std, epistemic)

    def _raise_type_error(self) -> None:
        for name in ("mean", "std", "samples", "epistemic_std"):
            value = getattr(self, name)
            if not isinstance(value, Tensor) and (value is not None or name in ("mean", "std")):
                raise TypeError(
                    f"PredictiveDistribution: {name} must be a torch tensor, got "
                    f"{type(value).__name__}"
                )

    def _raise_mean_error(self) -> None:
        if not self.mean.is_floating_point():
            raise ValueError(
                "PredictiveDistribution: mean must be a floating-point tensor, got "
                f"{self.mean.dtype}"
            )
        raise ValueError(
            f"PredictiveDistribution: mean must be N x A, got shape {tuple(self.mean.shape)}"
        )

    def _raise_dtype_or_device_error(self, name: str, value: Tensor) -> None:
        mean = self.mean
        if value.dtype != mean.dtype:
            raise ValueError(
                f"PredictiveDistribution: {name} dtype {value.dtype} differs from mean "
                f"dtype {mean.dtype}"
            )
        raise ValueError(
            f"PredictiveDistribution: {name} is on {value.device}, mean on {mean.device}"
        )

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


def _check_stds(std: Tensor, epistemic_std: Tensor | None) -> None:
    """Standard deviations must be finite and >= 0 (NaN fails both comparisons).

    Per tensor one ``aminmax`` and two Python floats decide the common case; only when they fail
    is the tensor inspected, to name the field and the rows.
    """
    for name, value in (("std", std), ("epistemic_std", epistemic_std)):
        if value is None or value.numel() == 0 or (name == "epistemic_std" and value is std):
            continue  # nothing to check, or the tensor just checked (no noise term)
        low, high = torch.aminmax(value)
        if not (low.item() >= 0 and high.item() < math.inf):
            _check_std(name, value)


def _check_std(name: str, value: Tensor) -> None:
    """Raise naming ``name`` and its first bad rows if ``value`` is not finite and >= 0."""
    finite = torch.isfinite(value.detach())
    if not finite.all():
        rows = (~finite).any(-1).nonzero().flatten()[:5].tolist()
        raise ValueError(
            f"PredictiveDistribution: {name} contains NaN or inf (first bad rows: {rows})"
        )
    negative = value.detach() < 0
    if negative.any():
        rows = negative.any(-1).nonzero().flatten()[:5].tolist()
        low = float(value.detach().min())
        raise ValueError(
            f"PredictiveDistribution: {name} must be >= 0, got {low:.6g} (first bad rows: {rows})"
        )
