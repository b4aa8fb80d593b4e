"""Bayes-by-Backprop (Blundell et al. 2015): one mean-field Gaussian posterior over the weights.

The paper-intended BBB of Thakur et al. (2019): a Pyro MLP with ``N(0, prior_scale^2)`` priors, a
fully factorised Gaussian guide with a small initial scale, trained by SVI on the proper
minibatch-scaled ELBO (``inference.svi``), a Gaussian likelihood with fixed or learned noise.
The predictive is the mixture over ``S`` weight draws from the one posterior:
``std^2 = Var_s[f_s] + noise^2`` (total), ``epistemic_std^2 = Var_s[f_s]``, samples include the
noise. :func:`bbb_paper_config` is the paper's setting; what the original code really trained is
the ``thakur2019`` preset (``models.thakur2019``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from checks import check_bool, check_positive
from models.bnn import (
    BayesianMLP,
    MeanFieldNormalGuide,
    WeightSet,
    check_architecture,
    init_fan_in_uniform_,
    inverse_softplus,
)
from models.io import register_policy_kind
from models.pyro_policy import PyroMLPPolicy

__all__ = ["BBBConfig", "BBBPolicy", "bbb_paper_config"]


@dataclass(frozen=True, kw_only=True)
class BBBConfig:
    """Architecture, prior, likelihood and variational family of :class:`BBBPolicy`.

    All scales are in normalised units (inputs and targets are standardised inside the policy).
    """

    hidden_sizes: tuple[int, ...] = (90, 30, 10)
    """Widths of the hidden layers; ``()`` is Bayesian linear regression."""
    activation: str = "relu"
    """Hidden nonlinearity, a name in ``models.bnn.ACTIVATIONS``."""
    prior_scale: float = 1.0
    """Standard deviation of the ``N(0, prior_scale^2)`` prior on every weight and bias (the
    paper's prior is ``N(0, I)``)."""
    noise_scale: float = 0.1
    """Likelihood standard deviation in normalised output units (the initial value if
    ``learn_noise``)."""
    learn_noise: bool = True
    """Learn one noise standard deviation per action dimension (a point estimate optimised with
    the ELBO); ``False`` keeps ``noise_scale`` fixed."""
    init_scale: float = 1e-2
    """Initial posterior standard deviation of every weight and bias. It must be small (Pyro PR
    #2156): a large initial scale drowns the data fit in weight noise and training stalls."""

    def __post_init__(self) -> None:
        check_architecture(
            "BBBConfig",
            hidden_sizes=self.hidden_sizes,
            activation=self.activation,
            prior_scale=self.prior_scale,
        )
        check_positive("BBBConfig", "noise_scale", self.noise_scale)
        check_positive("BBBConfig", "init_scale", self.init_scale)
        check_bool("BBBConfig", "learn_noise", self.learn_noise)


def bbb_paper_config() -> BBBConfig:
    """The paper-intended BBB (Thakur et al. 2019, Sec. III-B): one posterior, ``N(0, I)`` prior.

    The paper names no architecture; the original code's 90-30-10 ReLU network is used. The
    likelihood is a proper Gaussian with learned noise, so with ``inference.svi``'s default
    (unweighted) ELBO this is the textbook BBB objective. Pair it with ``num_samples`` posterior
    draws at prediction (the paper's M Monte Carlo samples).
    """
    return BBBConfig(
        hidden_sizes=(90, 30, 10),
        activation="relu",
        prior_scale=1.0,
        noise_scale=0.1,
        learn_noise=True,
        init_scale=1e-2,
    )


@register_policy_kind("bbb")
class BBBPolicy(PyroMLPPolicy):
    """Bayes-by-Backprop policy: a Pyro MLP with a mean-field Gaussian guide.

    Attributes:
        model: the :class:`~models.bnn.BayesianMLP` (priors and likelihood).
        guide: the :class:`~models.bnn.MeanFieldNormalGuide` (the fitted posterior).
        input_normalizer, output_normalizer: fitted on the training data by ``inference.fit``.
    """

    config_class = BBBConfig
    config: BBBConfig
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
            learn_noise=c.learn_noise,
            dtype=self.dtype,
        )
        self.guide = MeanFieldNormalGuide(self.model)

    @torch.no_grad()
    def reset_parameters(self) -> None:
        """Means as torch's ``nn.Linear`` init, every ``sigma = init_scale``, the initial noise."""
        init_fan_in_uniform_(self.guide)
        rho = inverse_softplus(self.config.init_scale)
        for p in (*self.guide.weight_rho, *self.guide.bias_rho):
            p.fill_(rho)
        self.model.log_noise_scale.fill_(math.log(self.config.noise_scale))

    def draw_weights(self, num_samples: int) -> WeightSet:
        return self.guide.draw(num_samples)
