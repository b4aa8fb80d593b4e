"""Stochastic variational inference for the Pyro MLP policies (BBB, MC-dropout, thakur2019).

Two implementations of one objective, chosen by ``SVIConfig.loss``:

* ``"pyro"``: Pyro's ELBO (``Trace_ELBO`` or ``TraceMeanField_ELBO``) used as an ordinary torch
  loss on the policy's own parameters (as in Pyro's ``examples/svi_torch.py``). Minibatching goes
  through the model's data plate: each step passes the minibatch and its row indices with
  ``num_data = N``, so ``pyro.plate("data", N, subsample=idx)`` scales the log likelihood by
  ``N / B`` while the KL (prior) term is counted once.
* ``"fused"`` (the default): :class:`FusedELBOLoss`, the same estimator written as plain torch
  ops on the policy's parameters: one reparameterised draw ``loc + softplus(rho) * eps`` of every
  weight per particle (shared by the minibatch rows, as Pyro draws a global latent site), batched
  matmuls over particles and members, the closed-form Gaussian KL (or ``log q - log p`` at the
  draws), and the ``N / B``-scaled Gaussian likelihood. It draws its standard normals and dropout
  masks from torch's RNG in the order and shapes Pyro does, so with the same seed both paths give
  the same losses, gradients and fits up to float rounding
  (``tests/inference/test_fused_elbo.py`` checks that, also at given weight draws replayed into
  Pyro's guide). It exists because Pyro traces the model and guide on every step, which costs
  more Python than the whole tensor computation of these small networks
  (``benchmarks/bench_training.py`` measures both).

One step's loss is an unbiased estimate of the full-data negative ELBO; an epoch of ``N / B``
steps sees every datum once and the KL ``N / B`` times, each time against a full data set's worth
of likelihood (Blundell et al.'s uniform ``pi_i = 1 / M`` weighting).

For MC-dropout (a point guide) the same loss is the negative log joint, i.e. MAP with the Gaussian
prior as weight decay, and dropout is active while fitting.

Other per-step costs kept small: particles are vectorised (one batched forward for all of them),
Pyro's argument validation runs on the first step only (the later steps repeat the same shapes),
each epoch gathers its shuffled rows once (a minibatch is then a slice, not a gather), and full
batch fits skip the shuffle.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import pyro
import torch
import torch.nn.functional as F
from pyro import poutine
from pyro.infer import Trace_ELBO, TraceMeanField_ELBO
from torch import Tensor

from checks import check_bool, check_choice, check_int, check_positive, check_seed
from inference.fit import FitResult, LossMonitor, fit
from models.bnn import (
    ACTIVATIONS,
    IN_PLACE_ACTIVATIONS,
    MeanFieldNormalGuide,
    PointGuide,
)
from models.pyro_policy import PyroMLPPolicy
from models.thakur2019 import Thakur2019Policy
from models.validation import check_training_data, literal_values, preserved_modes, seeded

__all__ = [
    "FusedELBOLoss",
    "SVIConfig",
    "default_svi_config",
    "fit_svi",
    "fused_elbo_loss",
    "minibatch_elbo_loss",
    "resolve_batching",
]


@dataclass(frozen=True, kw_only=True)
class SVIConfig:
    """Training settings of :func:`fit_svi`.

    Set at most one of ``batch_size`` and ``num_minibatches``; with neither, every step uses the
    whole data set.
    """

    num_epochs: int = 500
    """Passes over the data; the number of steps is ``num_epochs x`` minibatches per epoch."""
    num_steps: int | None = None
    """A fixed number of optimiser steps instead of ``num_epochs`` passes: epochs are reshuffled
    as usual and the last one is cut short where the budget ends. With a ``batch_size`` this
    makes the fit's cost independent of the data size (with ``num_minibatches`` the batch, and
    so a step's cost, still grows with it)."""
    batch_size: int | None = None
    """Rows per minibatch (capped at ``N``)."""
    num_minibatches: int | None = None
    """Minibatches per epoch instead of a batch size: the batch size is ``floor(N /
    num_minibatches)`` (the original code: 20)."""
    drop_remainder: bool = False
    """Skip the rows after the last full minibatch of each (reshuffled) epoch, as the original
    code does; otherwise they form one smaller minibatch (still correctly scaled by ``N / B``)."""
    learning_rate: float = 1e-2
    """Adam's (initial) learning rate."""
    final_learning_rate: float | None = None
    """If set, the learning rate decays exponentially from ``learning_rate`` to this value over
    the fit; ``None`` keeps it constant."""
    num_particles: int = 1
    """Monte Carlo draws from the guide per step, evaluated as one vectorised batch."""
    analytic_kl: bool = True
    """Closed-form KL between the Gaussian guide and prior (``TraceMeanField_ELBO``: lower
    variance); ``False`` uses the Monte Carlo estimate ``log q(w) - log p(w)`` at the same draws
    as the likelihood (``Trace_ELBO``, what the original code did)."""
    snapshot: Literal["final", "best_minibatch_mse"] = "final"
    """Which parameters the fit leaves: the final ones, or (the original code's model selection)
    those of the step whose training-minibatch MSE of the mean output (normalised units, the
    weights drawn for that step) was lowest. The latter selects on noisy training-set numbers, a
    known weakness kept for faithfulness. (The original saved the weights just after that step's
    update; here the weights that produced the MSE are kept, one Adam step earlier.)"""
    loss: Literal["fused", "pyro"] = "fused"
    """How the loss is computed: ``"fused"`` (:class:`FusedELBOLoss`, plain torch ops) or
    ``"pyro"`` (Pyro's ``Trace_ELBO`` / ``TraceMeanField_ELBO``). Both compute the same
    estimator from the same random draws, so a seed gives the same fit up to float rounding
    either way. The fused loss runs more steps per second, most where Python overhead dominates
    (the BBB's small minibatches) and least where matmuls do (thakur2019's 25 members x 1000
    rows per step): ``python -m benchmarks.bench_training`` measures both paths."""
    warm_start: bool = False
    """Continue from the policy's current posterior (or point estimate) instead of
    re-initialising it; the policy must already be fitted. The normalisers are still refitted
    on the new data, so where its input / output mean and std differ from the previous data's,
    the network's function in raw units shifts at the start and the first steps re-adapt the
    weights to the new scaling (when the new data are the old plus a few demonstrations, the
    statistics barely move). Adam's state
    (its moment estimates) starts fresh; the learning-rate schedule restarts too."""

    def __post_init__(self) -> None:
        owner = "SVIConfig"
        for name in ("num_epochs", "batch_size", "num_minibatches", "num_particles"):
            value = getattr(self, name)
            if value is not None or name in ("num_epochs", "num_particles"):
                check_int(owner, name, value, minimum=1)
        if self.num_steps is not None:
            check_int(owner, "num_steps", self.num_steps, minimum=1)
        if self.batch_size is not None and self.num_minibatches is not None:
            raise ValueError("SVIConfig: set at most one of batch_size and num_minibatches")
        check_positive(owner, "learning_rate", self.learning_rate)
        if self.final_learning_rate is not None:
            check_positive(owner, "final_learning_rate", self.final_learning_rate)
        for name in ("drop_remainder", "analytic_kl", "warm_start"):
            check_bool(owner, name, getattr(self, name))
        for name in ("snapshot", "loss"):
            check_choice(owner, name, getattr(self, name), literal_values(SVIConfig, name))

    @classmethod
    def thakur2019(cls, *, num_epochs: int = 10001, **overrides: Any) -> SVIConfig:
        """The original code's training (``BBBNNRegression.py`` and ``MuJoCo/proposed_mechanism.py``
        of the original repository; ``models.thakur2019`` gives its address).

        Adam with learning rate 1e-3 (TF defaults), 20 minibatches per epoch of ``floor(N/20)``
        rows with the remainder dropped, reshuffled every epoch, one weight draw per member and
        step, the Monte Carlo complexity term, 10001 epochs (active learning; 5001 for the MuJoCo
        BBB-vs-GP controller), and the lowest-training-minibatch-MSE snapshot. ``overrides``
        replace any field (for example ``snapshot="final"``).
        """
        config = cls(
            num_epochs=num_epochs,
            num_minibatches=20,
            drop_remainder=True,
            learning_rate=1e-3,
            num_particles=1,
            analytic_kl=False,
            snapshot="best_minibatch_mse",
        )
        return replace(config, **overrides)


