"""Per-feature standardisation kept inside a policy, so callers pass raw windows.

The statistics follow the original code's ``Housekeeping.get_mean_and_deviation`` (in
https://github.com/sanjaythakur/Uncertainty-aware-Imitation-Learning-on-Multiple-Tasks-using-Bayesian-Neural-Networks):
the mean and the population standard deviation of the whole training set, per feature. A feature
with zero spread (for example a zero-padded slot that is always 0, or a constant fully-observed
mass) gets divisor 1 if its mean is 0 and ``|mean|`` otherwise, so it maps to 0 instead of dividing
by zero.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["Standardizer"]


class Standardizer(nn.Module):
    """Affine map ``z = (x - loc) / scale`` per feature, with its inverse.

    Args:
        dim: number of features `D`.
        dtype: dtype of the statistics (default: torch's default dtype).

    Buffers ``loc`` and ``scale`` (`D`) are part of the owning policy's state dict, so they are
    saved and loaded with it.
    """

    loc: Tensor
    scale: Tensor

    def __init__(self, dim: int, *, dtype: torch.dtype | None = None) -> None:
        super().__init__()
        if dim < 1:
            raise ValueError(f"Standardizer: dim must be >= 1, got {dim}")
        dtype = dtype or torch.get_default_dtype()
        self.register_buffer("loc", torch.zeros(dim, dtype=dtype))
        self.register_buffer("scale", torch.ones(dim, dtype=dtype))

    @property
    def dim(self) -> int:
        return self.loc.shape[0]

    @torch.no_grad()
    def fit(self, data: Tensor) -> Standardizer:
        """Set the statistics from `N x D` data (population std); returns ``self``."""
        if data.dim() != 2 or data.shape[1] != self.dim:
            raise ValueError(
                f"Standardizer.fit: data must be N x {self.dim}, got {tuple(data.shape)}"
            )
        if data.shape[0] == 0:
            raise ValueError("Standardizer.fit: data is empty")
        data = data.to(self.loc.dtype)
        loc = data.mean(0)
        std = data.std(0, correction=0)
        # Relative tolerance: a feature whose spread is at rounding level is constant.
        constant = std <= 1e-12 * torch.clamp(loc.abs(), min=1.0)
        fallback = torch.where(loc == 0, torch.ones_like(loc), loc.abs())
        self.loc.copy_(loc)
        self.scale.copy_(torch.where(constant, fallback, std))
        return self

    def transform(self, x: Tensor) -> Tensor:
        """Raw `... x D` -> standardised."""
        return (x - self.loc) / self.scale

    def inverse(self, z: Tensor) -> Tensor:
        """Standardised `... x D` -> raw."""
        return z * self.scale + self.loc

    def inverse_std(self, std: Tensor) -> Tensor:
        """A standard deviation in standardised units -> raw units (scale only, no shift)."""
        return std * self.scale
