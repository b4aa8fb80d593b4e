"""Gaussian-process policies: an exact GP and a sparse variational GP, one GP per action dim.

Both are GPyTorch models in the *batch-independent multi-output* idiom (``models.gp.modules``) on
inputs and targets standardised inside the policy, so the hyperparameters live in standardised
units and every returned quantity is in action units (``models.gp.base`` says how). The modules:

* ``config``: :class:`ExactGPConfig`, :class:`SparseGPConfig` (the structure; training settings
  are ``inference.gp``'s);
* ``linear_algebra``: :func:`gp_solver_settings` pins the Cholesky / CG choice in fitting and
  prediction, :func:`record_linear_algebra` records which routines ran;
* ``modules``: the batched GPyTorch models;
* ``base``: :class:`~models.gp.base.GPPolicy`, what both policies share (prediction,
  hyperparameters, the predictive in action units);
* ``controller``: the base of the control-loop predictors;
* ``exact``: :class:`ExactGPPolicy` and :class:`ExactGPController`;
* ``sparse``: :class:`SparseGPPolicy` and :class:`SparseGPController`.
"""

from models.gp.config import ExactGPConfig, SparseGPConfig
from models.gp.exact import ExactGPController, ExactGPPolicy
from models.gp.linear_algebra import LinearAlgebraRecord, gp_solver_settings, record_linear_algebra
from models.gp.sparse import SparseGPController, SparseGPPolicy

__all__ = [
    "ExactGPConfig",
    "ExactGPController",
    "ExactGPPolicy",
    "LinearAlgebraRecord",
    "SparseGPConfig",
    "SparseGPController",
    "SparseGPPolicy",
    "gp_solver_settings",
    "record_linear_algebra",
]
