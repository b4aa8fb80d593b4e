"""The ``thakur2019`` preset: what the original code (Thakur et al. 2019) really trained.

Facts from the original repository's ``BBBNNRegression.py`` (hyperparameters in
``MuJoCo/proposed_mechanism.py``),
https://github.com/sanjaythakur/Uncertainty-aware-Imitation-Learning-on-Multiple-Tasks-using-Bayesian-Neural-Networks:
the "BBB" is an ensemble of 25 separately parameterised mean-field variational networks, each
drawing **one** weight sample per forward pass (not 25 draws of one posterior); hidden layers
90-30-10 with ReLU; prior ``N(0, 0.4^2)`` (a two-component mixture with identical components); all
means initialised to 0 and ``rho ~ TruncatedNormal(-3, 1/sqrt(fan_in))`` for weights,
``TruncatedNormal(-3, 1)`` for biases, cut at two standard deviations (``sigma = softplus(rho) ~
0.049``); a Gaussian likelihood with fixed std 10 in normalised units, summed over batch, outputs
and members and weighted by ``1e16``, so the KL term is numerically irrelevant (in effect each
member minimises its own squared error under weight noise). Training details (Adam 1e-3, 20
minibatches of ``floor(N/20)`` per epoch, the lowest-training-minibatch-MSE snapshot) are
``inference.svi.SVIConfig.thakur2019``.

How it is implemented here: a Pyro :class:`~models.bnn.BayesianMLP` under a ``members`` plate (so
each member has its own prior draw and its own guide parameters, and the likelihood sums over
members) with a :class:`~models.bnn.MeanFieldNormalGuide` with a leading members dimension. The
``1e16`` weight is applied as ``complexity_weight = 1 / likelihood_weight`` on the prior and
guide densities, i.e. the original objective divided by ``1e16``. Adam is invariant to a constant
positive loss scale (up to its epsilon, negligible on both scales), so the updates are the
original's, while the loss and gradients keep ordinary magnitudes. Applied literally in float32
the weight is fragile: on a 1000-row minibatch of 43-input windows the gradients at
initialisation are already ~6e17, their squares in Adam's second moment ~4e35, three orders of
magnitude below float32's maximum (3.4e38); larger batches or errors overflow it to inf, which
silently zeroes that parameter's update. The original's per-minibatch KL weights ``2^(M-i) /
(2^M - 1)`` are not reproduced: next to a ``1e16`` likelihood weight any KL weighting is below
float32 resolution (the plate's ``N / B`` likelihood scaling likewise only rescales the loss).

Prediction (the original's ``final_outputs``): draw ``s`` uses member ``s mod num_members`` with a
fresh weight sample, so ``num_samples = 25`` is exactly the original's one pass of 25 members
(``num_samples = 50`` gives two draws per member, and so on). ``mean`` is the mean of the draws
and ``std`` their **population** standard deviation (``ddof = 0``), de-normalised. The
likelihood's std of 10 is only a weight, not an observation-noise model, so there is no noise
term: ``std == epistemic_std`` and ``samples`` are the members' outputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

from checks import check_choice, check_int, check_number, check_positive
from models.bnn import (
    BayesianMLP,
    MeanFieldNormalGuide,
    WeightSet,
    check_architecture,
    init_fan_in_uniform_,
)
from models.io import register_policy_kind
from models.pyro_policy import PyroMLPPolicy
from models.validation import literal_values

__all__ = ["Thakur2019Config", "Thakur2019Policy"]


@dataclass(frozen=True, kw_only=True)
class Thakur2019Config:
    """The original code's variational ensemble; the defaults are its values.

    All scales are in normalised units.
    """

    num_members: int = 25
    """Independent mean-field networks (``number_samples_variance_reduction`` = 25)."""
    hidden_sizes: tuple[int, ...] = (90, 30, 10)
    """Widths of the hidden layers (``hidden_units = [90, 30, 10]``)."""
    activation: str = "relu"
    """Hidden nonlinearity (ReLU in the original)."""
    prior_scale: float = 0.4
    """Prior ``N(0, prior_scale^2)`` on every weight and bias (the original's mixture of two
    identical ``N(0, 0.4^2)`` components; the paper says ``N(0, I)``)."""
    noise_scale: float = 10.0
    """Likelihood std (``1 / sqrt(precision_alpha = 0.01)``). Only a weight on the squared error,
    not an observation-noise model: the predictive has no noise term."""
    likelihood_weight: float = 1e16
    """``extra_likelihood_emphasis``: the likelihood's weight relative to the KL term."""
    init_loc: Literal["zeros", "fan_in_uniform"] = "zeros"
    """Initial means: ``"zeros"`` as the original (symmetry is then broken only by weight noise,
    a known weakness), or torch's ``nn.Linear`` default."""
    init_rho_mean: float = -3.0
    """Mean of the truncated-normal ``rho`` initialisation (``sigma = softplus(rho)``); its std is
    ``1 / sqrt(fan_in)`` for weights and 1 for biases, truncated at two stds."""

    def __post_init__(self) -> None:
        check_architecture(
            "Thakur2019Config",
            hidden_sizes=self.hidden_sizes,
            activation=self.activation,
            prior_scale=self.prior_scale,
        )
        owner = "Thakur2019Config"
        check_int(owner, "num_members", self.num_members, minimum=1)
        check_positive(owner, "noise_scale", self.noise_scale)
        check_positive(owner, "likelihood_weight", self.likelihood_weight)
        check_choice(owner, "init_loc", self.init_loc, literal_values(Thakur2019Config, "init_loc"))
        check_number(owner, "init_rho_mean", self.init_rho_mean)


