"""The base class of every policy family: :class:`Policy`.

Every family (BBB, MC-dropout, thakur2019, the exact and sparse GPs, the deep ensemble) is a
:class:`Policy`, and shares through it:

* the checked constructor arguments (dims, config, dtype) and the input and output
  :class:`~models.normalization.Standardizer` (callers pass raw windows, the policy standardises
  inside);
* one fitted flag: the fit record (``fit_record``, set by the routine in ``inference`` that fitted
  the policy; empty means not fitted), with one not-fitted error;
* :meth:`Policy.prepare_training_data`, what every fitting routine calls first;
* one saved layout (what ``models.io`` writes under ``"config"``, in its format version):
  ``input_dim``, ``action_dim``, ``dtype``, ``model`` (the family's config dataclass),
  ``fit_record``, and the sizes a family's tensors need before its weights can be loaded
  (:attr:`Policy.saved_sizes`).
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from checks import check_int
from models.io import config_from_dict, config_to_dict, dtype_from_name, dtype_to_name
from models.normalization import Standardizer
from models.validation import as_tensor_2d, check_policy_arguments, check_training_data

__all__ = ["NotFittedError", "Policy"]


class NotFittedError(ValueError):
    """A policy was asked to predict (or to build a controller) before it was fitted."""


class Policy(nn.Module):
    """The base class of every policy family.

    A subclass sets ``config_class`` (its frozen config dataclass), registers itself with
    :func:`models.io.register_policy_kind`, and, if its tensor shapes depend on more than the
    config (a GP's training set, its inducing points), names those sizes in ``saved_sizes`` and
    implements :meth:`_saved_size_values` / :meth:`_restore_sizes`. A config with the boolean
    fields ``standardize_inputs`` / ``standardize_targets`` can switch either standardisation
    off; without them both are on.

    Args:
        input_dim: `D`, width of a raw input window.
        action_dim: `A`, number of action dimensions.
        config: the family's config (``None``: its defaults).
        dtype: ``torch.float32`` or ``torch.float64``.

    Attributes:
        fit_record: what the fit did (JSON-ready: method, settings, seed, final loss, ...), set
            by the fitting routine; empty until the policy is fitted, and emptied when a fit
            starts (:meth:`prepare_training_data`).
    """

    kind: ClassVar[str]
    config_class: ClassVar[type]
    #: Sizes (non-negative ints) saved beside the config that the state's shapes depend on.
    saved_sizes: ClassVar[tuple[str, ...]] = ()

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
        self.fit_record: dict[str, Any] = {}

    @property
    def dtype(self) -> torch.dtype:
        """The policy's floating-point dtype (fixed at construction)."""
        return self._dtype

    @property
    def is_fitted(self) -> bool:
        """Whether a fitting routine has fitted the policy (its fit record is not empty)."""
        return bool(self.fit_record)

    def extra_repr(self) -> str:
        return f"input_dim={self.input_dim}, action_dim={self.action_dim}, config={self.config}"

    def prepare_training_data(
        self, inputs: Tensor | Any, targets: Tensor | Any
    ) -> tuple[Tensor, Tensor]:
        """Validate raw training data, fit the normalisers and return standardised data.

        The policy counts as not fitted from here until the routine sets ``fit_record``, so a
        fit that fails leaves it unfitted.

        Returns:
            `N x D` standardised inputs and `N x A` standardised targets.
        """
        x, y = check_training_data(
            inputs, targets, input_dim=self.input_dim, action_dim=self.action_dim, dtype=self.dtype
        )
        self.fit_record = {}
        if getattr(self.config, "standardize_inputs", True):
            self.input_normalizer.fit(x)
        if getattr(self.config, "standardize_targets", True):
            self.output_normalizer.fit(y)
        return self.input_normalizer.transform(x), self.output_normalizer.transform(y)

    def _standardized_inputs(self, inputs: Tensor | Any) -> Tensor:
        """`N x D` raw inputs, checked, in standardised units."""
        x = as_tensor_2d(inputs, width=self.input_dim, name="inputs", dtype=self.dtype)
        return self.input_normalizer.transform(x)

    def _check_fitted(self) -> None:
        if not self.fit_record:
            raise NotFittedError(
                f"{type(self).__name__} is not fitted: call inference.fit(policy, inputs, "
                "targets) first"
            )

    # -- save / load (models.io) ---------------------------------------------------------------

    def config_dict(self) -> dict[str, Any]:
        """The saved layout: dims, dtype, the config (``"model"``), the fit record and sizes."""
        return {
            "input_dim": self.input_dim,
            "action_dim": self.action_dim,
            "dtype": dtype_to_name(self.dtype),
            "model": config_to_dict(self.config),
            "fit_record": self.fit_record,
            **self._saved_size_values(),
        }

    @classmethod
    def from_config_dict(cls, config: dict[str, Any]) -> Policy:
        """A policy with the saved structure, sizes and fit record, its weights still to load
        (what :meth:`config_dict` wrote; ``models.io.load_policy`` refuses keys it did not).

        Raises:
            KeyError: a key of the layout is missing.
            TypeError: a dim or size is not an integer, or the fit record is not an object.
            ValueError: a dim is < 1 or a size < 0, or the config's own validation fails.
        """
        owner = f"{cls.__name__} saved config"
        fit_record = config["fit_record"]
        if not isinstance(fit_record, dict):
            raise TypeError(f"{owner}: fit_record must be an object, got {fit_record!r}")
        policy = cls(
            input_dim=config["input_dim"],
            action_dim=config["action_dim"],
            config=config_from_dict(cls.config_class, config["model"]),
            dtype=dtype_from_name(config["dtype"]),
        )
        sizes = {name: check_int(owner, name, config[name], minimum=0) for name in cls.saved_sizes}
        if sizes:
            policy._restore_sizes(**sizes)
        policy.fit_record = dict(fit_record)
        return policy

    def _saved_size_values(self) -> dict[str, int]:
        """The current value of every name in :attr:`saved_sizes`."""
        return {}

    def _restore_sizes(self, **sizes: int) -> None:
        """Give the state the shapes the saved sizes describe (before its weights load)."""
        raise NotImplementedError(f"{type(self).__name__} saves sizes but cannot restore them")
