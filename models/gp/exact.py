"""The exact GP policy (:class:`ExactGPPolicy`) and its control-loop predictor.

`A` independent GPs conditioned on the standardised training set, fitted by the exact marginal
likelihood (``inference.gp``), with the Cholesky / CG choice of :class:`~models.gp.config.
ExactGPConfig` applied in fitting and prediction.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Any

import gpytorch
import torch
from linear_operator.utils.cholesky import psd_safe_cholesky
from torch import Tensor

from checks import check_num_samples, check_seed
from models.gp.base import GPPolicy
from models.gp.config import ExactGPConfig, SolverName
from models.gp.controller import GPController
from models.gp.linear_algebra import gp_solver_settings
from models.gp.modules import BatchExactGPModel
from models.io import register_policy_kind
from models.predictive import PredictiveDistribution

__all__ = ["ExactGPController", "ExactGPPolicy"]


@register_policy_kind("exact_gp")
class ExactGPPolicy(GPPolicy):
    """Exact GP policy: `A` independent GPs (GPyTorch ``ExactGP`` batch) on standardised data.

    Fitted by ``inference.fit`` (exact marginal likelihood; see ``inference.gp``). The policy
    keeps its standardised training set (buffers ``train_inputs_z`` `N x D` and
    ``train_targets_z`` `A x N`), which is saved with it. Every :meth:`predict` call
    re-factorises the `N x N` training covariance (GPyTorch caches only the mean solve); use
    :meth:`controller` for repeated single-step queries.

    Args:
        input_dim: `D`, width of a raw input window.
        action_dim: `A`, number of action dimensions.
        config: model structure; defaults to :class:`ExactGPConfig()`.
        dtype: ``torch.float64`` (default, recommended for exact GPs) or ``torch.float32``.
    """

    config_class = ExactGPConfig
    config: ExactGPConfig
    saved_sizes = ("num_train_points",)
    train_inputs_z: Tensor
    train_targets_z: Tensor

    def __init__(
        self,
        *,
        input_dim: int,
        action_dim: int,
        config: ExactGPConfig | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__(input_dim=input_dim, action_dim=action_dim, config=config, dtype=dtype)
        self.model = BatchExactGPModel(self.config, input_dim, action_dim).to(dtype)
        self.register_buffer("train_inputs_z", torch.zeros(0, input_dim, dtype=dtype))
        self.register_buffer("train_targets_z", torch.zeros(action_dim, 0, dtype=dtype))
        self.reset_hyperparameters()
        self.eval()

    @property
    def likelihood(self) -> gpytorch.likelihoods.GaussianLikelihood:
        return self.model.likelihood

    @property
    def num_train_points(self) -> int:
        return self.train_inputs_z.shape[0]

    def solver_settings(self) -> AbstractContextManager[None]:
        """The :func:`gp_solver_settings` context for this policy's config."""
        c = self.config
        return gp_solver_settings(
            c.solver,
            cholesky_jitter=c.cholesky_jitter,
            cg_tolerance=c.cg_tolerance,
            eval_cg_tolerance=c.eval_cg_tolerance,
            max_cg_iterations=c.max_cg_iterations,
            num_trace_samples=c.num_trace_samples,
            max_preconditioner_size=c.max_preconditioner_size,
        )

    def set_train_data(self, inputs_z: Tensor, targets_z: Tensor) -> None:
        """Condition on `N x D` standardised inputs and `N x A` standardised targets."""
        self.train_inputs_z = inputs_z.detach().to(self.dtype).contiguous()
        self.train_targets_z = targets_z.detach().to(self.dtype).mT.contiguous()
        self._sync_model_data()

    def _sync_model_data(self) -> None:
        self.model.set_train_data(
            inputs=self.train_inputs_z, targets=self.train_targets_z, strict=False
        )

    def reset_hyperparameters(
        self, *, lengthscale_factor: Tensor | None = None, noise_variance: Tensor | None = None
    ) -> None:
        """Set the hyperparameters to the config's initial values.

        Args:
            lengthscale_factor: optional `A x D` multipliers of the initial lengthscales (random
                restarts).
            noise_variance: optional `A` initial noise variances (standardised units).
        """
        lengthscale = self._initial_lengthscale()
        if lengthscale_factor is not None:
            lengthscale = lengthscale * lengthscale_factor.reshape(lengthscale.shape)
        if noise_variance is None:
            noise_variance = torch.full(
                (self.action_dim,), self.config.initial_noise_variance, dtype=self.dtype
            )
        self._set_hyperparameters(
            self.model, self.likelihood, lengthscale=lengthscale, noise_variance=noise_variance
        )

    def hyperparameters(self) -> dict[str, Tensor]:
        """Current hyperparameters in standardised units: ``lengthscale`` `A x D`,
        ``outputscale`` `A`, ``noise_variance`` `A`, ``mean_constant`` `A`."""
        return self._hyperparameters_of(self.model, self.likelihood)

    def controller(self, *, num_samples: int, seed: int) -> ExactGPController:
        """A fast control-loop predictor with the training-set factorisation precomputed."""
        num_samples = check_num_samples(num_samples)
        seed = check_seed(seed, "ExactGPPolicy.controller")
        self._check_fitted()
        return ExactGPController(self, num_samples=num_samples, seed=seed)

    # -- save / load --------------------------------------------------------------------------

    def _saved_size_values(self) -> dict[str, int]:
        return {"num_train_points": self.num_train_points}

    def _restore_sizes(self, *, num_train_points: int) -> None:
        self.train_inputs_z = torch.zeros(num_train_points, self.input_dim, dtype=self.dtype)
        self.train_targets_z = torch.zeros(self.action_dim, num_train_points, dtype=self.dtype)

    def load_state_dict(self, state_dict: dict[str, Tensor], strict: bool = True, assign=False):
        result = super().load_state_dict(state_dict, strict=strict, assign=assign)
        self._sync_model_data()
        return result


