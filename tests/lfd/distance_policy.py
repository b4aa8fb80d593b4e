"""A cheap deterministic policy for testing the learner loop (not a Bayesian model).

Mean: ridge regression of actions on windows. Uncertainty: the distance of a query window to its
nearest training window (in standardised units), so it is low on the training data and grows off
it, which is all the gate needs. Fitting it takes milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from checks import check_num_samples
from inference.fit import FitResult, fit
from models.predictive import PredictiveDistribution
from models.validation import as_tensor_2d, check_training_data


@dataclass
class DistancePolicy:
    input_dim: int
    action_dim: int
    scale: float = 1e-3

    def _predict(self, inputs) -> PredictiveDistribution:
        x = as_tensor_2d(inputs, width=self.input_dim, name="inputs", dtype=torch.float64)
        z = (x.numpy() - self.loc) / self.spread
        mean = np.c_[z, np.ones(len(z))] @ self.coef
        distance = np.sqrt(((z[:, None, :] - self.data[None]) ** 2).sum(-1)).min(1)
        std = np.repeat((self.scale * (1e-3 + distance))[:, None], self.action_dim, axis=1)
        return PredictiveDistribution(
            mean=torch.from_numpy(mean),
            std=torch.from_numpy(std),
            epistemic_std=torch.from_numpy(std),
        )

    def predict(self, inputs, *, num_samples: int, seed: int | None = None):
        check_num_samples(num_samples)
        pd = self._predict(inputs)
        samples = pd.mean.expand(num_samples, *pd.mean.shape).clone()
        return PredictiveDistribution(
            mean=pd.mean, std=pd.std, samples=samples, epistemic_std=pd.epistemic_std
        )

    def controller(self, *, num_samples: int, seed: int):
        check_num_samples(num_samples)
        policy = self

        class _Controller:
            def __init__(self) -> None:
                self.num_samples = num_samples

            def __call__(self, inputs):
                return policy._predict(inputs)

        return _Controller()


@fit.register
def _fit_distance_policy(
    policy: DistancePolicy, inputs, targets, *, config=None, seed: int = 0, progress=None
) -> FitResult:
    x, y = check_training_data(
        inputs,
        targets,
        input_dim=policy.input_dim,
        action_dim=policy.action_dim,
        dtype=torch.float64,
    )
    x, y = x.numpy(), y.numpy()
    policy.loc, policy.spread = x.mean(0), x.std(0) + 1e-9
    z = (x - policy.loc) / policy.spread
    design = np.c_[z, np.ones(len(z))]
    policy.coef = np.linalg.solve(design.T @ design + 1e-6 * np.eye(design.shape[1]), design.T @ y)
    policy.data = z
    return FitResult(method="ridge", num_steps=1, losses=(0.0,), wall_time_s=0.0)
