"""Gaussian-process policies: an exact GP and a sparse variational GP, one GP per action dim.

Both are GPyTorch models in the *batch-independent multi-output* idiom: the `A` action dimensions
are a batch of `A` independent GPs sharing the inputs, each with its own ARD kernel, mean and
Gaussian noise. Inputs and targets are standardised inside the policy (:class:`Standardizer`), so
the hyperparameters live in standardised units and every returned quantity is in action units
(means shifted and scaled, variances scaled by the output scale *squared*; the original code scaled
variances by the scale itself, see the facts file section 9 B2).

The predictive distribution of a GP policy:

* ``mean``: the posterior mean of the latent function ``f``;
* ``epistemic_std``: the posterior std of ``f`` (no noise);
* ``std``: ``sqrt(var f + noise variance)``, the std of a new observation ``y``;
* ``samples``: draws of ``y`` (noise included) from each row's *marginal* Gaussian, independently
  across rows and action dims. Row-joint draws of ``f`` are not needed for a control loop, which
  only ever looks at one time step at a time.

GPyTorch silently switches from Cholesky to conjugate gradients / Lanczos above 800 points
(``gpytorch.settings.max_cholesky_size``; gpytorch #1757, botorch #1211). Here the solver is a
config field, applied with :func:`gp_solver_settings` in fitting *and* prediction, and
:func:`record_linear_algebra` records which routines actually ran.
"""

from __future__ import annotations

import logging
import math
import re
import sys
from collections import Counter
from collections.abc import Iterator
from contextlib import AbstractContextManager, ExitStack, contextmanager
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import gpytorch
import torch
from linear_operator.utils.cholesky import psd_safe_cholesky
from torch import Tensor

from checks import check_num_samples, check_seed
from models.io import register_policy_kind
from models.policy import Policy
from models.predictive import PredictiveDistribution
from models.validation import as_tensor_2d, preserved_modes, seeded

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

KernelName = Literal["rbf", "matern12", "matern32", "matern52"]
SolverName = Literal["cholesky", "cg"]

_KERNELS = ("rbf", "matern12", "matern32", "matern52")
_MATERN_NU = {"matern12": 0.5, "matern32": 1.5, "matern52": 2.5}


# --------------------------------------------------------------------------------------------
# Configs


