"""The sparse variational GP policy (:class:`SparseGPPolicy`) and its control-loop predictor.

An SVGP (Hensman et al. 2013) per action dim, whitened, with `M` inducing points, fitted by the
minibatch ELBO (``inference.gp``): the policy for 100,000+ training points.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

import gpytorch
import torch
from linear_operator.utils.cholesky import psd_safe_cholesky
from torch import Tensor

from checks import check_num_samples, check_seed
from models.gp.base import GPPolicy
from models.gp.config import SparseGPConfig
from models.gp.controller import GPController
from models.gp.linear_algebra import gp_solver_settings
from models.gp.modules import BatchSVGPModel
from models.io import register_policy_kind

__all__ = ["SparseGPController", "SparseGPPolicy"]


@register_policy_kind("sparse_gp")
class SparseGPPolicy(GPPolicy):
    """Sparse variational GP policy (SVGP, whitened, batch of `A` independent outputs).

    Fitted by ``inference.fit`` with the minibatch ELBO (see ``inference.gp``); the training
    data are not kept: the inducing points, the variational distribution, the hyperparameters
    and the normalisers are the whole fitted state.

    Args:
        input_dim: `D`, width of a raw input window.
        action_dim: `A`, number of action dimensions.
        config: model structure; defaults to :class:`SparseGPConfig()`.
        dtype: ``torch.float64`` (default) or ``torch.float32``.
    """

    config_class = SparseGPConfig
    config: SparseGPConfig
    saved_sizes = ("num_inducing_used",)

    def __init__(
        self,
        *,
        input_dim: int,
        action_dim: int,
        config: SparseGPConfig | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__(input_dim=input_dim, action_dim=action_dim, config=config, dtype=dtype)
        config = self.config
        self.likelihood = gpytorch.likelihoods.GaussianLikelihood(
            batch_shape=torch.Size([action_dim]),
            noise_constraint=gpytorch.constraints.GreaterThan(config.noise_variance_floor),
        ).to(dtype)
        self.build(torch.zeros(action_dim, config.num_inducing, input_dim, dtype=dtype))
        self.eval()

    @property
    def num_inducing(self) -> int:
        """`M`, inducing points per output in the current model."""
        return self.model.variational_strategy.inducing_points.shape[-2]

    def build(self, inducing_points_z: Tensor) -> None:
        """(Re)build the variational model around `A x M x D` standardised inducing points and
        reset every hyperparameter to the config's initial value."""
        expected = (self.action_dim, self.input_dim)
        if (
            inducing_points_z.dim() != 3
            or (
                inducing_points_z.shape[0],
                inducing_points_z.shape[2],
            )
            != expected
        ):
            raise ValueError(
                f"SparseGPPolicy.build: inducing points must be {self.action_dim} x M x "
                f"{self.input_dim}, got {tuple(inducing_points_z.shape)}"
            )
        self.model = BatchSVGPModel(self.config, inducing_points_z.to(self.dtype).clone()).to(
            self.dtype
        )
        self.reset_hyperparameters()

    def reset_hyperparameters(self) -> None:
        """Set kernel, mean and noise to the config's initial values."""
        noise = torch.full((self.action_dim,), self.config.initial_noise_variance, dtype=self.dtype)
        self._set_hyperparameters(
            self.model,
            self.likelihood,
            lengthscale=self._initial_lengthscale(),
            noise_variance=noise,
        )

    def hyperparameters(self) -> dict[str, Tensor]:
        """Current hyperparameters in standardised units (as :meth:`ExactGPPolicy.hyperparameters`)
        plus ``inducing_points`` `A x M x D`."""
        out = self._hyperparameters_of(self.model, self.likelihood)
        out["inducing_points"] = self.model.variational_strategy.inducing_points.detach().clone()
        return out

    def solver_settings(self) -> AbstractContextManager[None]:
        """Cholesky everywhere: the `M x M` inducing-point matrices are small, and GPyTorch would
        otherwise switch the KL term's algebra to CG above 800 inducing points."""
        return gp_solver_settings("cholesky")

    def controller(self, *, num_samples: int, seed: int) -> SparseGPController:
        """A fast control-loop predictor with the inducing-point algebra precomputed."""
        num_samples = check_num_samples(num_samples)
        seed = check_seed(seed, "SparseGPPolicy.controller")
        self._check_fitted()
        return SparseGPController(self, num_samples=num_samples, seed=seed)

    # -- save / load --------------------------------------------------------------------------

    def _saved_size_values(self) -> dict[str, int]:
        return {"num_inducing_used": self.num_inducing}

    def _restore_sizes(self, *, num_inducing_used: int) -> None:
        if num_inducing_used != self.num_inducing:
            self.build(
                torch.zeros(self.action_dim, num_inducing_used, self.input_dim, dtype=self.dtype)
            )
            self.eval()


class SparseGPController(GPController):
    """SVGP predictions for the control loop with the inducing-point algebra precomputed.

    For whitened inducing values ``u = L v``, ``q(v) = N(m, S)`` and ``K_uu = L L^T`` (jitter
    included, factorised in float64 as GPyTorch does), the latent predictive at ``x`` is

    ``mean = c + k_xu L^-T m``, ``var = k_xx + jitter + k_xu L^-T (S - I) L^-1 k_ux``.

    ``L^-T m`` (`A x M`) and ``L^-T (S - I) L^-1`` (`A x M x M`) are computed once, so a call
    costs one kernel evaluation against the `M` inducing points and one `M x M` product per
    output. ``num_samples`` is accepted and recorded; nothing is drawn.
    """

    def _precompute(self, policy: SparseGPPolicy, hyper: dict[str, Tensor]) -> None:
        strategy = policy.model.variational_strategy
        inducing = hyper["inducing_points"]  # A x M x D
        with torch.no_grad(), policy.solver_settings():
            self._jitter = float(strategy.jitter_val)
            k_uu = policy.model.covar_module(inducing).to_dense().double()
            k_uu.diagonal(dim1=-2, dim2=-1).add_(self._jitter)
            chol = psd_safe_cholesky(k_uu)
            eye = torch.eye(chol.shape[-1], dtype=chol.dtype).expand_as(chol)
            chol_inv = torch.linalg.solve_triangular(chol, eye, upper=False)  # L^-1
            q = strategy.variational_distribution
            m = q.mean.double()  # A x M
            s = q.lazy_covariance_matrix.to_dense().double()  # A x M x M
            self._mean_proj = (chol_inv.mT @ m.unsqueeze(-1)).squeeze(-1).to(self._dtype)
            middle = chol_inv.mT @ (s - eye) @ chol_inv
            self._middle = (0.5 * (middle + middle.mT)).to(self._dtype)
            self._store_points(inducing, center=inducing.mean(-2, keepdim=True))  # A x M x D

    def _latent_moments(self, k_cross: Tensor) -> tuple[Tensor, Tensor]:
        mean = (k_cross @ self._mean_proj.unsqueeze(-1)).squeeze(-1) + self._constant[:, None]
        correction = ((k_cross @ self._middle) * k_cross).sum(-1)
        return mean, self._outputscale[:, None] + self._jitter + correction
