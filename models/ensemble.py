"""Deep ensemble policy (Lakshminarayanan et al. 2017): `K` Gaussian-NLL MLPs, one batched network.

Not in the paper; the strongest practical baseline for predictive uncertainty. Each member is an
MLP whose head gives a mean and a variance per action dim (``softplus`` plus a floor). The `K`
members are stored as stacked weights (`K x in x out` per layer) and evaluated with
``torch.baddbmm``, so the whole ensemble is one batched computation with one network's Python
overhead, whatever `K`, in training (each member on its own minibatch) and in prediction.

The predictive distribution is the uniform mixture of the members' Gaussians, in action units:

* ``mean`` = average of the member means;
* ``std`` = sqrt(mean of the member variances + population variance of the member means);
* ``epistemic_std`` = population std of the member means;
* ``samples``: draw ``s`` comes from member ``order[s % K]``, with ``order`` a seeded random
  permutation of the members, plus that member's Gaussian noise. Each draw is marginally a draw
  from the mixture, and the members are used as evenly as ``S`` allows (stratified sampling).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from checks import (
    check_bool,
    check_choice,
    check_int,
    check_num_samples,
    check_positive,
    check_seed,
)
from models.io import register_policy_kind
from models.policy import Policy
from models.predictive import PredictiveDistribution
from models.validation import as_tensor_2d, check_layer_sizes, seeded

__all__ = [
    "DeepEnsembleConfig",
    "DeepEnsembleController",
    "DeepEnsemblePolicy",
    "StackedGaussianMLP",
    "member_generator",
]

_ACTIVATIONS = {"relu": F.relu, "tanh": torch.tanh, "silu": F.silu}


@dataclass(frozen=True, kw_only=True)
class DeepEnsembleConfig:
    """Structure of a :class:`DeepEnsemblePolicy` (training settings: ``inference.ensemble``)."""

    num_members: int = 5
    """`K`, the number of independently initialised and trained networks (the paper used 5)."""

    hidden_sizes: tuple[int, ...] = (64, 64)
    """Widths of the hidden layers of every member (empty: a linear-Gaussian model)."""

    activation: Literal["relu", "tanh", "silu"] = "relu"
    """Hidden nonlinearity. ReLU members extrapolate linearly with different slopes, which is what
    makes their disagreement grow away from the data."""

    min_variance: float = 1e-6
    """Floor added to ``softplus`` of the variance head, in standardised target units (the
    paper's 1e-6); keeps the Gaussian NLL finite on points the mean fits exactly."""

    standardize_inputs: bool = True
    """z-score the inputs with the training set's statistics."""

    standardize_targets: bool = True
    """z-score the targets with the training set's statistics."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_int(owner, "num_members", self.num_members, minimum=1)
        check_layer_sizes(owner, "hidden_sizes", self.hidden_sizes)
        check_choice(owner, "activation", self.activation, _ACTIVATIONS)
        check_positive(owner, "min_variance", self.min_variance)
        check_bool(owner, "standardize_inputs", self.standardize_inputs)
        check_bool(owner, "standardize_targets", self.standardize_targets)


def member_generator(seed: int, member: int, stream: int) -> torch.Generator:
    """An independent torch generator for one member and purpose (``stream``: 0 init, 1 data).

    Seeds come from NumPy's ``SeedSequence([seed, member, stream])``, so member `k`'s
    initialisation and data order do not depend on how many members the ensemble has.
    """
    state = np.random.SeedSequence([seed, member, stream]).generate_state(1, dtype=np.uint64)[0]
    return torch.Generator().manual_seed(int(state))


class StackedGaussianMLP(nn.Module):
    """`K` MLPs with Gaussian heads as stacked weights, evaluated with ``torch.baddbmm``.

    Args:
        num_members: `K`.
        input_dim: `D`.
        output_dim: `A` (the head has `2 A` outputs: mean and raw variance).
        hidden_sizes: hidden widths.
        activation: hidden nonlinearity name.
        min_variance: variance floor.
        dtype: parameter dtype.

    Parameters ``weights[l]`` are `K x in x out`, ``biases[l]`` `K x 1 x out`.
    """

    def __init__(
        self,
        *,
        num_members: int,
        input_dim: int,
        output_dim: int,
        hidden_sizes: tuple[int, ...],
        activation: str,
        min_variance: float,
        dtype: torch.dtype,
    ) -> None:
        super().__init__()
        self.num_members = num_members
        self.output_dim = output_dim
        self.min_variance = min_variance
        self._activation = _ACTIVATIONS[activation]
        widths = (input_dim, *hidden_sizes, 2 * output_dim)
        self.weights = nn.ParameterList(
            nn.Parameter(torch.zeros(num_members, w_in, w_out, dtype=dtype))
            for w_in, w_out in itertools.pairwise(widths)
        )
        self.biases = nn.ParameterList(
            nn.Parameter(torch.zeros(num_members, 1, w_out, dtype=dtype)) for w_out in widths[1:]
        )

    @torch.no_grad()
    def reset_parameters(self, seed: int) -> None:
        """Independent seeded initialisation per member: torch's ``nn.Linear`` default,
        ``U(-1/sqrt(fan_in), 1/sqrt(fan_in))`` for weights and biases."""
        for k in range(self.num_members):
            g = member_generator(seed, k, 0)
            for w, b in zip(self.weights, self.biases, strict=True):
                bound = 1.0 / math.sqrt(w.shape[1])
                w[k].copy_(torch.rand(w.shape[1:], generator=g, dtype=w.dtype) * 2 - 1).mul_(bound)
                b[k].copy_(torch.rand(b.shape[1:], generator=g, dtype=b.dtype) * 2 - 1).mul_(bound)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Evaluate every member on its own rows.

        Args:
            x: `K x B x D` standardised inputs (use ``expand`` to share rows across members).

        Returns:
            Means and variances, each `K x B x A`, in standardised units.
        """
        weights, biases = list(self.weights), list(self.biases)
        return _forward(x, weights, biases, self._activation, self.min_variance)


def _forward(
    x: Tensor, weights: list[Tensor], biases: list[Tensor], activation: Any, min_variance: float
) -> tuple[Tensor, Tensor]:
    h = x
    last = len(weights) - 1
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        h = torch.baddbmm(b, h, w)
        if i < last:
            h = activation(h)
    a = h.shape[-1] // 2
    return h[..., :a], F.softplus(h[..., a:]) + min_variance


def _mixture(
    means: Tensor,
    variances: Tensor,
    *,
    out_loc: Tensor,
    out_scale: Tensor,
    num_samples: int | None,
    seed: int | None,
) -> PredictiveDistribution:
    """The uniform mixture over the leading member dim of `K x N x A` standardised moments."""
    means = means * out_scale + out_loc
    variances = variances * out_scale.square()
    mean = means.mean(0)
    epistemic_var = means.var(0, correction=0)
    std = (variances.mean(0) + epistemic_var).sqrt()
    samples = None
    if num_samples is not None:
        k = means.shape[0]
        with seeded(seed):
            order = torch.randperm(k)
            eps = torch.randn((num_samples, *mean.shape), dtype=mean.dtype)
        member = order[torch.arange(num_samples) % k]
        samples = means[member] + variances[member].sqrt() * eps
    return PredictiveDistribution(
        mean=mean, std=std, samples=samples, epistemic_std=epistemic_var.sqrt()
    )


@register_policy_kind("deep_ensemble")
class DeepEnsemblePolicy(Policy):
    """Deep ensemble of `K` Gaussian-NLL MLPs behind the predictive-policy contract.

    Fitted by ``inference.fit`` (see ``inference.ensemble``): all members train at once, each
    with its own seeded initialisation and data order.

    Args:
        input_dim: `D`, width of a raw input window.
        action_dim: `A`, number of action dimensions.
        config: structure; defaults to :class:`DeepEnsembleConfig()`.
        dtype: ``torch.float32`` (default) or ``torch.float64``.
    """

    config_class = DeepEnsembleConfig
    config: DeepEnsembleConfig

    def __init__(
        self,
        *,
        input_dim: int,
        action_dim: int,
        config: DeepEnsembleConfig | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__(input_dim=input_dim, action_dim=action_dim, config=config, dtype=dtype)
        config = self.config
        self.network = StackedGaussianMLP(
            num_members=config.num_members,
            input_dim=input_dim,
            output_dim=action_dim,
            hidden_sizes=config.hidden_sizes,
            activation=config.activation,
            min_variance=config.min_variance,
            dtype=dtype,
        )
        self.network.reset_parameters(0)

    @property
    def num_members(self) -> int:
        return self.config.num_members

    def member_moments(self, inputs: Any) -> tuple[Tensor, Tensor]:
        """Every member's mean and variance in action units, each `K x N x A`."""
        self._check_fitted()
        with torch.no_grad():
            z = self._standardized_inputs(inputs)
            means, variances = self.network(z.expand(self.num_members, -1, -1))
            scale, loc = self.output_normalizer.scale, self.output_normalizer.loc
            return means * scale + loc, variances * scale.square()

    def predict(
        self, inputs: Tensor | Any, *, num_samples: int, seed: int | None = None
    ) -> PredictiveDistribution:
        """Mixture predictive for `N x D` raw inputs (see the module docstring for the formulas).

        Returns:
            `N x A` distribution in action units with `S x N x A` mixture draws.
        """
        num_samples = check_num_samples(num_samples)
        if seed is not None:
            seed = check_seed(seed, "DeepEnsemblePolicy.predict")
        self._check_fitted()
        # The network has no train/eval-dependent layers, so modes need no switching; grad mode
        # is restored by the context manager.
        with torch.no_grad():
            z = self._standardized_inputs(inputs)
            means, variances = self.network(z.expand(self.num_members, -1, -1))
            return _mixture(
                means,
                variances,
                out_loc=self.output_normalizer.loc,
                out_scale=self.output_normalizer.scale,
                num_samples=num_samples,
                seed=seed,
            )

    def controller(self, *, num_samples: int, seed: int) -> DeepEnsembleController:
        """Freeze ``min(num_samples, K)`` members into a fast :class:`DeepEnsembleController`."""
        num_samples = check_num_samples(num_samples)
        seed = check_seed(seed, "DeepEnsemblePolicy.controller")
        self._check_fitted()
        return DeepEnsembleController(self, num_samples=num_samples, seed=seed)


class DeepEnsembleController:
    """The ensemble for the control loop: a fixed subset of members as one batched network.

    The members used are the first ``min(num_samples, K)`` of a permutation of the `K` members
    seeded by ``seed``: ``num_samples >= K`` uses the whole ensemble (its mixture is closed-form,
    so repeating members would add nothing), fewer selects a random subset. Their stacked
    weights are sliced once; a call evaluates them on `B` observations with one ``baddbmm``
    per layer and returns the uniform mixture over the subset (no samples).
    """

    def __init__(self, policy: DeepEnsemblePolicy, *, num_samples: int, seed: int) -> None:
        self.num_samples = check_num_samples(num_samples)
        self.seed = check_seed(seed, "DeepEnsembleController")
        k = policy.num_members
        with seeded(seed):
            order = torch.randperm(k)
        self.members = order[: min(num_samples, k)].sort().values
        net = policy.network
        with torch.no_grad():
            self._weights = [w.detach()[self.members].contiguous() for w in net.weights]
            self._biases = [b.detach()[self.members].contiguous() for b in net.biases]
        self._activation = net._activation
        self._min_variance = net.min_variance
        self._input_dim = policy.input_dim
        self._dtype = policy.dtype
        self._in_loc = policy.input_normalizer.loc.clone()
        self._in_scale = policy.input_normalizer.scale.clone()
        self._out_loc = policy.output_normalizer.loc.clone()
        self._out_scale = policy.output_normalizer.scale.clone()

    def __call__(self, inputs: Tensor | Any) -> PredictiveDistribution:
        """Predict for `B x D` raw inputs; returns a `B x A` distribution (no samples)."""
        x = as_tensor_2d(inputs, width=self._input_dim, name="inputs", dtype=self._dtype)
        with torch.no_grad():
            z = (x - self._in_loc) / self._in_scale
            means, variances = _forward(
                z.expand(len(self.members), -1, -1),
                self._weights,
                self._biases,
                self._activation,
                self._min_variance,
            )
            return _mixture(
                means,
                variances,
                out_loc=self._out_loc,
                out_scale=self._out_scale,
                num_samples=None,
                seed=None,
            )
