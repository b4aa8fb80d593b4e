"""The GPyTorch models of the GP policies: `A` independent GPs per policy, as one batch.

The *batch-independent multi-output* idiom: the `A` action dimensions are a batch of `A` GPs
sharing the inputs, each with its own ARD kernel (inside a ``ScaleKernel``), prior mean and
Gaussian noise.
"""

from __future__ import annotations

import gpytorch
import torch
from torch import Tensor

from models.gp.config import ExactGPConfig, SparseGPConfig

__all__ = ["MATERN_NU", "BatchExactGPModel", "BatchSVGPModel", "make_kernel", "make_mean"]

#: The smoothness ``nu`` of each Matern kernel name.
MATERN_NU = {"matern12": 0.5, "matern32": 1.5, "matern52": 2.5}


def make_kernel(kind: str, input_dim: int, batch_shape: torch.Size) -> gpytorch.kernels.Kernel:
    """An ARD RBF or Matern kernel per output inside a ``ScaleKernel`` (a batch of `A`)."""
    if kind == "rbf":
        base = gpytorch.kernels.RBFKernel(ard_num_dims=input_dim, batch_shape=batch_shape)
    else:
        base = gpytorch.kernels.MaternKernel(
            nu=MATERN_NU[kind], ard_num_dims=input_dim, batch_shape=batch_shape
        )
    return gpytorch.kernels.ScaleKernel(base, batch_shape=batch_shape)


def make_mean(kind: str, batch_shape: torch.Size) -> gpytorch.means.Mean:
    """A learned constant or a zero prior mean per output (a batch of `A`)."""
    if kind == "zero":
        return gpytorch.means.ZeroMean(batch_shape=batch_shape)
    return gpytorch.means.ConstantMean(batch_shape=batch_shape)


class BatchExactGPModel(gpytorch.models.ExactGP):
    """`A` independent exact GPs as one batch; train targets are `A x N`."""

    def __init__(self, config: ExactGPConfig, input_dim: int, action_dim: int) -> None:
        batch = torch.Size([action_dim])
        likelihood = gpytorch.likelihoods.GaussianLikelihood(
            batch_shape=batch,
            noise_constraint=gpytorch.constraints.GreaterThan(config.noise_variance_floor),
        )
        super().__init__(None, None, likelihood)
        self.mean_module = make_mean(config.mean, batch)
        self.covar_module = make_kernel(config.kernel, input_dim, batch)

    def forward(self, x: Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


class BatchSVGPModel(gpytorch.models.ApproximateGP):
    """`A` independent SVGPs as one batch, each with its own `M` inducing points."""

    def __init__(self, config: SparseGPConfig, inducing_points: Tensor) -> None:
        action_dim, num_inducing, input_dim = inducing_points.shape
        batch = torch.Size([action_dim])
        if config.variational_distribution == "cholesky":
            distribution = gpytorch.variational.CholeskyVariationalDistribution(
                num_inducing, batch_shape=batch
            )
        else:
            distribution = gpytorch.variational.MeanFieldVariationalDistribution(
                num_inducing, batch_shape=batch
            )
        strategy = gpytorch.variational.VariationalStrategy(
            self,
            inducing_points,
            distribution,
            learn_inducing_locations=config.learn_inducing_locations,
            jitter_val=config.jitter,
        )
        super().__init__(strategy)
        self.mean_module = make_mean(config.mean, batch)
        self.covar_module = make_kernel(config.kernel, input_dim, batch)

    def forward(self, x: Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))
