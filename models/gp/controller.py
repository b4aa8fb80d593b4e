"""The base of the GP controllers: the kernel against stored points, for the control loop.

A controller copies what a fitted GP policy's predictions need (normalisers, hyperparameters, the
points the kernel is evaluated against, the query-independent algebra) and evaluates the kernel
in plain torch on every call, without GPyTorch's lazy tensors. :class:`~models.gp.exact.
ExactGPController` and :class:`~models.gp.sparse.SparseGPController` fill in the algebra.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from checks import check_num_samples, check_seed
from models.gp.base import assemble_predictive
from models.predictive import PredictiveDistribution
from models.validation import as_tensor_2d

if TYPE_CHECKING:
    from models.gp.base import GPPolicy

__all__ = ["GPController"]


def _scaled_sq_dist(a: Tensor, b: Tensor, b_sq: Tensor) -> Tensor:
    """Squared distances between `A x B x D` and `A x N x D` (``b_sq``: `A x N` norms)."""
    a_sq = a.square().sum(-1, keepdim=True)
    return (a_sq + b_sq.unsqueeze(-2) - 2.0 * (a @ b.mT)).clamp_min(0.0)


def _stationary_kernel(kind: str, sq_dist: Tensor) -> Tensor:
    """The unit-variance kernels of GPyTorch's RBF / Matern kernels, from squared distances."""
    if kind == "rbf":
        return torch.exp(-0.5 * sq_dist)
    d = sq_dist.clamp_min(1e-30).sqrt()
    if kind == "matern12":
        return torch.exp(-d)
    if kind == "matern32":
        r = math.sqrt(3.0) * d
        return (1.0 + r) * torch.exp(-r)
    r = math.sqrt(5.0) * d
    return (1.0 + r + r.square() / 3.0) * torch.exp(-r)


class GPController:
    """What the exact and the sparse GP controllers share.

    Construction copies the policy's normalisers and hyperparameters and calls
    :meth:`_precompute`, which stores the points the kernel is evaluated against (training or
    inducing points, with :meth:`_store_points`) and the subclass's query-independent algebra. A
    call evaluates the kernel between the standardised queries and those points and turns the
    latent moments of :meth:`_latent_moments` into the distribution in action units.
    """

    def __init__(self, policy: GPPolicy, *, num_samples: int, seed: int) -> None:
        self.num_samples = check_num_samples(num_samples)
        self.seed = check_seed(seed, type(self).__name__)
        self._policy = policy
        self._dtype = policy.dtype
        self._input_dim = policy.input_dim
        self._kernel = policy.config.kernel
        self._in_loc = policy.input_normalizer.loc.clone()
        self._in_scale = policy.input_normalizer.scale.clone()
        self._out_loc = policy.output_normalizer.loc.clone()
        self._out_scale = policy.output_normalizer.scale.clone()
        hyper = policy.hyperparameters()
        self._noise = hyper["noise_variance"]  # A
        self._outputscale = hyper["outputscale"]  # A
        self._constant = hyper["mean_constant"]  # A
        self._lengthscale = hyper["lengthscale"].unsqueeze(-2)  # A x 1 x D
        self._precompute(policy, hyper)

    def _precompute(self, policy: Any, hyper: dict[str, Tensor]) -> None:
        """Store the points (:meth:`_store_points`) and the query-independent algebra."""
        raise NotImplementedError

    def _latent_moments(self, k_cross: Tensor) -> tuple[Tensor, Tensor]:
        """`A x B` standardised latent mean and variance from the `A x B x P` cross-kernel."""
        raise NotImplementedError

    def _store_points(self, points: Tensor, center: Tensor) -> None:
        """Keep `A x P x D` (or `P x D`) standardised points scaled by the lengthscales.

        Distances are computed around ``center``, against cancellation in ``|a|^2 + |b|^2``.
        """
        self._center = center
        self._points_scaled = ((points - center) / self._lengthscale).to(self._dtype)
        self._points_sq = self._points_scaled.square().sum(-1)  # A x P

    def __call__(self, inputs: Tensor | Any) -> PredictiveDistribution:
        """Predict for `B x D` raw inputs; returns a `B x A` distribution (no samples)."""
        x = as_tensor_2d(inputs, width=self._input_dim, name="inputs", dtype=self._dtype)
        with torch.no_grad():
            z = (x - self._in_loc) / self._in_scale
            zs = (z - self._center) / self._lengthscale  # A x B x D
            k_cross = self._outputscale[:, None, None] * _stationary_kernel(
                self._kernel, _scaled_sq_dist(zs, self._points_scaled, self._points_sq)
            )  # A x B x P
            mean, f_var = self._latent_moments(k_cross)
            return assemble_predictive(
                mean.mT,
                f_var.mT,
                self._noise,
                out_loc=self._out_loc,
                out_scale=self._out_scale,
                num_samples=None,
                seed=None,
            )