class ExactGPController(GPController):
    """Exact-GP predictions for the control loop, everything query-independent precomputed.

    With the ``"cholesky"`` solver it stores, per output, the Cholesky factor ``L`` of
    ``K + noise I`` and ``alpha = (K + noise I)^-1 (y - m)``, so one call costs a kernel
    evaluation against the `N` training points and one triangular solve: exact mean and variance
    (no LOVE). With the ``"cg"`` solver no factorisation is formed (that is what CG is for), and a
    call goes through GPyTorch's CG path like :meth:`ExactGPPolicy.predict`: the mean solve is
    cached after the first call, the variance costs a CG solve per call.

    ``num_samples`` is accepted and recorded; the GP's mean and std are closed-form, so the
    controller draws nothing and returns no samples.
    """

    solver: SolverName

    def _precompute(self, policy: ExactGPPolicy, hyper: dict[str, Tensor]) -> None:
        self.solver = policy.config.solver
        if self.solver != "cholesky":
            return
        x = policy.train_inputs_z
        y = policy.train_targets_z  # A x N
        with torch.no_grad(), policy.solver_settings():
            self._store_points(x, center=x.mean(0))  # A x N x D
            k_train = policy.model.covar_module(x).to_dense()  # A x N x N
            k_train.diagonal(dim1=-2, dim2=-1).add_(self._noise.unsqueeze(-1))
            self._chol = psd_safe_cholesky(k_train)
            resid = (y - self._constant.unsqueeze(-1)).unsqueeze(-1)
            self._alpha = torch.cholesky_solve(resid, self._chol).squeeze(-1)  # A x N

    def _latent_moments(self, k_cross: Tensor) -> tuple[Tensor, Tensor]:
        mean = (k_cross @ self._alpha.unsqueeze(-1)).squeeze(-1) + self._constant[:, None]
        v = torch.linalg.solve_triangular(self._chol, k_cross.mT, upper=False)  # A x N x B
        return mean, self._outputscale[:, None] - v.square().sum(-2)

    def __call__(self, inputs: Tensor | Any) -> PredictiveDistribution:
        """Predict for `B x D` raw inputs; returns a `B x A` distribution (no samples)."""
        if self.solver != "cholesky":
            pd = self._policy.predict(inputs, num_samples=1, seed=self.seed)
            return PredictiveDistribution(mean=pd.mean, std=pd.std, epistemic_std=pd.epistemic_std)
        return super().__call__(inputs)