def default_svi_config(policy: PyroMLPPolicy) -> SVIConfig:
    """The config ``fit`` uses when given none: the original's for thakur2019, else the defaults."""
    return SVIConfig.thakur2019() if isinstance(policy, Thakur2019Policy) else SVIConfig()


def resolve_batching(config: SVIConfig, num_data: int) -> tuple[int, int]:
    """``(batch_size, batches_per_epoch)`` for a data set of ``num_data`` rows.

    Raises:
        ValueError: ``num_minibatches`` exceeds the number of rows (a batch would be empty).
    """
    if config.num_minibatches is not None:
        if config.num_minibatches > num_data:
            raise ValueError(
                f"SVIConfig.num_minibatches={config.num_minibatches} exceeds the {num_data} "
                "training rows (each minibatch would be empty)"
            )
        batch_size = num_data // config.num_minibatches
    elif config.batch_size is not None:
        batch_size = min(config.batch_size, num_data)
    else:
        batch_size = num_data
    if config.drop_remainder:
        return batch_size, num_data // batch_size
    return batch_size, math.ceil(num_data / batch_size)


def _make_elbo(policy: PyroMLPPolicy, config: SVIConfig) -> Trace_ELBO:
    elbo_class = TraceMeanField_ELBO if config.analytic_kl else Trace_ELBO
    return elbo_class(
        num_particles=config.num_particles,
        vectorize_particles=config.num_particles > 1,
        max_plate_nesting=policy.model.max_plate_nesting,
    )


