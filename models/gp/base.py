"""What the exact and the sparse GP policies share: :class:`GPPolicy`.

The predictive distribution of a GP policy, in action units (means shifted and scaled, variances
scaled by the output scale *squared*; the original code's ``Validate_GP_Controller.py`` scales
them by the scale itself, in
https://github.com/sanjaythakur/Uncertainty-aware-Imitation-Learning-on-Multiple-Tasks-using-Bayesian-Neural-Networks):

* ``mean``: the posterior mean of the latent function ``f``;
* ``epistemic_std``: the posterior std of ``f`` (no noise);
* ``std``: ``sqrt(var f + noise variance)``, the std of a new observation ``y``;
* ``samples``: draws of ``y`` (noise included) from each row's *marginal* Gaussian, independently
  across rows and action dims. Row-joint draws of ``f`` are not needed for a control loop, which
  only ever looks at one time step at a time.
"""

from __future__ import annotations

import math
from contextlib import AbstractContextManager
from typing import Any, ClassVar

import gpytorch
import torch
from torch import Tensor

from checks import check_num_samples, check_seed
from models.gp.config import GPStructureConfig
from models.policy import Policy
from models.predictive import PredictiveDistribution
from models.validation import preserved_modes, seeded

__all__ = ["GPPolicy", "assemble_predictive"]


def assemble_predictive(
    f_mean: Tensor,
    f_var: Tensor,
    noise_var: Tensor,
    *,
    out_loc: Tensor,
    out_scale: Tensor,
    num_samples: int | None,
    seed: int | None,
) -> PredictiveDistribution:
    """The distribution in action units from `N x A` standardised latent moments.

    Args:
        f_mean: `N x A` latent mean, standardised units.
        f_var: `N x A` latent variance, standardised units (rounding negatives are clipped to 0).
        noise_var: `A` noise variance, standardised units.
        out_loc: `A` output shift; ``out_scale``: `A` output scale (variances scale by its square).
        num_samples: `S` draws of ``y`` from each row's marginal, or ``None`` for none.
        seed: seeds the draws (global RNG untouched).
    """
    mean = f_mean * out_scale + out_loc
    f_var = f_var.clamp_min(0.0) * out_scale.square()
    std = (f_var + noise_var * out_scale.square()).sqrt()
    samples = None
    if num_samples is not None:
        with seeded(seed):
            eps = torch.randn((num_samples, *mean.shape), dtype=mean.dtype)
        samples = mean + std * eps
    return PredictiveDistribution(mean=mean, std=std, samples=samples, epistemic_std=f_var.sqrt())


