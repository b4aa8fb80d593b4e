"""Training a deep ensemble: all `K` members in one batched computation, each independently.

Each member minimises its own mean Gaussian negative log likelihood on its own minibatches, drawn
from its own seeded data order (and, optionally, its own bootstrap resample). The loss handed to
autograd is the *sum* over members of the per-member mean NLLs, so each member's gradient is
exactly its own loss's gradient; Adam is elementwise, so the batched run trains every member as
if it were trained alone (up to floating-point summation order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from checks import check_bool, check_int, check_number, check_positive, check_seed
from inference.fit import FitResult, LossMonitor, fit
from models.ensemble import DeepEnsemblePolicy, member_generator

__all__ = ["DeepEnsembleFitConfig", "fit_deep_ensemble"]


@dataclass(frozen=True, kw_only=True)
class DeepEnsembleFitConfig:
    """Training settings for :class:`~models.ensemble.DeepEnsemblePolicy`."""

    num_steps: int = 2000
    """Adam steps; each step gives every member one minibatch of its own."""

    batch_size: int = 128
    """Rows per member per step (capped at `N`). Each member's epoch is a fresh seeded
    permutation; its last incomplete batch is dropped (the next epoch reshuffles)."""

    learning_rate: float = 1e-3
    """Adam step size."""

    weight_decay: float = 0.0
    """L2 penalty coefficient (Adam's ``weight_decay``), per member."""

    bootstrap: bool = False
    """Train member `k` on its own seeded bootstrap resample of the data (sampling with
    replacement, `N` rows). Lakshminarayanan et al. found random initialisation and shuffling
    enough, and bootstrapping slightly worse, hence off."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_int(owner, "num_steps", self.num_steps, minimum=1)
        check_int(owner, "batch_size", self.batch_size, minimum=1)
        check_positive(owner, "learning_rate", self.learning_rate)
        check_number(owner, "weight_decay", self.weight_decay, minimum=0.0)
        check_bool(owner, "bootstrap", self.bootstrap)


def gaussian_nll(mean: Tensor, variance: Tensor, target: Tensor) -> Tensor:
    """Per-member mean Gaussian NLL (summed over action dims, constant included).

    Args:
        mean, variance, target: `K x B x A`.

    Returns:
        `K` losses.
    """
    nll = 0.5 * ((target - mean).square() / variance + variance.log() + math.log(2 * math.pi))
    return nll.sum(-1).mean(-1)


@fit.register
def fit_deep_ensemble(
    policy: DeepEnsemblePolicy,
    inputs: Tensor | np.ndarray,
    targets: Tensor | np.ndarray,
    *,
    config: DeepEnsembleFitConfig | None = None,
    seed: int = 0,
    progress: bool | None = None,
) -> FitResult:
    """Fit a :class:`DeepEnsemblePolicy` in place (normalisers, then all members at once).

    Args:
        policy: the ensemble; its weights are re-initialised from ``seed``.
        inputs: `N x D` raw inputs.
        targets: `N x A` raw targets.
        config: :class:`DeepEnsembleFitConfig` (``None``: defaults).
        seed: seeds every member's initialisation, data order and bootstrap resample.
        progress: progress bar (see :class:`LossMonitor`).

    Returns:
        A :class:`FitResult`; ``losses`` are the mean over members of the per-member minibatch
        NLL per row (standardised units); ``details`` hold each member's final loss.
    """
    seed = check_seed(seed, "fit(DeepEnsemblePolicy)")
    if config is None:
        config = DeepEnsembleFitConfig()
    elif not isinstance(config, DeepEnsembleFitConfig):
        raise TypeError(
            f"fit(DeepEnsemblePolicy): config must be a DeepEnsembleFitConfig, got "
            f"{type(config).__name__}"
        )
    x, y = policy.prepare_training_data(inputs, targets)
    n = x.shape[0]
    k = policy.num_members
    network = policy.network
    network.reset_parameters(seed)
    generators = [member_generator(seed, m, 1) for m in range(k)]
    if config.bootstrap:
        rows = torch.stack([torch.randint(n, (n,), generator=g) for g in generators])
    else:
        rows = torch.arange(n).expand(k, n)
    batch = min(config.batch_size, n)
    # The fused kernel updates all stacked tensors in one call instead of a loop over them,
    # whose per-tensor overhead dominates a step of networks this small on CPU.
    optimizer = torch.optim.Adam(
        network.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay, fused=True
    )
    monitor = LossMonitor(config.num_steps, "deep ensemble", progress=progress)
    order, position = rows, n
    member_losses = torch.zeros(k)
    was_training = network.training
    network.train()
    try:
        for _ in range(config.num_steps):
            if position + batch > n:
                perms = torch.stack([torch.randperm(n, generator=g) for g in generators])
                order, position = rows.gather(1, perms), 0
            idx = order[:, position : position + batch]  # K x B
            position += batch
            mean, variance = network(x[idx])
            losses = gaussian_nll(mean, variance, y[idx])
            optimizer.zero_grad(set_to_none=True)
            losses.sum().backward()
            optimizer.step()
            member_losses = losses.detach()
            monitor.update(member_losses.mean().item())
    finally:
        network.train(was_training)
    record: dict[str, Any] = {
        "num_members": k,
        "num_train_points": n,
        "batch_size": batch,
        "num_epochs": config.num_steps * batch / n,
        "bootstrap": config.bootstrap,
        "member_final_losses": member_losses.double().tolist(),
        "seed": seed,
    }
    policy.fit_record = {"method": "deep-ensemble-nll", **record}
    return monitor.result("deep-ensemble-nll", **record)