def minibatch_elbo_loss(
    policy: PyroMLPPolicy,
    inputs: Tensor,
    targets: Tensor,
    *,
    num_data: int,
    subsample: Tensor | None = None,
    config: SVIConfig | None = None,
) -> Tensor:
    """The differentiable negative-ELBO estimate of one step, in normalised units, by Pyro.

    ``inputs`` / ``targets`` are the (already normalised) minibatch rows, ``subsample`` their
    indices in a data set of ``num_data`` rows: the likelihood is scaled by ``num_data / B`` and
    the KL term counted once. This is Pyro's ``differentiable_loss``: the loss :func:`fit_svi`
    minimises each step with ``loss="pyro"``, and the reference :func:`fused_elbo_loss` (the
    ``loss="fused"`` path) is tested against. ``config.loss`` is ignored here.
    """
    config = SVIConfig() if config is None else config
    return _make_elbo(policy, config).differentiable_loss(
        policy.model, policy.guide, inputs, targets, num_data=num_data, subsample=subsample
    )


class FusedELBOLoss:
    """The minibatch negative ELBO of :func:`minibatch_elbo_loss` as plain torch ops.

    No ``pyro.sample``, no tracing: the loss is an ordinary differentiable function of the
    policy's guide parameters (and learned noise), built for one policy, data set size and
    config, and called once per step. Written by hand because Pyro's per-step tracing costs more
    than the tensor work of these networks; the estimator is Pyro's, term for term:

    * mean-field guide (BBB, thakur2019): per particle one draw ``w = loc + softplus(rho) * eps``
      of every weight (`P x [M x] shape` for ``P = num_particles`` particles and ``M`` members),
      shared by all minibatch rows. ``analytic_kl``: ``KL(q || p)`` in closed form (counted once,
      whatever ``P``); otherwise ``mean_p [log q(w_p) - log p(w_p)]`` at the same draws. The
      ``eps`` come from torch's RNG site by site in the guide's order and shapes (``layers.0
      .weight``, ``layers.0.bias``, ...), as Pyro's ``Normal.rsample`` draws them.
    * point guide (MC-dropout): ``w = loc``, and the complexity term is ``-log p(w)``.
    * likelihood: ``-(N / B) mean_p sum log N(y | f_p(x), noise^2)``, summed over rows, members
      and outputs; dropout (if the model has it) through the model's own dropout modules, so
      the masks are drawn as the Pyro model draws them (one per particle, row and unit, in train
      mode).
    * the complexity term (KL or ``log q - log p``) times the model's ``complexity_weight``, as
      ``poutine.scale`` applies it on the Pyro path.

    Args:
        policy: a BBB, MC-dropout or thakur2019 policy (a :class:`~models.pyro_policy.PyroMLPPolicy`
            whose guide is a :class:`~models.bnn.MeanFieldNormalGuide` or
            :class:`~models.bnn.PointGuide`).
        num_data: `N`, the number of rows of the whole data set.
        config: the :class:`SVIConfig` (``num_particles`` and ``analytic_kl`` are used).

    Calling it with normalised `B x D` inputs and `B x A` targets returns ``(loss, output)``:
    the scalar loss and the noiseless network output, `[P x] [M x] B x A` (the shape Pyro's
    model returns).
    """

    def __init__(self, policy: PyroMLPPolicy, *, num_data: int, config: SVIConfig) -> None:
        guide, model = policy.guide, policy.model
        if not isinstance(guide, MeanFieldNormalGuide | PointGuide):
            raise TypeError(
                "FusedELBOLoss: the guide must be a MeanFieldNormalGuide or PointGuide, got "
                f"{type(guide).__name__} (use SVIConfig(loss='pyro'))"
            )
        check_int("FusedELBOLoss", "num_data", num_data, minimum=1)
        self._model = model
        self._mean_field = isinstance(guide, MeanFieldNormalGuide)
        self._num_particles = config.num_particles
        self._analytic_kl = config.analytic_kl
        self._num_data = num_data
        self._complexity_weight = model.complexity_weight
        self._activation_ = IN_PLACE_ACTIVATIONS.get(
            model.activation, ACTIVATIONS[model.activation]
        )
        # Sites in the guide's (and Pyro's) order: layers.0.weight, layers.0.bias, ...
        self._locs = [
            p for pair in zip(guide.weight_loc, guide.bias_loc, strict=True) for p in pair
        ]
        self._rhos = (
            [p for pair in zip(guide.weight_rho, guide.bias_rho, strict=True) for p in pair]
            if self._mean_field
            else []
        )
        self._shapes = [p.shape for p in self._locs]
        self._numels = [p.numel() for p in self._locs]
        # The particle dimension exists only for P > 1, as in Pyro's vectorised ELBO.
        self._particle_shape = (config.num_particles,) if config.num_particles > 1 else ()
        # The prior of each site, N(0, prior_scale^2) per entry (read once: fixed by the config).
        prior_scales = [
            float(layer.prior_scale) for layer in model.layers for _ in ("weight", "bias")
        ]
        total = sum(self._numels)
        sum_log_prior_scale = sum(
            n * math.log(scale) for n, scale in zip(self._numels, prior_scales, strict=True)
        )
        if len(set(prior_scales)) == 1:
            self._inv_prior_var: float | Tensor = prior_scales[0] ** -2
        else:
            self._inv_prior_var = torch.cat(
                [
                    torch.full((n,), scale**-2, dtype=policy.dtype)
                    for n, scale in zip(self._numels, prior_scales, strict=True)
                ]
            )
        # Constants of the complexity terms (they make the loss value equal Pyro's, not only its
        # gradient): KL = sum [log(sigma_p / s) + (s^2 + mu^2) / (2 sigma_p^2) - 1/2];
        # log q - log p = sum [log(sigma_p / s) + w^2 / (2 sigma_p^2) - eps^2 / 2];
        # -log p(w) = sum [w^2 / (2 sigma_p^2) + log sigma_p + log(2 pi) / 2].
        self._sum_log_prior_scale = sum_log_prior_scale
        self._kl_constant = sum_log_prior_scale - 0.5 * total
        self._neg_log_prior_constant = sum_log_prior_scale + 0.5 * total * _LOG_2PI

    @property
    def num_sites(self) -> int:
        """Latent sites (a weight and a bias per layer)."""
        return len(self._locs)

    def draw_noise(self) -> list[Tensor]:
        """Standard normals for one step, per site `[P x] [M x] shape`, from torch's RNG.

        Site by site in the guide's order, each as one contiguous block of the size Pyro's
        ``Normal.rsample`` draws (its shape has extra size-1 plate slots, which do not change
        the values), so a seeded step draws the very numbers the Pyro path draws.
        """
        if not self._mean_field:
            raise ValueError("FusedELBOLoss.draw_noise: a point guide draws no weight noise")
        dtype = self._locs[0].dtype
        return [
            torch.empty((*self._particle_shape, *shape), dtype=dtype).normal_()
            for shape in self._shapes
        ]

    def _check_noise(self, noise: Sequence[Tensor]) -> list[Tensor]:
        if not self._mean_field:
            raise ValueError("FusedELBOLoss: noise was given but a point guide takes none")
        if len(noise) != self.num_sites:
            raise ValueError(
                f"FusedELBOLoss: noise must have one tensor per site ({self.num_sites}), got "
                f"{len(noise)}"
            )
        checked = []
        for i, (eps, shape) in enumerate(zip(noise, self._shapes, strict=True)):
            expected = (*self._particle_shape, *shape)
            if not isinstance(eps, Tensor) or tuple(eps.shape) != expected:
                got = tuple(eps.shape) if isinstance(eps, Tensor) else type(eps).__name__
                raise ValueError(f"FusedELBOLoss: noise[{i}] must have shape {expected}, got {got}")
            if eps.dtype != self._locs[i].dtype:
                raise ValueError(
                    f"FusedELBOLoss: noise[{i}] must be {self._locs[i].dtype}, got {eps.dtype}"
                )
            checked.append(eps)
        return checked

    def __call__(
        self, inputs: Tensor, targets: Tensor, *, noise: Sequence[Tensor] | None = None
    ) -> tuple[Tensor, Tensor]:
        """``(loss, output)`` for one minibatch of normalised rows.

        Args:
            inputs: `B x D` normalised inputs.
            targets: `B x A` normalised targets.
            noise: the standard normals of the weight draws, per site `[P x] [M x] shape` (mean
                field only); ``None`` draws them (:meth:`draw_noise`).
        """
        num_particles = self._num_particles
        if self._mean_field:
            eps = self.draw_noise() if noise is None else self._check_noise(noise)
            # One flat vector of every site's parameters, so the softplus, the draw and the
            # complexity term are a handful of ops whatever the depth (autograd's per-op cost
            # dominates at these sizes).
            loc = torch.cat([p.reshape(-1) for p in self._locs])
            rho = torch.cat([p.reshape(-1) for p in self._rhos])
            scale = F.softplus(rho)
            lead = self._particle_shape
            eps_flat = torch.cat([e.reshape(*lead, -1) for e in eps], dim=-1)
            w_flat = torch.addcmul(loc, scale, eps_flat)
            values = [
                part.view(*lead, *shape)
                for part, shape in zip(
                    w_flat.split(self._numels, dim=-1), self._shapes, strict=True
                )
            ]
            sum_log_scale = scale.log().sum()
            if self._analytic_kl:
                complexity = (
                    self._prior_quadratic(scale, 0.5)
                    + self._prior_quadratic(loc, 0.5)
                    - sum_log_scale
                    + self._kl_constant
                )
            else:
                # eps needs no gradient: its term is a constant of the step.
                eps_square = float(torch.dot(eps_flat.reshape(-1), eps_flat.reshape(-1)))
                complexity = (
                    self._prior_quadratic(w_flat, 0.5 / num_particles)
                    - sum_log_scale
                    + (self._sum_log_prior_scale - 0.5 * eps_square / num_particles)
                )
            output, particles_in_output = self._forward(inputs, values, expand_particles=False)
        else:
            if noise is not None:
                self._check_noise(noise)
            loc = torch.cat([p.reshape(-1) for p in self._locs])
            complexity = self._prior_quadratic(loc, 0.5) + self._neg_log_prior_constant
            output, particles_in_output = self._forward(
                inputs, self._locs, expand_particles=num_particles > 1
            )
        if self._complexity_weight != 1.0:
            complexity = complexity * self._complexity_weight
        log_noise = self._model.log_noise_scale
        # -sum log N(y | f, sigma^2) over every particle, member, row and output, times N / B for
        # the subsampled data plate, averaged over particles (a point guide without dropout
        # computes one output for all of its identical particles).
        lik_scale = self._num_data / inputs.shape[-2] / particles_in_output
        residual = ((targets - output) * torch.exp(-log_noise)).reshape(-1)
        num_rows = output.numel() // output.shape[-1]
        neg_log_lik = (
            torch.dot(residual, residual) * (0.5 * lik_scale)
            + log_noise.sum() * (num_rows * lik_scale)
            + lik_scale * num_rows * 0.5 * output.shape[-1] * _LOG_2PI
        )
        return complexity + neg_log_lik, output

    def _prior_quadratic(self, x: Tensor, coefficient: float) -> Tensor:
        """``coefficient * sum x^2 / prior_scale^2`` for flat parameters `[P x] total`."""
        if isinstance(self._inv_prior_var, float):
            flat = x.reshape(-1)
            return torch.dot(flat, flat) * (coefficient * self._inv_prior_var)
        return (x * x * self._inv_prior_var).sum() * coefficient

    def _forward(
        self, x: Tensor, values: Sequence[Tensor], *, expand_particles: bool
    ) -> tuple[Tensor, int]:
        """The network on `B x D` rows for stacked weights; returns the output and its number
        of particles.

        Stacked weight sets (particles, members: `L = prod(lead)`) keep the hidden units as one
        `L x B x H` batch; the output gets the ``lead`` dims back at the end.
        """
        particles = 1 if expand_particles else self._num_particles
        dropouts = self._model.dropouts
        lead = values[0].shape[:-2]
        num_layers = len(values) // 2
        h = x
        for i in range(num_layers):
            h = _affine(h, values[2 * i], values[2 * i + 1])
            if i < num_layers - 1:
                # In place on the fresh affine output (its backward needs only its inputs): one
                # large allocation less per layer, which matters at thakur2019's 25 x 1000 x 90
                # (``python -m benchmarks.bench_training --baseline-rev REV`` measures a change).
                h = self._activation_(h)
                if expand_particles and i == 0:
                    # A point guide's particles share the weights: compute the first layer once,
                    # then give every particle its own dropout masks (Pyro's P copies).
                    h = h.expand(self._num_particles, *h.shape)
                    particles = self._num_particles
                if len(dropouts) > 0:
                    h = dropouts[i](h)
        if len(lead) > 1 and h.dim() == 3:
            h = h.view(*lead, *h.shape[-2:])
        return h, particles