class GPPolicy(Policy):
    """Prediction, hyperparameter access and the assembly of the predictive distribution
    (normalisers, fit record and the saved layout: :class:`~models.policy.Policy`).

    A subclass sets ``config_class`` and provides ``model`` (a batch of `A` GPyTorch GPs),
    ``likelihood``, :meth:`solver_settings` and :meth:`hyperparameters`.
    """

    config_class: ClassVar[type[GPStructureConfig]]
    config: GPStructureConfig

    def __init__(
        self,
        *,
        input_dim: int,
        action_dim: int,
        config: GPStructureConfig | None,
        dtype: torch.dtype,
    ) -> None:
        super().__init__(input_dim=input_dim, action_dim=action_dim, config=config, dtype=dtype)
        ls = self.config.initial_lengthscale
        if isinstance(ls, tuple) and len(ls) != input_dim:
            raise ValueError(
                f"{type(self).__name__}: initial_lengthscale has {len(ls)} values but "
                f"input_dim is {input_dim}"
            )

    def _initial_lengthscale(self) -> Tensor:
        """`A x 1 x D` initial lengthscales (GPyTorch's batch ARD shape)."""
        ls = self.config.initial_lengthscale
        if ls is None:
            values = torch.full((self.input_dim,), math.sqrt(self.input_dim), dtype=self.dtype)
        elif isinstance(ls, tuple):
            values = torch.tensor(ls, dtype=self.dtype)
        else:
            values = torch.full((self.input_dim,), float(ls), dtype=self.dtype)
        return values.expand(self.action_dim, 1, self.input_dim).clone()

    def _set_hyperparameters(
        self,
        model: gpytorch.Module,
        likelihood: gpytorch.likelihoods.GaussianLikelihood,
        *,
        lengthscale: Tensor,
        noise_variance: Tensor,
    ) -> None:
        config = self.config
        with torch.no_grad():
            model.covar_module.base_kernel.lengthscale = lengthscale
            model.covar_module.outputscale = torch.full(
                (self.action_dim,), config.initial_outputscale, dtype=self.dtype
            )
            likelihood.noise = noise_variance.reshape(self.action_dim, 1)
            if isinstance(model.mean_module, gpytorch.means.ConstantMean):
                model.mean_module.constant.zero_()

    @staticmethod
    def _hyperparameters_of(
        model: gpytorch.Module, likelihood: gpytorch.likelihoods.GaussianLikelihood
    ) -> dict[str, Tensor]:
        with torch.no_grad():
            kernel = model.covar_module
            mean = model.mean_module
            constant = (
                mean.constant.detach().clone()
                if isinstance(mean, gpytorch.means.ConstantMean)
                else torch.zeros_like(kernel.outputscale)
            )
            return {
                "lengthscale": kernel.base_kernel.lengthscale.detach().squeeze(-2).clone(),
                "outputscale": kernel.outputscale.detach().clone(),
                "noise_variance": likelihood.noise.detach().reshape(-1).clone(),
                "mean_constant": constant.reshape(-1),
            }

    def noise_std(self) -> Tensor:
        """`A` learned observation-noise std in action units."""
        noise = self.hyperparameters()["noise_variance"]
        return noise.sqrt() * self.output_normalizer.scale

    def hyperparameters(self) -> dict[str, Tensor]:
        raise NotImplementedError  # each GP policy reads its own modules

    def solver_settings(self) -> AbstractContextManager[None]:
        raise NotImplementedError  # each GP policy pins its own linear algebra

    # -- prediction ---------------------------------------------------------------------------

    def predict(
        self, inputs: Tensor | Any, *, num_samples: int, seed: int | None = None
    ) -> PredictiveDistribution:
        """Posterior predictive for `N x D` raw inputs through GPyTorch's own prediction path.

        The latent ``f`` is the exact posterior (:class:`ExactGPPolicy`) or the variational
        predictive (:class:`SparseGPPolicy`) at the standardised inputs, computed under
        :meth:`solver_settings`; train/eval flags and grad mode are left as they were found.

        Args:
            inputs: `N x D` raw inputs.
            num_samples: `S` draws of ``y`` from each row's marginal.
            seed: seeds the draws (global RNG untouched).

        Returns:
            `N x A` distribution in action units with `S x N x A` marginal draws of ``y``.
        """
        num_samples = check_num_samples(num_samples)
        if seed is not None:
            seed = check_seed(seed, f"{type(self).__name__}.predict")
        self._check_fitted()
        z = self._standardized_inputs(inputs)
        with preserved_modes(self):
            torch.set_grad_enabled(False)
            # Direct flag switch: ``.eval()`` from eval mode keeps GPyTorch's mean cache.
            if self.model.training:
                self.eval()
            else:
                for m in self.modules():
                    m.training = False
            with self.solver_settings():
                f = self.model(z)
                f_mean = f.mean.mT
                f_var = f.lazy_covariance_matrix.diagonal(dim1=-1, dim2=-2).mT
            noise = self.likelihood.noise.reshape(-1)
            return self._predictive(f_mean, f_var, noise, num_samples=num_samples, seed=seed)

    def _predictive(
        self,
        f_mean: Tensor,
        f_var: Tensor,
        noise_var: Tensor,
        *,
        num_samples: int | None,
        seed: int | None,
    ) -> PredictiveDistribution:
        return assemble_predictive(
            f_mean,
            f_var,
            noise_var,
            out_loc=self.output_normalizer.loc,
            out_scale=self.output_normalizer.scale,
            num_samples=num_samples,
            seed=seed,
        )