@register_policy_kind("thakur2019")
class Thakur2019Policy(PyroMLPPolicy):
    """The original code's 25-member variational ensemble behind the policy contract.

    Attributes:
        model: the :class:`~models.bnn.BayesianMLP` under a ``members`` plate.
        guide: the :class:`~models.bnn.MeanFieldNormalGuide`, parameters `M x ...` per site.
        input_normalizer, output_normalizer: fitted on the training data by ``inference.fit``.
    """

    config_class = Thakur2019Config
    config: Thakur2019Config
    guide: MeanFieldNormalGuide

    def _build(self) -> None:
        c = self.config
        self.model = BayesianMLP(
            input_dim=self.input_dim,
            output_dim=self.action_dim,
            hidden_sizes=c.hidden_sizes,
            activation=c.activation,
            prior_scale=c.prior_scale,
            noise_scale=c.noise_scale,
            learn_noise=False,
            num_members=c.num_members,
            complexity_weight=1.0 / c.likelihood_weight,
            dtype=self.dtype,
        )
        self.guide = MeanFieldNormalGuide(self.model)

    @property
    def num_members(self) -> int:
        return self.config.num_members

    @torch.no_grad()
    def reset_parameters(self) -> None:
        """The original's initialisation (``BBBNNRegression.py``), see the module docstring."""
        g, c = self.guide, self.config
        if c.init_loc == "zeros":
            for p in (*g.weight_loc, *g.bias_loc):
                p.zero_()
        else:
            init_fan_in_uniform_(g)
        for w_rho, b_rho in zip(g.weight_rho, g.bias_rho, strict=True):
            w_std = 1.0 / math.sqrt(w_rho.shape[-1])
            for p, std in ((w_rho, w_std), (b_rho, 1.0)):
                mean = c.init_rho_mean
                torch.nn.init.trunc_normal_(p, mean, std, mean - 2 * std, mean + 2 * std)

    def member_of_draw(self, num_samples: int) -> Tensor:
        """The member used by each of ``S`` draws: ``s mod num_members`` (`S` long tensor)."""
        return torch.arange(num_samples) % self.num_members

    def draw_weights(self, num_samples: int) -> WeightSet:
        return self.guide.draw(num_samples, self.member_of_draw(num_samples))

    def noise_variance(self) -> None:
        """No observation noise: the likelihood's std is only a weight (module docstring)."""
        return None