_LOG_2PI = math.log(2.0 * math.pi)


def _affine(h: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """``h @ W^T + b`` (a fresh tensor) for weights `[lead] x out x in` and rows `B x in` or
    `L x B x in` with ``L = prod(lead)``.

    Stacked weight sets (particles, members) go through one batched matmul, the rows of layer one
    shared by all of them as in the Pyro model's broadcasting; the result is `L x B x out`.
    """
    if weight.dim() == 2:
        if h.dim() == 2:
            return torch.addmm(bias, h, weight.t())
        return F.linear(h, weight, bias)
    num_sets = math.prod(weight.shape[:-2])
    if h.dim() == 2 or (h.dim() == 3 and h.shape[0] == num_sets):
        w = weight.reshape(num_sets, *weight.shape[-2:]).transpose(-1, -2)
        b = bias.reshape(num_sets, 1, bias.shape[-1])
        rows = h.expand(num_sets, *h.shape) if h.dim() == 2 else h
        return torch.baddbmm(b, rows, w)
    # Rows with more leading dims than the weights (a point guide's particles over members).
    return torch.matmul(h, weight.transpose(-1, -2)) + bias.unsqueeze(-2)


def fused_elbo_loss(
    policy: PyroMLPPolicy,
    inputs: Tensor,
    targets: Tensor,
    *,
    num_data: int,
    config: SVIConfig | None = None,
    noise: Sequence[Tensor] | None = None,
) -> Tensor:
    """The loss of :func:`minibatch_elbo_loss`, computed by :class:`FusedELBOLoss`.

    ``inputs`` / ``targets`` are the (already normalised) minibatch rows of a data set of
    ``num_data`` rows; the likelihood is scaled by ``num_data / B``. ``noise`` (optional) gives
    the weight draws' standard normals (:meth:`FusedELBOLoss.draw_noise`). With the same torch
    seed this equals ``minibatch_elbo_loss`` up to float rounding.
    """
    config = SVIConfig() if config is None else config
    loss, _ = FusedELBOLoss(policy, num_data=num_data, config=config)(inputs, targets, noise=noise)
    return loss


@fit.register(PyroMLPPolicy)
def fit_svi(
    policy: PyroMLPPolicy,
    inputs: Tensor,
    targets: Tensor,
    *,
    config: SVIConfig | None = None,
    seed: int = 0,
    progress: bool | None = None,
) -> FitResult:
    """Fit a Pyro MLP policy in place by SVI (``inference.fit`` dispatches here).

    Fits the policy's normalisers to the data, re-initialises its parameters from ``seed`` (or,
    with ``config.warm_start``, continues from the fitted ones), and runs Adam on the minibatch
    ELBO. Everything random (initialisation, shuffles, weight draws, dropout) is drawn from
    ``seed``; the global RNG is left as it was.

    Args:
        policy: a :class:`~models.pyro_policy.PyroMLPPolicy` (BBB, MC-dropout, thakur2019).
        inputs: `N x D` raw windows.
        targets: `N x A` raw actions.
        config: an :class:`SVIConfig` (``None``: :func:`default_svi_config`).
        seed: non-negative int.
        progress: show a progress bar (``None``: only for long fits on a terminal).

    Returns:
        :class:`~inference.fit.FitResult` with the per-step loss (negative ELBO per datum,
        normalised units) and details (batching, ELBO, loss path, warm start, snapshot, noise,
        steps per second).

    Raises:
        TypeError: ``config`` is not an :class:`SVIConfig`, or ``seed`` is not an integer.
        ValueError: bad data or settings, a negative seed, or ``warm_start`` on an unfitted
            policy.
        NonFiniteLossError: the loss became NaN or inf (the policy is then left unfitted).
    """
    config = default_svi_config(policy) if config is None else config
    if not isinstance(config, SVIConfig):
        raise TypeError(f"fit_svi: config must be an SVIConfig, got {type(config).__name__}")
    seed = check_seed(seed, f"fit({type(policy).__name__})")
    if config.warm_start and not policy.is_fitted:
        raise ValueError(
            f"fit_svi: warm_start=True continues from a fitted policy, but this "
            f"{type(policy).__name__} is not fitted; fit it once with warm_start=False"
        )
    x, y = check_training_data(
        inputs,
        targets,
        input_dim=policy.input_dim,
        action_dim=policy.action_dim,
        dtype=policy.dtype,
    )
    num_data = x.shape[0]
    batch_size, batches_per_epoch = resolve_batching(config, num_data)
    if config.num_steps is None:
        num_steps, num_epochs = config.num_epochs * batches_per_epoch, config.num_epochs
    else:
        num_steps = config.num_steps
        num_epochs = math.ceil(num_steps / batches_per_epoch)
    elbo = _make_elbo(policy, config)
    track_mse = config.snapshot == "best_minibatch_mse"

    with preserved_modes(policy), seeded(seed):
        z, t = policy.prepare_training_data(x, y)  # from here on the policy is not fitted
        if not config.warm_start:
            policy.reset_parameters()
        policy.train()
        torch.set_grad_enabled(True)
        params = [p for p in policy.parameters() if p.requires_grad]
        # The fused (single-kernel) Adam: the same update as the foreach one up to rounding, and
        # one kernel instead of a loop over these ~17 small tensors, where the per-tensor
        # overhead dominates (``python -m benchmarks.bench_training`` times the steps).
        optimizer = torch.optim.Adam(params, lr=config.learning_rate, fused=True)
        scheduler = None
        if config.final_learning_rate is not None:
            gamma = (config.final_learning_rate / config.learning_rate) ** (1.0 / num_steps)
            scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=gamma)
        step_loss = _make_step_loss(policy, config, elbo, num_data=num_data, track_mse=track_mse)
        monitor = LossMonitor(num_steps, f"SVI {type(policy).__name__}", progress=progress)
        best_mse, best_step, best_state = math.inf, -1, None
        mse_history: list[float] = []
        step = 0
        start = time.perf_counter()
        for _ in range(num_epochs):
            if batch_size < num_data:
                # One gather per epoch (index_select: cheaper than z[order]; compare them as STMT
                # in python -m timeit -s "import torch; z = torch.randn(20000, 43); o =
                # torch.randperm(20000)" "STMT"); each minibatch is then a contiguous slice.
                order = torch.randperm(num_data)
                z_epoch, t_epoch = z.index_select(0, order), t.index_select(0, order)
            else:
                order, z_epoch, t_epoch = None, z, t
            for batch in range(min(batches_per_epoch, num_steps - step)):
                rows = slice(batch * batch_size, (batch + 1) * batch_size)
                idx = None if order is None else order[rows]
                tb = t_epoch[rows]
                loss, f = step_loss(z_epoch[rows], tb, idx, step)
                # Checked before the update, so a NaN never reaches the parameters.
                monitor.update(loss.item() / num_data)
                if track_mse:
                    f = f.detach()
                    mse = float((f.reshape(-1, *tb.shape).mean(0) - tb).square().mean())
                    mse_history.append(mse)
                    if mse < best_mse:
                        # Keep the parameters that produced this MSE (before this update).
                        best_mse, best_step = mse, step
                        best_state = {
                            name: value.detach().clone()
                            for name, value in policy.state_dict().items()
                        }
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                if scheduler is not None:
                    scheduler.step()
                step += 1
        elapsed = time.perf_counter() - start
        if best_state is not None:
            policy.load_state_dict(best_state)

    details: dict[str, Any] = {
        "num_data": num_data,
        "batch_size": batch_size,
        "batches_per_epoch": batches_per_epoch,
        "num_epochs": num_epochs,
        # Passes over the data the steps amount to (fractional when num_steps cuts one short).
        "epochs_seen": num_steps / batches_per_epoch,
        "elbo": type(elbo).__name__,
        "loss": config.loss,
        "warm_start": config.warm_start,
        "num_particles": config.num_particles,
        "snapshot": config.snapshot,
        "steps_per_second": num_steps / elapsed if elapsed > 0 else math.inf,
        # The likelihood std per action dim, in normalised and in action units.
        "noise_scale": policy.model.noise_scale.detach().tolist(),
        "noise_std_action_units": (
            policy.model.noise_scale.detach() * policy.output_normalizer.scale
        ).tolist(),
    }
    if track_mse:
        details.update(best_step=best_step, best_minibatch_mse=best_mse)
    # The saved fit record (JSON); the per-step MSE history only goes into the FitResult.
    policy.fit_record = {"method": "svi", **details, "seed": seed}
    if track_mse:
        details["minibatch_mse"] = tuple(mse_history)
    return monitor.result("svi", **details)


def _make_step_loss(
    policy: PyroMLPPolicy,
    config: SVIConfig,
    elbo: Trace_ELBO,
    *,
    num_data: int,
    track_mse: bool,
) -> Callable[[Tensor, Tensor, Tensor | None, int], tuple[Tensor, Tensor | None]]:
    """One step's ``(loss, output)`` from ``(inputs, targets, row indices, step)``."""
    if config.loss == "fused":
        fused = FusedELBOLoss(policy, num_data=num_data, config=config)
        return lambda zb, tb, idx, step: fused(zb, tb)
    # With snapshots, trace the model to read its output (the step's minibatch prediction).
    model = poutine.trace(policy.model) if track_mse else policy.model

    def pyro_loss(zb: Tensor, tb: Tensor, idx: Tensor | None, step: int):
        # Validate distribution arguments once; later steps repeat the same shapes.
        with pyro.validation_enabled(step == 0):
            loss = elbo.differentiable_loss(
                model, policy.guide, zb, tb, num_data=num_data, subsample=idx
            )
        return loss, model.trace.nodes["_RETURN"]["value"] if track_mse else None

    return pyro_loss
