"""The structure configs of the GP policies: :class:`ExactGPConfig` and :class:`SparseGPConfig`.

Both share the kernel, the prior mean, the initial hyperparameters and the standardisation
(:class:`GPStructureConfig`); the exact GP adds the pinned linear-algebra method, the sparse GP
the inducing points and the variational family. The training settings are ``inference.gp``'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from checks import check_bool, check_choice, check_int, check_positive
from models.validation import literal_values

__all__ = ["ExactGPConfig", "GPStructureConfig", "KernelName", "SolverName", "SparseGPConfig"]

KernelName = Literal["rbf", "matern12", "matern32", "matern52"]
SolverName = Literal["cholesky", "cg"]


@dataclass(frozen=True, kw_only=True)
class GPStructureConfig:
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
    of training points at a correlation of about ``exp(-1)``. The original code
    (``Generate_GP_Controller.py``, see ``models.gp.base``) started at 0.01,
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
        for name in ("kernel", "mean"):
            check_choice(owner, name, getattr(self, name), literal_values(GPStructureConfig, name))
        ls = self.initial_lengthscale
        if ls is not None:
            if isinstance(ls, tuple) and not ls:
                raise ValueError(
                    f"{owner}: initial_lengthscale must be a positive number, a non-empty tuple "
                    "of them, or None, got ()"
                )
            for value in ls if isinstance(ls, tuple) else (ls,):
                check_positive(owner, "initial_lengthscale", value)
        check_positive(owner, "initial_outputscale", self.initial_outputscale)
        check_positive(owner, "initial_noise_variance", self.initial_noise_variance)
        check_positive(owner, "noise_variance_floor", self.noise_variance_floor)
        if self.initial_noise_variance <= self.noise_variance_floor:
            raise ValueError(
                f"{owner}: initial_noise_variance ({self.initial_noise_variance}) must exceed "
                f"noise_variance_floor ({self.noise_variance_floor})"
            )
        check_bool(owner, "standardize_inputs", self.standardize_inputs)
        check_bool(owner, "standardize_targets", self.standardize_targets)


@dataclass(frozen=True, kw_only=True)
class ExactGPConfig(GPStructureConfig):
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
        check_choice(owner, "solver", self.solver, literal_values(ExactGPConfig, "solver"))
        if self.cholesky_jitter is not None:
            check_positive(owner, "cholesky_jitter", self.cholesky_jitter)
        check_positive(owner, "cg_tolerance", self.cg_tolerance)
        check_positive(owner, "eval_cg_tolerance", self.eval_cg_tolerance)
        check_int(owner, "max_cg_iterations", self.max_cg_iterations, minimum=1)
        check_int(owner, "num_trace_samples", self.num_trace_samples, minimum=1)
        check_int(owner, "max_preconditioner_size", self.max_preconditioner_size, minimum=0)


@dataclass(frozen=True, kw_only=True)
class SparseGPConfig(GPStructureConfig):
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
        check_int(owner, "num_inducing", self.num_inducing, minimum=1)
        check_bool(owner, "learn_inducing_locations", self.learn_inducing_locations)
        check_choice(
            owner,
            "variational_distribution",
            self.variational_distribution,
            literal_values(SparseGPConfig, "variational_distribution"),
        )
        if self.jitter is not None:
            check_positive(owner, "jitter", self.jitter)
