"""MC-dropout (Gal and Ghahramani 2016): a MAP network whose dropout masks are the posterior draws.

The same Pyro MLP as BBB, with dropout after every hidden activation and a point-estimate guide
(MAP: the ``N(0, prior_scale^2)`` prior acts as weight decay), trained by ``inference.svi`` with
dropout active. At prediction only the dropout is stochastic: each of the ``S`` draws is one set
of dropout masks (one mask per hidden unit, shared by every input row of that draw, so a draw is
one function), folded into the next layer's weights, so the ``S`` draws are ``S`` weight sets and
go through the same batched evaluator as BBB's. ``std^2 = Var_s[f_s] + noise^2``;
``epistemic_std`` is the spread across masks.

Known limitation (Foong et al. 2019, "'In-Between' Uncertainty in Bayesian Neural Networks"):
ReLU MC-dropout need not grow its uncertainty away from the data; the tests report the ratio
instead of asserting it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from checks import check_bool, check_number, check_positive
from models.bnn import (
    BayesianMLP,
    PointGuide,
    WeightSet,
    check_architecture,
    init_fan_in_uniform_,
)
from models.io import register_policy_kind
from models.pyro_policy import PyroMLPPolicy

__all__ = ["MCDropoutConfig", "MCDropoutPolicy"]


@dataclass(frozen=True, kw_only=True)
class MCDropoutConfig:
    """Architecture, dropout, prior (weight decay) and likelihood of :class:`MCDropoutPolicy`.

    All scales are in normalised units.
    """

    hidden_sizes: tuple[int, ...] = (90, 30, 10)
    """Widths of the hidden layers (at least one: dropout acts on hidden units)."""
    activation: str = "relu"
    """Hidden nonlinearity, a name in ``models.bnn.ACTIVATIONS``."""
    dropout_rate: float = 0.1
    """Probability of dropping a hidden unit, in training and in every predictive draw."""
    prior_scale: float = 1.0
    """Standard deviation of the Gaussian prior on every weight; under MAP it is weight decay
    ``|w|^2 / (2 prior_scale^2)`` on the whole data set's log likelihood."""
    noise_scale: float = 0.1
    """Likelihood standard deviation in normalised output units (initial value if
    ``learn_noise``)."""
    learn_noise: bool = True
    """Learn one noise standard deviation per action dimension (a point estimate)."""

    def __post_init__(self) -> None:
        check_architecture(
            "MCDropoutConfig",
            hidden_sizes=self.hidden_sizes,
            activation=self.activation,
            prior_scale=self.prior_scale,
        )
        if not self.hidden_sizes:
            raise ValueError("MCDropoutConfig: hidden_sizes must name at least one hidden layer")
        rate = check_number("MCDropoutConfig", "dropout_rate", self.dropout_rate)
        if not 0 < rate < 1:
            raise ValueError(f"MCDropoutConfig: dropout_rate must be in (0, 1), got {rate!r}")
        check_positive("MCDropoutConfig", "noise_scale", self.noise_scale)
        check_bool("MCDropoutConfig", "learn_noise", self.learn_noise)


@register_policy_kind("mc_dropout")
class MCDropoutPolicy(PyroMLPPolicy):
    """MC-dropout policy: a Pyro MLP with dropout layers and a MAP (point) guide.

    Attributes:
        model: the :class:`~models.bnn.BayesianMLP` with dropout layers.
        guide: the :class:`~models.bnn.PointGuide` holding the MAP weights.
        input_normalizer, output_normalizer: fitted on the training data by ``inference.fit``.
    """

    config_class = MCDropoutConfig
    config: MCDropoutConfig
    guide: PointGuide

    def _build(self) -> None:
        c = self.config
        self.model = BayesianMLP(
            input_dim=self.input_dim,
            output_dim=self.action_dim,
            hidden_sizes=c.hidden_sizes,
            activation=c.activation,
            prior_scale=c.prior_scale,
            noise_scale=c.noise_scale,
            learn_noise=c.learn_noise,
            dropout_rate=c.dropout_rate,
            dtype=self.dtype,
        )
        self.guide = PointGuide(self.model)

    @torch.no_grad()
    def reset_parameters(self) -> None:
        """Weights as torch's ``nn.Linear`` init; the initial noise."""
        init_fan_in_uniform_(self.guide)
        self.model.log_noise_scale.fill_(math.log(self.config.noise_scale))

    def draw_dropout_masks(self, num_samples: int) -> list[torch.Tensor]:
        """Per hidden layer, `S x H` inverted-dropout masks (0 or ``1 / (1 - p)``), global RNG."""
        keep = 1.0 - self.config.dropout_rate
        return [
            torch.empty(num_samples, w.shape[0], dtype=self.dtype).bernoulli_(keep).div_(keep)
            for w in self.guide.weight_loc[:-1]
        ]

    @torch.no_grad()
    def draw_weights(self, num_samples: int) -> WeightSet:
        """The MAP weights with ``S`` dropout masks folded into the layer after each mask.

        Dropping hidden unit ``j`` of layer ``l`` zeroes column ``j`` of layer ``l + 1``'s weight,
        so ``W_{l+1} (m * h) = (W_{l+1} * m) h`` with the mask broadcast over rows.
        """
        masks = self.draw_dropout_masks(num_samples)
        layers = []
        for i, (w, b) in enumerate(zip(self.guide.weight_loc, self.guide.bias_loc, strict=True)):
            w = w.detach().expand(num_samples, *w.shape)
            if i > 0:
                w = w * masks[i - 1].unsqueeze(-2)
            layers.append((w, b.detach().expand(num_samples, *b.shape)))
        return layers
