"""The bases of the policy modules.

:class:`PolicyModule` is what every policy module shares (the Pyro MLP policies of
``models.bnn`` too): the constructor checks, the dims, config and dtype, and the input and
output :class:`~models.normalization.Standardizer`.

:class:`StandardizedPolicy` adds what the policies fitted on standardised data with a fit record
(GPs, deep ensemble) share: ``prepare_training_data`` (what ``inference`` calls before fitting),
the "not fitted" check on ``fit_record``, and the common part of the saved config
(``models.io``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from models.io import config_from_dict, config_to_dict, dtype_from_name, dtype_to_name
from models.normalization import Standardizer
from models.validation import as_tensor_2d, check_policy_arguments, check_training_data

__all__ = ["PolicyModule", "StandardizedPolicy"]


class PolicyModule(nn.Module):
    """The checked constructor arguments and the standardisers every policy module holds.

    Subclasses set ``config_class`` (the family's frozen config dataclass).

    Args:
        input_dim: `D`, width of a raw input window.
        action_dim: `A`, number of action dimensions.
        config: the family's config (``None``: its defaults).
        dtype: ``torch.float32`` or ``torch.float64``.
    """

    kind: ClassVar[str]
    config_class: ClassVar[type]

    def __init__(self, *, input_dim: int, action_dim: int, config: Any, dtype: torch.dtype) -> None:
        config = check_policy_arguments(
            type(self).__name__,
            config=config,
            config_class=self.config_class,
            input_dim=input_dim,
            action_dim=action_dim,
            dtype=dtype,
        )
        super().__init__()
        self.input_dim = input_dim
        self.action_dim = action_dim
        self.config = config
        self._dtype = dtype
        self.input_normalizer = Standardizer(input_dim, dtype=dtype)
        self.output_normalizer = Standardizer(action_dim, dtype=dtype)

    @property
    def dtype(self) -> torch.dtype:
        """The policy's floating-point dtype (fixed at construction)."""
        return self._dtype


class StandardizedPolicy(PolicyModule):
    """A policy that standardises its inputs and targets inside and records its fit.

    Subclasses set ``config_class``, a frozen config dataclass with the boolean fields
    ``standardize_inputs`` and ``standardize_targets``; the fitting routine sets ``fit_record``
    (an empty record means "not fitted").

    Args:
        input_dim: `D`, width of a raw input window.
        action_dim: `A`, number of action dimensions.
        config: the family's config (``None``: its defaults).
        dtype: ``torch.float32`` or ``torch.float64``.
    """

    def __init__(self, *, input_dim: int, action_dim: int, config: Any, dtype: torch.dtype) -> None:
        super().__init__(input_dim=input_dim, action_dim=action_dim, config=config, dtype=dtype)
        self.fit_record: dict[str, Any] = {}

    def prepare_training_data(
        self, inputs: Tensor | Any, targets: Tensor | Any
    ) -> tuple[Tensor, Tensor]:
        """Validate raw training data, fit the normalisers and return standardised data.

        Returns:
            `N x D` standardised inputs and `N x A` standardised targets.
        """
        x, y = check_training_data(
            inputs, targets, input_dim=self.input_dim, action_dim=self.action_dim, dtype=self.dtype
        )
        if self.config.standardize_inputs:
            self.input_normalizer.fit(x)
        if self.config.standardize_targets:
            self.output_normalizer.fit(y)
        return self.input_normalizer.transform(x), self.output_normalizer.transform(y)

    def _standardized_inputs(self, inputs: Tensor | Any) -> Tensor:
        """`N x D` raw inputs, checked, in standardised units."""
        x = as_tensor_2d(inputs, width=self.input_dim, name="inputs", dtype=self.dtype)
        return self.input_normalizer.transform(x)

    def _check_fitted(self) -> None:
        if not self.fit_record:
            raise ValueError(
                f"{type(self).__name__} is not fitted: call inference.fit(policy, inputs, "
                "targets) first"
            )

    # -- save / load (models.io) ---------------------------------------------------------------

    def _base_config_dict(self) -> dict[str, Any]:
        """The saved config's common part: dims, dtype, the config (``"model"``), fit record."""
        return {
            "input_dim": self.input_dim,
            "action_dim": self.action_dim,
            "dtype": dtype_to_name(self.dtype),
            "model": config_to_dict(self.config),
            "fit_record": self.fit_record,
        }

    @classmethod
    def _from_base_config_dict(cls, config: dict[str, Any]) -> Any:
        """An unfitted policy with the saved structure and fit record (what
        :meth:`_base_config_dict` wrote); a subclass restores its own tensor shapes."""
        policy = cls(
            input_dim=config["input_dim"],
            action_dim=config["action_dim"],
            config=config_from_dict(cls.config_class, config["model"]),
            dtype=dtype_from_name(config["dtype"]),
        )
        policy.fit_record = dict(config.get("fit_record") or {})
        return policy