def _check_positive(owner: str, name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ValueError(f"{owner}: {name} must be a positive number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{owner}: {name} must be finite, got {value!r}")


def _check_int(owner: str, name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{owner}: {name} must be an integer >= {minimum}, got {value!r}")


def _check_choice(owner: str, name: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{owner}: {name} must be one of {choices}, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class _GPStructureConfig:
    """Fields shared by the exact and the sparse GP (see the subclasses' docstrings)."""

    kernel: KernelName = "rbf"
    """Stationary ARD kernel inside a ScaleKernel: ``"rbf"`` or Matern ``"matern12"``,
    ``"matern32"``, ``"matern52"``."""

    mean: Literal["constant", "zero"] = "constant"
    """Prior mean per output: a learned constant, or zero (the original GPflow code's choice)."""

    initial_lengthscale: float | tuple[float, ...] | None = None
    """Initial ARD lengthscale(s) in standardised input units: one value for every input dim, or
    one per input dim. ``None`` uses ``sqrt(D)`` (the dimension-scaled rule of Hvarfner et al.
    2024): with z-scored inputs, squared distances grow like ``D``, so this keeps a typical pair
    of training points at a correlation of about ``exp(-1)``. The original code started at 0.01,
    which makes the kernel matrix nearly diagonal (white noise) and L-BFGS stall."""

    initial_outputscale: float = 1.0
    """Initial signal variance per output (standardised targets have unit variance)."""

    initial_noise_variance: float = 0.01
    """Initial observation-noise variance per output, in standardised target units (a noise std
    of 10 % of the target's spread)."""

    noise_variance_floor: float = 1e-4
    """Lower bound of the noise variance (a GPyTorch ``GreaterThan`` constraint; 1e-4 is
    GPyTorch's default). It bounds the kernel matrix's condition number; expert demonstrations
    can be nearly noiseless, so lowering it (float64 only) is reasonable."""

    standardize_inputs: bool = True
    """z-score the inputs with the training set's statistics (off: hyperparameters are in raw
    input units)."""

    standardize_targets: bool = True
    """z-score the targets with the training set's statistics (off: raw action units)."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        _check_choice(owner, "kernel", self.kernel, _KERNELS)
        _check_choice(owner, "mean", self.mean, ("constant", "zero"))
        ls = self.initial_lengthscale
        if ls is not None:
            values = (ls,) if isinstance(ls, (int, float)) and not isinstance(ls, bool) else ls
            if not isinstance(values, tuple) or not values:
                raise ValueError(
                    f"{owner}: initial_lengthscale must be a positive number, a non-empty tuple "
                    f"of them, or None, got {ls!r}"
                )
            for v in values:
                _check_positive(owner, "initial_lengthscale", v)
        _check_positive(owner, "initial_outputscale", self.initial_outputscale)
        _check_positive(owner, "initial_noise_variance", self.initial_noise_variance)
        _check_positive(owner, "noise_variance_floor", self.noise_variance_floor)
        if self.initial_noise_variance <= self.noise_variance_floor:
            raise ValueError(
                f"{owner}: initial_noise_variance ({self.initial_noise_variance}) must exceed "
                f"noise_variance_floor ({self.noise_variance_floor})"
            )
        for name in ("standardize_inputs", "standardize_targets"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{owner}: {name} must be a bool, got {getattr(self, name)!r}")


@dataclass(frozen=True, kw_only=True)
class ExactGPConfig(_GPStructureConfig):
    """Structure of an :class:`ExactGPPolicy` (the training settings are in ``inference.gp``).

    Besides the kernel, mean, initial hyperparameters and standardisation (fields shared with
    :class:`SparseGPConfig`), it pins the linear-algebra method used in fitting and prediction.
    """

    solver: SolverName = "cholesky"
    """``"cholesky"``: exact solves and log-determinants by Cholesky at every size
    (``max_cholesky_size`` is set to infinity). ``"cg"``: GPyTorch's iterative path at every size
    (``max_cholesky_size`` 0): preconditioned conjugate gradients for solves, stochastic Lanczos
    quadrature for the log-determinant; approximate, cheaper in memory for large ``N``."""

    cholesky_jitter: float | None = None
    """Diagonal jitter GPyTorch adds (and multiplies by 10, up to 3 tries) when a Cholesky fails;
    ``None``: GPyTorch's default for the dtype (1e-6 in float32, 1e-8 in float64). The value in
    force is recorded after fitting."""

    cg_tolerance: float = 1.0
    """CG residual tolerance while fitting (``"cg"`` only; GPyTorch's default, loose on purpose:
    the stochastic gradient is noisy anyway)."""

    eval_cg_tolerance: float = 1e-4
    """CG residual tolerance for predictions (``"cg"`` only). Tighter than GPyTorch's 0.01,
    because the control loop applies the predictive mean."""

    max_cg_iterations: int = 1000
    """Iteration cap of each CG solve (``"cg"`` only)."""

    num_trace_samples: int = 10
    """Random probe vectors for the stochastic log-determinant gradient (``"cg"`` only)."""

    max_preconditioner_size: int = 15
    """Rank of the pivoted-Cholesky preconditioner (``"cg"`` only; GPyTorch's default)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        owner = type(self).__name__
        _check_choice(owner, "solver", self.solver, ("cholesky", "cg"))
        if self.cholesky_jitter is not None:
            _check_positive(owner, "cholesky_jitter", self.cholesky_jitter)
        _check_positive(owner, "cg_tolerance", self.cg_tolerance)
        _check_positive(owner, "eval_cg_tolerance", self.eval_cg_tolerance)
        _check_int(owner, "max_cg_iterations", self.max_cg_iterations, 1)
        _check_int(owner, "num_trace_samples", self.num_trace_samples, 1)
        _check_int(owner, "max_preconditioner_size", self.max_preconditioner_size, 0)


@dataclass(frozen=True, kw_only=True)
class SparseGPConfig(_GPStructureConfig):
    """Structure of a :class:`SparseGPPolicy`: an SVGP (Hensman et al. 2013) per action dim.

    Besides the fields shared with :class:`ExactGPConfig`, it fixes the inducing points and the
    variational family. The inducing points are initialised when fitting (k-means or a random
    subset of the standardised inputs; see ``inference.gp.SparseGPFitConfig``).
    """

    num_inducing: int = 256
    """Inducing points per output `M` (capped at the number of training points when fitting)."""

    learn_inducing_locations: bool = True
    """Optimise the inducing-point locations together with the other parameters."""

    variational_distribution: Literal["cholesky", "mean_field"] = "cholesky"
    """``"cholesky"``: full-covariance Gaussian over the (whitened) inducing values;
    ``"mean_field"``: diagonal covariance (fewer parameters, tends to underestimate variance)."""

    jitter: float | None = None
    """Diagonal jitter added to the inducing-point kernel matrix (and to the latent variance, as
    GPyTorch's ``VariationalStrategy`` does); ``None``: GPyTorch's default (1e-4 in float32, 1e-6
    in float64)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        owner = type(self).__name__
        _check_int(owner, "num_inducing", self.num_inducing, 1)
        if not isinstance(self.learn_inducing_locations, bool):
            raise ValueError(f"{owner}: learn_inducing_locations must be a bool")
        _check_choice(
            owner,
            "variational_distribution",
            self.variational_distribution,
            ("cholesky", "mean_field"),
        )
        if self.jitter is not None:
            _check_positive(owner, "jitter", self.jitter)


# --------------------------------------------------------------------------------------------
# Solver settings and the record of what linear algebra ran


@contextmanager
def gp_solver_settings(
    solver: SolverName,
    *,
    cholesky_jitter: float | None = None,
    cg_tolerance: float = 1.0,
    eval_cg_tolerance: float = 1e-4,
    max_cg_iterations: int = 1000,
    num_trace_samples: int = 10,
    max_preconditioner_size: int = 15,
) -> Iterator[None]:
    """Pin GPyTorch's linear algebra to ``solver`` for the block (fitting and prediction alike).

    ``"cholesky"`` raises ``max_cholesky_size`` to infinity and turns every fast (iterative)
    computation off; ``"cg"`` sets ``max_cholesky_size`` to 0 and turns them on. Either way the
    predictive variance is exact for the chosen solver (``fast_pred_var`` off: no LOVE) and the
    log-determinant is computed in the forward pass (``skip_logdet_forward`` off).
    """
    settings = gpytorch.settings
    with ExitStack() as stack:
        if solver == "cholesky":
            stack.enter_context(settings.max_cholesky_size(sys.maxsize))
            stack.enter_context(
                settings.fast_computations(
                    covar_root_decomposition=False, log_prob=False, solves=False
                )
            )
        elif solver == "cg":
            stack.enter_context(settings.max_cholesky_size(0))
            stack.enter_context(
                settings.fast_computations(
                    covar_root_decomposition=True, log_prob=True, solves=True
                )
            )
            stack.enter_context(settings.cg_tolerance(cg_tolerance))
            stack.enter_context(settings.eval_cg_tolerance(eval_cg_tolerance))
            stack.enter_context(settings.max_cg_iterations(max_cg_iterations))
            stack.enter_context(settings.num_trace_samples(num_trace_samples))
            stack.enter_context(settings.max_preconditioner_size(max_preconditioner_size))
        else:
            raise ValueError(f"gp_solver_settings: unknown solver {solver!r}")
        if cholesky_jitter is not None:
            stack.enter_context(
                settings.cholesky_jitter(float_value=cholesky_jitter, double_value=cholesky_jitter)
            )
        stack.enter_context(settings.fast_pred_var(False))
        stack.enter_context(settings.skip_logdet_forward(False))
        # The "input matches the training data" warning fires on legitimate in-sample predictions.
        stack.enter_context(settings.debug(False))
        yield


@dataclass
class LinearAlgebraRecord:
    """Which GPyTorch linear-algebra routines ran inside :func:`record_linear_algebra`.

    Attributes:
        counts: routine (``"cholesky"``, ``"cg"``, ``"lanczos"``, ``"pivoted_cholesky"``, ...) ->
            number of calls.
        largest: routine -> largest matrix size `n` it ran on.
    """

    counts: Counter = field(default_factory=Counter)
    largest: dict[str, int] = field(default_factory=dict)

    @property
    def solver_used(self) -> str:
        """``"cg"`` if any CG solve ran, else ``"cholesky"`` if a Cholesky ran, else ``"none"``."""
        if self.counts.get("cg"):
            return "cg"
        if self.counts.get("cholesky"):
            return "cholesky"
        return "none"

    def as_dict(self) -> dict[str, Any]:
        return {"counts": dict(self.counts), "largest": dict(self.largest)}


_ROUTINE_PATTERNS = (
    ("Running Pivoted Cholesky", "pivoted_cholesky"),
    ("Running Cholesky", "cholesky"),
    ("Running CG", "cg"),
    ("Running Lanczos", "lanczos"),
    ("Running MINRES", "minres"),
    ("Running symeig", "symeig"),
    ("Running svd", "svd"),
    ("Running torch.linalg.eigvalsh", "eigvalsh"),
)
_SIZE = re.compile(r"torch\.Size\(\[([\d, ]*)\]\)")


class _RecordingFilter(logging.Filter):
    """Counts linear_operator's verbose messages and drops them (so nothing is printed)."""

    def __init__(self, record: LinearAlgebraRecord) -> None:
        super().__init__()
        self.record = record

    def filter(self, log_record: logging.LogRecord) -> bool:
        message = log_record.getMessage()
        for prefix, name in _ROUTINE_PATTERNS:
            if message.startswith(prefix):
                self.record.counts[name] += 1
                size = _SIZE.search(message)
                if size and size.group(1).strip():
                    dims = [int(d) for d in size.group(1).split(",") if d.strip()]
                    n = max(dims[-2:])
                    self.record.largest[name] = max(self.record.largest.get(name, 0), n)
                break
        return False


@contextmanager
def record_linear_algebra() -> Iterator[LinearAlgebraRecord]:
    """Record which expensive routines GPyTorch runs in the block, without printing them.

    It turns on ``gpytorch.settings.verbose_linalg`` and intercepts linear_operator's debug
    messages ("Running Cholesky on a matrix of size ...", "Running CG on ...") with a logging
    filter, so the record is of what actually ran, not of what was asked for.
    """
    record = LinearAlgebraRecord()
    logger = gpytorch.settings.verbose_linalg.logger
    recording = _RecordingFilter(record)
    logger.addFilter(recording)
    try:
        with gpytorch.settings.verbose_linalg(True):
            yield record
    finally:
        logger.removeFilter(recording)


# --------------------------------------------------------------------------------------------
# GPyTorch modules


def _make_kernel(kind: str, input_dim: int, batch_shape: torch.Size) -> gpytorch.kernels.Kernel:
    if kind == "rbf":
        base = gpytorch.kernels.RBFKernel(ard_num_dims=input_dim, batch_shape=batch_shape)
    else:
        base = gpytorch.kernels.MaternKernel(
            nu=_MATERN_NU[kind], ard_num_dims=input_dim, batch_shape=batch_shape
        )
    return gpytorch.kernels.ScaleKernel(base, batch_shape=batch_shape)


def _make_mean(kind: str, batch_shape: torch.Size) -> gpytorch.means.Mean:
    if kind == "zero":
        return gpytorch.means.ZeroMean(batch_shape=batch_shape)
    return gpytorch.means.ConstantMean(batch_shape=batch_shape)


class _BatchExactGPModel(gpytorch.models.ExactGP):
    """`A` independent exact GPs as one batch; train targets are `A x N`."""

    def __init__(self, config: ExactGPConfig, input_dim: int, action_dim: int) -> None:
        batch = torch.Size([action_dim])
        likelihood = gpytorch.likelihoods.GaussianLikelihood(
            batch_shape=batch,
            noise_constraint=gpytorch.constraints.GreaterThan(config.noise_variance_floor),
        )
        super().__init__(None, None, likelihood)
        self.mean_module = _make_mean(config.mean, batch)
        self.covar_module = _make_kernel(config.kernel, input_dim, batch)

    def forward(self, x: Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


class _BatchSVGPModel(gpytorch.models.ApproximateGP):
    """`A` independent SVGPs as one batch, each with its own `M` inducing points."""

    def __init__(self, config: SparseGPConfig, inducing_points: Tensor) -> None:
        action_dim, num_inducing, input_dim = inducing_points.shape
        batch = torch.Size([action_dim])
        if config.variational_distribution == "cholesky":
            distribution = gpytorch.variational.CholeskyVariationalDistribution(
                num_inducing, batch_shape=batch
            )
        else:
            distribution = gpytorch.variational.MeanFieldVariationalDistribution(
                num_inducing, batch_shape=batch
            )
        strategy = gpytorch.variational.VariationalStrategy(
            self,
            inducing_points,
            distribution,
            learn_inducing_locations=config.learn_inducing_locations,
            jitter_val=config.jitter,
        )
        super().__init__(strategy)
        self.mean_module = _make_mean(config.mean, batch)
        self.covar_module = _make_kernel(config.kernel, input_dim, batch)

    def forward(self, x: Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


# --------------------------------------------------------------------------------------------
# Shared policy machinery


def _assemble_predictive(
    f_mean: Tensor,
    f_var: Tensor,
    noise_var: Tensor,
    *,
    out_loc: Tensor,
    out_scale: Tensor,
    num_samples: int | None,
    seed: int | None,
) -> PredictiveDistribution:
    """The distribution in action units from `N x A` standardised latent moments.

    Args:
        f_mean: `N x A` latent mean, standardised units.
        f_var: `N x A` latent variance, standardised units (rounding negatives are clipped to 0).
        noise_var: `A` noise variance, standardised units.
        out_loc: `A` output shift; ``out_scale``: `A` output scale (variances scale by its square).
        num_samples: `S` draws of ``y`` from each row's marginal, or ``None`` for none.
        seed: seeds the draws (global RNG untouched).
    """
    mean = f_mean * out_scale + out_loc
    f_var = f_var.clamp_min(0.0) * out_scale.square()
    std = (f_var + noise_var * out_scale.square()).sqrt()
    samples = None
    if num_samples is not None:
        with seeded(seed):
            eps = torch.randn((num_samples, *mean.shape), dtype=mean.dtype)
        samples = mean + std * eps
    return PredictiveDistribution(mean=mean, std=std, samples=samples, epistemic_std=f_var.sqrt())


class _GPPolicyBase(Policy):
    """Prediction, hyperparameter access and the assembly of the predictive distribution
    (normalisers, fit record and the saved layout: :class:`~models.policy.Policy`).

    A subclass sets ``config_class`` and provides ``model`` (a batch of `A` GPyTorch GPs),
    ``likelihood``, :meth:`solver_settings` and :meth:`hyperparameters`.
    """

    config_class: ClassVar[type[_GPStructureConfig]]
    config: _GPStructureConfig

    def __init__(
        self,
        *,
        input_dim: int,
        action_dim: int,
        config: _GPStructureConfig | None,
        dtype: torch.dtype,
    ) -> None:
        super().__init__(input_dim=input_dim, action_dim=action_dim, config=config, dtype=dtype)
        ls = self.config.initial_lengthscale
        if isinstance(ls, tuple) and len(ls) != input_dim:
            raise ValueError(
                f"{type(self).__name__}: initial_lengthscale has {len(ls)} values but "
                f"input_dim is {input_dim}"
            )

    def _initial_lengthscale(self) -> Tensor:
        """`A x 1 x D` initial lengthscales (GPyTorch's batch ARD shape)."""
        ls = self.config.initial_lengthscale
        if ls is None:
            values = torch.full((self.input_dim,), math.sqrt(self.input_dim), dtype=self.dtype)
        elif isinstance(ls, tuple):
            values = torch.tensor(ls, dtype=self.dtype)
        else:
            values = torch.full((self.input_dim,), float(ls), dtype=self.dtype)
        return values.expand(self.action_dim, 1, self.input_dim).clone()

    def _set_hyperparameters(
        self,
        model: gpytorch.Module,
        likelihood: gpytorch.likelihoods.GaussianLikelihood,
        *,
        lengthscale: Tensor,
        noise_variance: Tensor,
    ) -> None:
        config = self.config
        with torch.no_grad():
            model.covar_module.base_kernel.lengthscale = lengthscale
            model.covar_module.outputscale = torch.full(
                (self.action_dim,), config.initial_outputscale, dtype=self.dtype
            )
            likelihood.noise = noise_variance.reshape(self.action_dim, 1)
            if isinstance(model.mean_module, gpytorch.means.ConstantMean):
                model.mean_module.constant.zero_()

    @staticmethod
    def _hyperparameters_of(
        model: gpytorch.Module, likelihood: gpytorch.likelihoods.GaussianLikelihood
    ) -> dict[str, Tensor]:
        with torch.no_grad():
            kernel = model.covar_module
            mean = model.mean_module
            constant = (
                mean.constant.detach().clone()
                if isinstance(mean, gpytorch.means.ConstantMean)
                else torch.zeros_like(kernel.outputscale)
            )
            return {
                "lengthscale": kernel.base_kernel.lengthscale.detach().squeeze(-2).clone(),
                "outputscale": kernel.outputscale.detach().clone(),
                "noise_variance": likelihood.noise.detach().reshape(-1).clone(),
                "mean_constant": constant.reshape(-1),
            }

    def noise_std(self) -> Tensor:
        """`A` learned observation-noise std in action units."""
        noise = self.hyperparameters()["noise_variance"]
        return noise.sqrt() * self.output_normalizer.scale

    def hyperparameters(self) -> dict[str, Tensor]:
        raise NotImplementedError  # each GP policy reads its own modules

    def solver_settings(self) -> AbstractContextManager[None]:
        raise NotImplementedError  # each GP policy pins its own linear algebra

    # -- prediction ---------------------------------------------------------------------------

    def predict(
        self, inputs: Tensor | Any, *, num_samples: int, seed: int | None = None
    ) -> PredictiveDistribution:
        """Posterior predictive for `N x D` raw inputs through GPyTorch's own prediction path.

        The latent ``f`` is the exact posterior (:class:`ExactGPPolicy`) or the variational
        predictive (:class:`SparseGPPolicy`) at the standardised inputs, computed under
        :meth:`solver_settings`; train/eval flags and grad mode are left as they were found.

        Args:
            inputs: `N x D` raw inputs.
            num_samples: `S` draws of ``y`` from each row's marginal.
            seed: seeds the draws (global RNG untouched).

        Returns:
            `N x A` distribution in action units with `S x N x A` marginal draws of ``y``.
        """
        num_samples = check_num_samples(num_samples)
        if seed is not None:
            seed = check_seed(seed, f"{type(self).__name__}.predict")
        self._check_fitted()
        z = self._standardized_inputs(inputs)
        with preserved_modes(self):
            torch.set_grad_enabled(False)
            # Direct flag switch: ``.eval()`` from eval mode keeps GPyTorch's mean cache.
            if self.model.training:
                self.eval()
            else:
                for m in self.modules():
                    m.training = False
            with self.solver_settings():
                f = self.model(z)
                f_mean = f.mean.mT
                f_var = f.lazy_covariance_matrix.diagonal(dim1=-1, dim2=-2).mT
            noise = self.likelihood.noise.reshape(-1)
            return self._predictive(f_mean, f_var, noise, num_samples=num_samples, seed=seed)

    def _predictive(
        self,
        f_mean: Tensor,
        f_var: Tensor,
        noise_var: Tensor,
        *,
        num_samples: int | None,
        seed: int | None,
    ) -> PredictiveDistribution:
        return _assemble_predictive(
            f_mean,
            f_var,
            noise_var,
            out_loc=self.output_normalizer.loc,
            out_scale=self.output_normalizer.scale,
            num_samples=num_samples,
            seed=seed,
        )


# --------------------------------------------------------------------------------------------
# Exact GP


@register_policy_kind("exact_gp")
class ExactGPPolicy(_GPPolicyBase):
    """Exact GP policy: `A` independent GPs (GPyTorch ``ExactGP`` batch) on standardised data.

    Fitted by ``inference.fit`` (exact marginal likelihood; see ``inference.gp``). The policy
    keeps its standardised training set (buffers ``train_inputs_z`` `N x D` and
    ``train_targets_z`` `A x N`), which is saved with it. Every :meth:`predict` call
    re-factorises the `N x N` training covariance (GPyTorch caches only the mean solve); use
    :meth:`controller` for repeated single-step queries.

    Args:
        input_dim: `D`, width of a raw input window.
        action_dim: `A`, number of action dimensions.
        config: model structure; defaults to :class:`ExactGPConfig()`.
        dtype: ``torch.float64`` (default, recommended for exact GPs) or ``torch.float32``.
    """

    config_class = ExactGPConfig
    config: ExactGPConfig
    saved_sizes = ("num_train_points",)
    train_inputs_z: Tensor
    train_targets_z: Tensor

    def __init__(
        self,
        *,
        input_dim: int,
        action_dim: int,
        config: ExactGPConfig | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__(input_dim=input_dim, action_dim=action_dim, config=config, dtype=dtype)
        self.model = _BatchExactGPModel(self.config, input_dim, action_dim).to(dtype)
        self.register_buffer("train_inputs_z", torch.zeros(0, input_dim, dtype=dtype))
        self.register_buffer("train_targets_z", torch.zeros(action_dim, 0, dtype=dtype))
        self.reset_hyperparameters()
        self.eval()

    @property
    def likelihood(self) -> gpytorch.likelihoods.GaussianLikelihood:
        return self.model.likelihood

    @property
    def num_train_points(self) -> int:
        return self.train_inputs_z.shape[0]

    def solver_settings(self) -> AbstractContextManager[None]:
        """The :func:`gp_solver_settings` context for this policy's config."""
        c = self.config
        return gp_solver_settings(
            c.solver,
            cholesky_jitter=c.cholesky_jitter,
            cg_tolerance=c.cg_tolerance,
            eval_cg_tolerance=c.eval_cg_tolerance,
            max_cg_iterations=c.max_cg_iterations,
            num_trace_samples=c.num_trace_samples,
            max_preconditioner_size=c.max_preconditioner_size,
        )

    def set_train_data(self, inputs_z: Tensor, targets_z: Tensor) -> None:
        """Condition on `N x D` standardised inputs and `N x A` standardised targets."""
        self.train_inputs_z = inputs_z.detach().to(self.dtype).contiguous()
        self.train_targets_z = targets_z.detach().to(self.dtype).mT.contiguous()
        self._sync_model_data()

    def _sync_model_data(self) -> None:
        self.model.set_train_data(
            inputs=self.train_inputs_z, targets=self.train_targets_z, strict=False
        )

    def reset_hyperparameters(
        self, *, lengthscale_factor: Tensor | None = None, noise_variance: Tensor | None = None
    ) -> None:
        """Set the hyperparameters to the config's initial values.

        Args:
            lengthscale_factor: optional `A x D` multipliers of the initial lengthscales (random
                restarts).
            noise_variance: optional `A` initial noise variances (standardised units).
        """
        lengthscale = self._initial_lengthscale()
        if lengthscale_factor is not None:
            lengthscale = lengthscale * lengthscale_factor.reshape(lengthscale.shape)
        if noise_variance is None:
            noise_variance = torch.full(
                (self.action_dim,), self.config.initial_noise_variance, dtype=self.dtype
            )
        self._set_hyperparameters(
            self.model, self.likelihood, lengthscale=lengthscale, noise_variance=noise_variance
        )

    def hyperparameters(self) -> dict[str, Tensor]:
        """Current hyperparameters in standardised units: ``lengthscale`` `A x D`,
        ``outputscale`` `A`, ``noise_variance`` `A`, ``mean_constant`` `A`."""
        return self._hyperparameters_of(self.model, self.likelihood)

    def controller(self, *, num_samples: int, seed: int) -> ExactGPController:
        """A fast control-loop predictor with the training-set factorisation precomputed."""
        num_samples = check_num_samples(num_samples)
        seed = check_seed(seed, "ExactGPPolicy.controller")
        self._check_fitted()
        return ExactGPController(self, num_samples=num_samples, seed=seed)

    # -- save / load --------------------------------------------------------------------------

    def _saved_size_values(self) -> dict[str, int]:
        return {"num_train_points": self.num_train_points}

    def _restore_sizes(self, *, num_train_points: int) -> None:
        self.train_inputs_z = torch.zeros(num_train_points, self.input_dim, dtype=self.dtype)
        self.train_targets_z = torch.zeros(self.action_dim, num_train_points, dtype=self.dtype)

    def load_state_dict(self, state_dict: dict[str, Tensor], strict: bool = True, assign=False):
        result = super().load_state_dict(state_dict, strict=strict, assign=assign)
        self._sync_model_data()
        return result


def _scaled_sq_dist(a: Tensor, b: Tensor, b_sq: Tensor) -> Tensor:
    """Squared distances between `A x B x D` and `A x N x D` (``b_sq``: `A x N` norms)."""
    a_sq = a.square().sum(-1, keepdim=True)
    return (a_sq + b_sq.unsqueeze(-2) - 2.0 * (a @ b.mT)).clamp_min(0.0)


def _stationary_kernel(kind: str, sq_dist: Tensor) -> Tensor:
    """The unit-variance kernels of GPyTorch's RBF / Matern kernels, from squared distances."""
    if kind == "rbf":
        return torch.exp(-0.5 * sq_dist)
    d = sq_dist.clamp_min(1e-30).sqrt()
    if kind == "matern12":
        return torch.exp(-d)
    if kind == "matern32":
        r = math.sqrt(3.0) * d
        return (1.0 + r) * torch.exp(-r)
    r = math.sqrt(5.0) * d
    return (1.0 + r + r.square() / 3.0) * torch.exp(-r)


class _GPControllerBase:
    """What the exact and the sparse GP controllers share.

    Construction copies the policy's normalisers and hyperparameters and calls
    :meth:`_precompute`, which stores the points the kernel is evaluated against (training or
    inducing points, with :meth:`_store_points`) and the subclass's query-independent algebra. A
    call evaluates the kernel between the standardised queries and those points and turns the
    latent moments of :meth:`_latent_moments` into the distribution in action units.
    """

    def __init__(self, policy: _GPPolicyBase, *, num_samples: int, seed: int) -> None:
        self.num_samples = check_num_samples(num_samples)
        self.seed = check_seed(seed, type(self).__name__)
        self._policy = policy
        self._dtype = policy.dtype
        self._input_dim = policy.input_dim
        self._kernel = policy.config.kernel
        self._in_loc = policy.input_normalizer.loc.clone()
        self._in_scale = policy.input_normalizer.scale.clone()
        self._out_loc = policy.output_normalizer.loc.clone()
        self._out_scale = policy.output_normalizer.scale.clone()
        hyper = policy.hyperparameters()
        self._noise = hyper["noise_variance"]  # A
        self._outputscale = hyper["outputscale"]  # A
        self._constant = hyper["mean_constant"]  # A
        self._lengthscale = hyper["lengthscale"].unsqueeze(-2)  # A x 1 x D
        self._precompute(policy, hyper)

    def _precompute(self, policy: Any, hyper: dict[str, Tensor]) -> None:
        """Store the points (:meth:`_store_points`) and the query-independent algebra."""
        raise NotImplementedError

    def _latent_moments(self, k_cross: Tensor) -> tuple[Tensor, Tensor]:
        """`A x B` standardised latent mean and variance from the `A x B x P` cross-kernel."""
        raise NotImplementedError

    def _store_points(self, points: Tensor, center: Tensor) -> None:
        """Keep `A x P x D` (or `P x D`) standardised points scaled by the lengthscales.

        Distances are computed around ``center``, against cancellation in ``|a|^2 + |b|^2``.
        """
        self._center = center
        self._points_scaled = ((points - center) / self._lengthscale).to(self._dtype)
        self._points_sq = self._points_scaled.square().sum(-1)  # A x P

    def __call__(self, inputs: Tensor | Any) -> PredictiveDistribution:
        """Predict for `B x D` raw inputs; returns a `B x A` distribution (no samples)."""
        x = as_tensor_2d(inputs, width=self._input_dim, name="inputs", dtype=self._dtype)
        with torch.no_grad():
            z = (x - self._in_loc) / self._in_scale
            zs = (z - self._center) / self._lengthscale  # A x B x D
            k_cross = self._outputscale[:, None, None] * _stationary_kernel(
                self._kernel, _scaled_sq_dist(zs, self._points_scaled, self._points_sq)
            )  # A x B x P
            mean, f_var = self._latent_moments(k_cross)
            return _assemble_predictive(
                mean.mT,
                f_var.mT,
                self._noise,
                out_loc=self._out_loc,
                out_scale=self._out_scale,
                num_samples=None,
                seed=None,
            )


class ExactGPController(_GPControllerBase):
    """Exact-GP predictions for the control loop, everything query-independent precomputed.

    With the ``"cholesky"`` solver it stores, per output, the Cholesky factor ``L`` of
    ``K + noise I`` and ``alpha = (K + noise I)^-1 (y - m)``, so one call costs a kernel
    evaluation against the `N` training points and one triangular solve: exact mean and variance
    (no LOVE). With the ``"cg"`` solver no factorisation is formed (that is what CG is for), and a
    call goes through GPyTorch's CG path like :meth:`ExactGPPolicy.predict`: the mean solve is
    cached after the first call, the variance costs a CG solve per call.

    ``num_samples`` is accepted and recorded; the GP's mean and std are closed-form, so the
    controller draws nothing and returns no samples.
    """

    solver: SolverName

    def _precompute(self, policy: ExactGPPolicy, hyper: dict[str, Tensor]) -> None:
        self.solver = policy.config.solver
        if self.solver != "cholesky":
            return
        x = policy.train_inputs_z
        y = policy.train_targets_z  # A x N
        with torch.no_grad(), policy.solver_settings():
            self._store_points(x, center=x.mean(0))  # A x N x D
            k_train = policy.model.covar_module(x).to_dense()  # A x N x N
            k_train.diagonal(dim1=-2, dim2=-1).add_(self._noise.unsqueeze(-1))
            self._chol = psd_safe_cholesky(k_train)
            resid = (y - self._constant.unsqueeze(-1)).unsqueeze(-1)
            self._alpha = torch.cholesky_solve(resid, self._chol).squeeze(-1)  # A x N

    def _latent_moments(self, k_cross: Tensor) -> tuple[Tensor, Tensor]:
        mean = (k_cross @ self._alpha.unsqueeze(-1)).squeeze(-1) + self._constant[:, None]
        v = torch.linalg.solve_triangular(self._chol, k_cross.mT, upper=False)  # A x N x B
        return mean, self._outputscale[:, None] - v.square().sum(-2)

    def __call__(self, inputs: Tensor | Any) -> PredictiveDistribution:
        """Predict for `B x D` raw inputs; returns a `B x A` distribution (no samples)."""
        if self.solver != "cholesky":
            pd = self._policy.predict(inputs, num_samples=1, seed=self.seed)
            return PredictiveDistribution(mean=pd.mean, std=pd.std, epistemic_std=pd.epistemic_std)
        return super().__call__(inputs)


# --------------------------------------------------------------------------------------------
# Sparse variational GP


@register_policy_kind("sparse_gp")
class SparseGPPolicy(_GPPolicyBase):
    """Sparse variational GP policy (SVGP, whitened, batch of `A` independent outputs).

    Fitted by ``inference.fit`` with the minibatch ELBO (see ``inference.gp``); the training
    data are not kept: the inducing points, the variational distribution, the hyperparameters
    and the normalisers are the whole fitted state.

    Args:
        input_dim: `D`, width of a raw input window.
        action_dim: `A`, number of action dimensions.
        config: model structure; defaults to :class:`SparseGPConfig()`.
        dtype: ``torch.float64`` (default) or ``torch.float32``.
    """

    config_class = SparseGPConfig
    config: SparseGPConfig
    saved_sizes = ("num_inducing_used",)

    def __init__(
        self,
        *,
        input_dim: int,
        action_dim: int,
        config: SparseGPConfig | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__(input_dim=input_dim, action_dim=action_dim, config=config, dtype=dtype)
        config = self.config
        self.likelihood = gpytorch.likelihoods.GaussianLikelihood(
            batch_shape=torch.Size([action_dim]),
            noise_constraint=gpytorch.constraints.GreaterThan(config.noise_variance_floor),
        ).to(dtype)
        self.build(torch.zeros(action_dim, config.num_inducing, input_dim, dtype=dtype))
        self.eval()

    @property
    def num_inducing(self) -> int:
        """`M`, inducing points per output in the current model."""
        return self.model.variational_strategy.inducing_points.shape[-2]

    def build(self, inducing_points_z: Tensor) -> None:
        """(Re)build the variational model around `A x M x D` standardised inducing points and
        reset every hyperparameter to the config's initial value."""
        expected = (self.action_dim, self.input_dim)
        if (
            inducing_points_z.dim() != 3
            or (
                inducing_points_z.shape[0],
                inducing_points_z.shape[2],
            )
            != expected
        ):
            raise ValueError(
                f"SparseGPPolicy.build: inducing points must be {self.action_dim} x M x "
                f"{self.input_dim}, got {tuple(inducing_points_z.shape)}"
            )
        self.model = _BatchSVGPModel(self.config, inducing_points_z.to(self.dtype).clone()).to(
            self.dtype
        )
        self.reset_hyperparameters()

    def reset_hyperparameters(self) -> None:
        """Set kernel, mean and noise to the config's initial values."""
        noise = torch.full((self.action_dim,), self.config.initial_noise_variance, dtype=self.dtype)
        self._set_hyperparameters(
            self.model,
            self.likelihood,
            lengthscale=self._initial_lengthscale(),
            noise_variance=noise,
        )

    def hyperparameters(self) -> dict[str, Tensor]:
        """Current hyperparameters in standardised units (as :meth:`ExactGPPolicy.hyperparameters`)
        plus ``inducing_points`` `A x M x D`."""
        out = self._hyperparameters_of(self.model, self.likelihood)
        out["inducing_points"] = self.model.variational_strategy.inducing_points.detach().clone()
        return out

    def solver_settings(self) -> AbstractContextManager[None]:
        """Cholesky everywhere: the `M x M` inducing-point matrices are small, and GPyTorch would
        otherwise switch the KL term's algebra to CG above 800 inducing points."""
        return gp_solver_settings("cholesky")

    def controller(self, *, num_samples: int, seed: int) -> SparseGPController:
        """A fast control-loop predictor with the inducing-point algebra precomputed."""
        num_samples = check_num_samples(num_samples)
        seed = check_seed(seed, "SparseGPPolicy.controller")
        self._check_fitted()
        return SparseGPController(self, num_samples=num_samples, seed=seed)

    # -- save / load --------------------------------------------------------------------------

    def _saved_size_values(self) -> dict[str, int]:
        return {"num_inducing_used": self.num_inducing}

    def _restore_sizes(self, *, num_inducing_used: int) -> None:
        if num_inducing_used != self.num_inducing:
            self.build(
                torch.zeros(self.action_dim, num_inducing_used, self.input_dim, dtype=self.dtype)
            )
            self.eval()


class SparseGPController(_GPControllerBase):
    """SVGP predictions for the control loop with the inducing-point algebra precomputed.

    For whitened inducing values ``u = L v``, ``q(v) = N(m, S)`` and ``K_uu = L L^T`` (jitter
    included, factorised in float64 as GPyTorch does), the latent predictive at ``x`` is

    ``mean = c + k_xu L^-T m``, ``var = k_xx + jitter + k_xu L^-T (S - I) L^-1 k_ux``.

    ``L^-T m`` (`A x M`) and ``L^-T (S - I) L^-1`` (`A x M x M`) are computed once, so a call
    costs one kernel evaluation against the `M` inducing points and one `M x M` product per
    output. ``num_samples`` is accepted and recorded; nothing is drawn.
    """

    def _precompute(self, policy: SparseGPPolicy, hyper: dict[str, Tensor]) -> None:
        strategy = policy.model.variational_strategy
        inducing = hyper["inducing_points"]  # A x M x D
        with torch.no_grad(), policy.solver_settings():
            self._jitter = float(strategy.jitter_val)
            k_uu = policy.model.covar_module(inducing).to_dense().double()
            k_uu.diagonal(dim1=-2, dim2=-1).add_(self._jitter)
            chol = psd_safe_cholesky(k_uu)
            eye = torch.eye(chol.shape[-1], dtype=chol.dtype).expand_as(chol)
            chol_inv = torch.linalg.solve_triangular(chol, eye, upper=False)  # L^-1
            q = strategy.variational_distribution
            m = q.mean.double()  # A x M
            s = q.lazy_covariance_matrix.to_dense().double()  # A x M x M
            self._mean_proj = (chol_inv.mT @ m.unsqueeze(-1)).squeeze(-1).to(self._dtype)
            middle = chol_inv.mT @ (s - eye) @ chol_inv
            self._middle = (0.5 * (middle + middle.mT)).to(self._dtype)
            self._store_points(inducing, center=inducing.mean(-2, keepdim=True))  # A x M x D

    def _latent_moments(self, k_cross: Tensor) -> tuple[Tensor, Tensor]:
        mean = (k_cross @ self._mean_proj.unsqueeze(-1)).squeeze(-1) + self._constant[:, None]
        correction = ((k_cross @ self._middle) * k_cross).sum(-1)
        return mean, self._outputscale[:, None] + self._jitter + correction
