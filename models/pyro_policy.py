"""What the BBB, MC-dropout and thakur2019 policies share: :class:`PyroMLPPolicy`.

The three families are one Pyro model (:class:`~models.bnn.BayesianMLP`) with different guides
and different ways of drawing one weight set; this base holds the rest: the normalisers,
prediction and the control-loop path through :class:`~models.mlp_controller.StackedMLPController`,
and save / load (the rest of what every policy shares is :class:`~models.policy.Policy`).
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import Tensor

from checks import check_num_samples, check_seed
from models.bnn import BayesianMLP, MeanFieldNormalGuide, PointGuide, WeightSet
from models.mlp_controller import StackedMLPController
from models.policy import Policy
from models.predictive import PredictiveDistribution
from models.validation import as_tensor_2d, preserved_modes, seeded

__all__ = ["PyroMLPPolicy"]


class PyroMLPPolicy(Policy):
    """What the BBB, MC-dropout and thakur2019 policies share.

    Subclasses set ``config_class``, build ``self.model`` and ``self.guide`` in
    :meth:`_build`, initialise the guide in :meth:`reset_parameters`, draw ``S`` weight sets in
    :meth:`draw_weights`, and say whether the predictive includes observation noise in
    :meth:`noise_variance`.

    Args:
        input_dim: `D`, the raw window width.
        action_dim: `A`.
        config: the family's config (``None``: its defaults).
        dtype: ``torch.float32`` or ``torch.float64`` (``None``: torch's default dtype).
    """

    #: How many rows ``predict`` evaluates at once (memory is `S x rows x width`).
    max_elements_per_chunk: ClassVar[int] = 1 << 22

    model: BayesianMLP
    guide: MeanFieldNormalGuide | PointGuide

    def __init__(
        self,
        *,
        input_dim: int,
        action_dim: int,
        config: Any = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__(
            input_dim=input_dim,
            action_dim=action_dim,
            config=config,
            dtype=torch.get_default_dtype() if dtype is None else dtype,
        )
        self._build()
        with torch.no_grad():
            self.reset_parameters()

    # -- family-specific ---------------------------------------------------------------------

    def _build(self) -> None:
        raise NotImplementedError

    def reset_parameters(self) -> None:
        """(Re)initialise the guide and the noise from the global RNG (the fit seeds it)."""
        raise NotImplementedError

    def draw_weights(self, num_samples: int) -> WeightSet:
        """``S`` weight sets in normalised units (global RNG), as a :data:`WeightSet`."""
        raise NotImplementedError

    def noise_variance(self) -> Tensor | None:
        """`A` observation-noise variance in normalised units, or ``None`` if the predictive has
        no observation noise."""
        return self.model.noise_scale.detach().square()

    # -- shared --------------------------------------------------------------------------------

    def controller(self, *, num_samples: int, seed: int) -> StackedMLPController:
        """Freeze ``num_samples`` weight draws (seeded) into a :class:`StackedMLPController`."""
        num_samples = check_num_samples(num_samples)
        seed = check_seed(seed, f"{type(self).__name__}.controller")
        self._check_fitted()
        with preserved_modes(self), torch.no_grad(), seeded(seed):
            weights = self.draw_weights(num_samples)
        return StackedMLPController(
            weights,
            activation=self.model.activation,
            input_normalizer=self.input_normalizer,
            output_normalizer=self.output_normalizer,
            noise_var=self.noise_variance(),
        )

    def predict(
        self, inputs: Tensor, *, num_samples: int, seed: int | None = None
    ) -> PredictiveDistribution:
        """Posterior predictive for `N x D` raw inputs from ``num_samples`` weight draws.

        ``mean`` is the mean of the noiseless outputs over the draws, ``epistemic_std`` their
        population standard deviation, ``std`` adds the observation noise (if the family has
        any) in quadrature, and ``samples`` (`S x N x A`) are the outputs plus noise draws. All in
        action units.
        """
        num_samples = check_num_samples(num_samples)
        if seed is not None:
            seed = check_seed(seed, f"{type(self).__name__}.predict")
        x = as_tensor_2d(inputs, width=self.input_dim, name="inputs", dtype=self.dtype)
        self._check_fitted()
        with preserved_modes(self), torch.no_grad(), seeded(seed):
            evaluator = StackedMLPController(
                self.draw_weights(num_samples),
                activation=self.model.activation,
                input_normalizer=self.input_normalizer,
                output_normalizer=self.output_normalizer,
                noise_var=self.noise_variance(),
            )
            rows = max(1, self.max_elements_per_chunk // (num_samples * evaluator.max_width))
            chunks = x.split(rows)
            f = torch.cat([evaluator.evaluate(chunk, padded=False) for chunk in chunks], dim=1)
            mean, std, epistemic = evaluator.summarise(f)
            noise_std = evaluator.noise_std
            samples = f if noise_std is None else f + noise_std * torch.randn_like(f)
        return PredictiveDistribution(mean=mean, std=std, samples=samples, epistemic_std=epistemic)
