"""Fitting the GP policies: exact marginal likelihood (ML-II) and the sparse GP's minibatch ELBO.

Both routines register with :func:`inference.fit.fit`. Everything runs on standardised data (the
policy fits its normalisers first) inside the policy's pinned solver settings, with
linear_operator's routines recorded (:func:`models.gp.record_linear_algebra`), so the
:class:`FitResult` says which solver actually ran and whether jitter had to be added.
"""

from __future__ import annotations

import copy
import math
import re
import warnings
from dataclasses import dataclass
from typing import Any, Literal

import gpytorch
import numpy as np
import torch
from linear_operator.utils.cholesky import psd_safe_cholesky
from linear_operator.utils.errors import NanError, NotPSDError
from linear_operator.utils.warnings import NumericalWarning
from scipy.linalg import lapack
from torch import Tensor

from checks import check_choice, check_int, check_number, check_positive, check_seed
from inference.fit import FitResult, LossMonitor, NonFiniteLossError, fit
from models.gp import ExactGPPolicy, SparseGPPolicy, record_linear_algebra
from models.validation import literal_values, seeded

__all__ = [
    "ExactGPFitConfig",
    "SparseGPFitConfig",
    "fit_exact_gp",
    "fit_sparse_gp",
    "negative_log_marginal_likelihood",
]


@dataclass(frozen=True, kw_only=True)
class ExactGPFitConfig:
    """Training settings for :class:`~models.gp.ExactGPPolicy` (type-II maximum likelihood).

    The loss is the negative exact log marginal likelihood per data point, summed over the `A`
    independent outputs. L-BFGS (the default) is what GPflow and BoTorch use for exact GPs: the
    problem is small, smooth and deterministic (with the Cholesky solver), so a quasi-Newton
    method converges in tens of iterations. Adam is the choice for the CG solver, whose
    stochastic log-determinant makes line searches unreliable.
    """

    optimizer: Literal["lbfgs", "adam"] = "lbfgs"
    """``"lbfgs"``: torch's L-BFGS with a strong-Wolfe line search; ``"adam"``: fixed steps."""

    max_steps: int = 100
    """L-BFGS iterations (at most ``1.25 * max_steps`` loss evaluations, torch's rule) or Adam
    steps, per restart. 0: condition on the data with the initial hyperparameters, no fitting.
    A budget: with many ARD lengthscales (43 inputs x 6 outputs) L-BFGS may still be improving
    by ~1e-3 nats per datum at 100 iterations; the record says whether it converged."""

    learning_rate: float | None = None
    """Step size; ``None``: 1.0 for L-BFGS (the line search's first trial step) and 0.1 for
    Adam (GPyTorch's examples)."""

    tolerance_change: float = 1e-6
    """L-BFGS stops when the loss (per datum, summed over outputs) or the largest parameter
    step changes by less than this."""

    tolerance_grad: float = 1e-6
    """L-BFGS stops when the largest gradient entry is below this."""

    num_restarts: int = 1
    """Fits from different starting points, best final loss kept. Restart 0 starts at the
    config's initial hyperparameters; restart r > 0 multiplies each initial lengthscale by a
    seeded log-uniform factor in ``[1 / f, f]`` (``f = restart_lengthscale_factor``) and draws
    the noise variance log-uniformly in ``[10 * floor, 0.1]``."""

    restart_lengthscale_factor: float = 4.0
    """Spread ``f`` of the restart lengthscales (see ``num_restarts``)."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_choice(owner, "optimizer", self.optimizer, literal_values(type(self), "optimizer"))
        check_int(owner, "max_steps", self.max_steps, minimum=0)
        if self.learning_rate is not None:
            check_positive(owner, "learning_rate", self.learning_rate)
        check_positive(owner, "tolerance_change", self.tolerance_change)
        check_positive(owner, "tolerance_grad", self.tolerance_grad)
        check_int(owner, "num_restarts", self.num_restarts, minimum=1)
        check_number(
            owner, "restart_lengthscale_factor", self.restart_lengthscale_factor, minimum=1.0
        )


@dataclass(frozen=True, kw_only=True)
class SparseGPFitConfig:
    """Training settings for :class:`~models.gp.SparseGPPolicy`: minibatch ELBO with Adam.

    The loss is ``-ELBO / N`` summed over outputs, with ``gpytorch.mlls.VariationalELBO(...,
    num_data=N)``: an unbiased minibatch estimate of the expected log likelihood and the full KL
    term. Every epoch visits the data in a fresh seeded order; the last incomplete batch of an
    epoch is dropped (the next epoch reshuffles, so no point is dropped systematically).
    """

    num_steps: int = 2000
    """Adam steps (minibatches)."""

    batch_size: int = 1024
    """Minibatch size (capped at `N`; at `N` every step is a full-batch step)."""

    learning_rate: float = 0.01
    """Adam step size, for the variational parameters and the hyperparameters alike."""

    inducing_init: Literal["kmeans", "subset"] = "kmeans"
    """Initial inducing points, the same for every output: k-means centres (scikit-learn,
    seeded, on at most ``kmeans_max_points`` seeded-random standardised inputs) or a seeded
    random subset of the standardised inputs."""

    kmeans_max_points: int = 20_000
    """Largest sample of the inputs k-means runs on (keeps the initialisation cheap at 100k)."""

    kmeans_max_iterations: int = 50
    """Lloyd iterations of k-means (an initialisation: it need not converge)."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_int(owner, "num_steps", self.num_steps, minimum=1)
        check_int(owner, "batch_size", self.batch_size, minimum=1)
        check_positive(owner, "learning_rate", self.learning_rate)
        allowed = literal_values(type(self), "inducing_init")
        check_choice(owner, "inducing_init", self.inducing_init, allowed)
        check_int(owner, "kmeans_max_points", self.kmeans_max_points, minimum=1)
        check_int(owner, "kmeans_max_iterations", self.kmeans_max_iterations, minimum=1)


def _config_or_default(config: Any, cls: type, policy: Any) -> Any:
    if config is None:
        return cls()
    if not isinstance(config, cls):
        raise TypeError(
            f"fit({type(policy).__name__}): config must be a {cls.__name__}, got "
            f"{type(config).__name__}"
        )
    return config


_JITTER = re.compile(r"added jitter of ([0-9.eE+-]+)")


def _jitter_events(caught: list[warnings.WarningMessage]) -> list[float]:
    """The jitters linear_operator added (one per retried Cholesky), from its warnings."""
    out = []
    for w in caught:
        match = _JITTER.search(str(w.message))
        if match:
            out.append(float(match.group(1)))
    return out


def _reraise_other_warnings(caught: list[warnings.WarningMessage]) -> None:
    for w in caught:
        if not _JITTER.search(str(w.message)):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def _as_floats(t: Tensor) -> list:
    return t.detach().cpu().double().tolist()


# --------------------------------------------------------------------------------------------
# Exact GP


def _stationary_profile(kind: str, d2: Tensor) -> tuple[Tensor, Tensor]:
    """A unit-outputscale stationary kernel as a function of the scaled squared distance
    ``d2``, and its derivative in ``d2``: GPyTorch's RBF (``exp(-d2 / 2)``) and Matern
    (``r = sqrt(d2)``, as ``gpytorch.kernels.MaternKernel``)."""
    if kind == "rbf":
        k = torch.exp(-0.5 * d2)
        return k, -0.5 * k
    r = d2.clamp_min(1e-30).sqrt()
    if kind == "matern12":
        k = torch.exp(-r)
        # dk/dd2 = -k / 2r is unbounded at r = 0, where dd2/dx is 0: that product is 0 (as
        # GPyTorch's clamp makes it), and the diagonal, where r is 0 exactly, drops out.
        return k, torch.where(d2 > 1e-30, -0.5 * k / r, torch.zeros_like(k))
    if kind == "matern32":
        s = math.sqrt(3.0) * r
        e = torch.exp(-s)
        return (1.0 + s) * e, -1.5 * e
    if kind == "matern52":
        s = math.sqrt(5.0) * r
        e = torch.exp(-s)
        return (1.0 + s + s.square() / 3.0) * e, -(5.0 / 6.0) * (1.0 + s) * e
    raise ValueError(f"no closed-form profile for kernel {kind!r}")


def _lapack(name: str, factor: Tensor) -> Any:
    return lapack.get_lapack_funcs(name, (factor[0].numpy(),))


def _in_place(result: np.ndarray, target: np.ndarray, routine: str, info: int) -> None:
    """Check a LAPACK call that was to overwrite ``target``; copy its ``result`` there where
    f2py worked on a copy (an operand not in Fortran order)."""
    if info != 0:
        raise RuntimeError(f"LAPACK {routine} returned info={info}")
    if not np.shares_memory(result, target):
        target[...] = result


def _factor_in_place(covar: Tensor) -> Tensor:
    """Cholesky factors of a batch of SPD matrices, overwriting ``covar``.

    LAPACK's ``potrf`` runs on each C-ordered matrix viewed in Fortran order (the same matrix,
    as it is symmetric), so no copy is made: the factor ``L`` is left in the lower triangle and
    the diagonal, the strict upper triangle keeps ``covar``'s entries (``potrs`` and ``potri``
    read one triangle only). torch's ``cholesky_ex`` and ``cholesky_inverse`` copy each batch
    to column order and back, half their time at `6 x 2000 x 2000`
    (``python -m benchmarks.bench_gp``). Where a matrix is not numerically positive definite
    (or holds a NaN) the batch goes to linear_operator's ``psd_safe_cholesky`` instead: its
    jitter-on-failure rule, warnings and errors apply (its factor is returned in C order too).
    """
    if gpytorch.settings.verbose_linalg.on():
        gpytorch.settings.verbose_linalg.logger.debug(
            f"Running Cholesky on a matrix of size {covar.shape}."
        )
    covar = covar.contiguous()  # potrf works in place on C-ordered matrices only
    diagonal = covar.diagonal(dim1=-2, dim2=-1).clone()
    if not torch.isnan(covar).any():
        potrf = _lapack("potrf", covar)
        for a in range(covar.shape[0]):
            _, info = potrf(covar[a].numpy().T, lower=0, overwrite_a=1, clean=0)
            if info != 0:
                break
        else:
            return covar
    # potrf wrote the lower triangles and diagonals only: the upper triangles and the saved
    # diagonals rebuild the batch, and linear_operator handles the failure (not counted twice
    # by record_linear_algebra).
    upper = covar.triu(1)
    full = upper + upper.mT + torch.diag_embed(diagonal)
    with gpytorch.settings.verbose_linalg(False):
        return psd_safe_cholesky(full).contiguous()


class _ExactGPLogDensity(torch.autograd.Function):
    """``log N(y - m; 0, s k(X / l) + noise I)`` for a batch of `A` ARD stationary kernels,
    with analytic gradients in the lengthscales, outputscales, noises and residuals.

    Why not autograd through GPyTorch's kernel: every `n x n` step of it (the distance, the
    kernel, ``ScaleKernel``, the noise, the Cholesky) keeps its own `A x n x n` temporaries and
    runs its own backward, most of a marginal-likelihood step's time at 2,000 points. The
    gradient needs one `A x n x n` pass: with ``W = (alpha alpha^T - K^-1) / 2`` (``K^-1`` from
    LAPACK's ``potri``), ``d/d noise = tr W``, ``d/ds = sum(W * k)``, and through
    ``G = s W * dk/dd2`` the scaled inputs ``z = X / l`` get ``4 (rowsum(G) z - G z)``, whence
    ``d/dl = -sum_i (d/dz) z / l``. Only the lower triangles are formed (all of it is
    symmetric). Value and gradients are tested against GPyTorch's
    ``ExactMarginalLogLikelihood`` for every kernel; ``python -m benchmarks.bench_gp`` times a
    step.
    """

    @staticmethod
    def forward(
        ctx: Any,
        kind: str,
        inputs: Tensor,
        lengthscale: Tensor,
        outputscale: Tensor,
        noise: Tensor,
        resid: Tensor,
    ) -> Tensor:
        # Centred as GPyTorch's sq_dist centres (distances are unchanged; roundoff is smaller).
        z = ((inputs - inputs.mean(-2, keepdim=True)) / lengthscale).contiguous()  # A x n x D
        norms = z.square().sum(-1)
        d2 = torch.baddbmm(norms.unsqueeze(-1) + norms.unsqueeze(-2), z, z.mT, alpha=-2.0)
        d2.clamp_min_(0.0).diagonal(dim1=-2, dim2=-1).zero_()
        k, dk = _stationary_profile(kind, d2)
        del d2
        covar = k * outputscale[:, None, None]
        covar.diagonal(dim1=-2, dim2=-1).add_(noise.unsqueeze(-1))
        factor = _factor_in_place(covar)
        potrs = _lapack("potrs", factor)
        alpha = resid.detach().clone().contiguous()
        for a in range(alpha.shape[0]):
            target = alpha[a].numpy()
            result, info = potrs(factor[a].numpy().T, target, lower=0, overwrite_b=1)
            _in_place(result, target, "potrs", info)
        logdet = 2.0 * factor.diagonal(dim1=-2, dim2=-1).log().sum(-1)
        ctx.save_for_backward(z, lengthscale, outputscale, factor, alpha, k, dk)
        n = resid.shape[-1]
        return -0.5 * (resid * alpha).sum(-1) - 0.5 * logdet - 0.5 * n * math.log(2 * math.pi)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, ...]:
        z, lengthscale, outputscale, factor, alpha, k, dk = ctx.saved_tensors
        batch = alpha.shape[0]
        # K^-1 into the lower triangle of a copy of the factor (the saved one may be needed by
        # a second backward), then W = (alpha alpha^T - K^-1) g / 2 there, upper triangle zero.
        w = factor.clone()
        potri = _lapack("potri", w)
        for a in range(batch):
            target = w[a].numpy().T
            result, info = potri(target, lower=0, overwrite_c=1)
            _in_place(result, target, "potri", info)
        w.neg_().baddbmm_(alpha.unsqueeze(-1), alpha.unsqueeze(-2)).tril_()
        w.mul_((0.5 * grad).reshape(batch, 1, 1))
        w_diag = w.diagonal(dim1=-2, dim2=-1)
        d_noise = w_diag.sum(-1)
        # sum over the full symmetric W * k: twice the lower triangle's, less the diagonal's.
        d_outputscale = 2.0 * torch.einsum("aij,aij->a", w, k) - torch.einsum(
            "ai,ai->a", w_diag, k.diagonal(dim1=-2, dim2=-1)
        )
        g = w.mul_(dk).mul_(outputscale[:, None, None])  # lower triangle of dL/dd2
        # With G = g + g^T - diag(g): 4 (rowsum(G) z - G z); the diagonal terms cancel.
        rows = g.sum(-1) + g.sum(-2)
        d_z = 4.0 * (rows.unsqueeze(-1) * z - torch.bmm(g, z) - torch.bmm(g.mT, z))
        d_lengthscale = -(d_z * z).sum(-2, keepdim=True) / lengthscale
        d_resid = -grad.unsqueeze(-1) * alpha
        return (
            None,
            None,
            d_lengthscale.reshape(lengthscale.shape),
            d_outputscale.reshape(outputscale.shape),
            d_noise,
            d_resid,
        )


def negative_log_marginal_likelihood(policy: ExactGPPolicy) -> Tensor:
    """The exact GP's training loss: minus the log marginal likelihood per data point, summed
    over the `A` outputs (GPyTorch's ``ExactMarginalLogLikelihood`` convention).

    With the ``"cholesky"`` solver it is computed by :class:`_ExactGPLogDensity` (same value
    and gradients as GPyTorch's, tested); with ``"cg"`` by GPyTorch's iterative path. The GP
    policies register no hyperparameter priors (plain type-II maximum likelihood), so there are
    no prior terms to add. Call it in train mode inside ``policy.solver_settings()``.
    """
    model = policy.model
    train_x, train_y = policy.train_inputs_z, policy.train_targets_z
    if policy.config.solver != "cholesky":
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
        return -mll(model(train_x), train_y).sum()
    scale = model.covar_module
    log_density = _ExactGPLogDensity.apply(
        policy.config.kernel,
        train_x,
        scale.base_kernel.lengthscale,
        scale.outputscale,
        model.likelihood.noise.squeeze(-1),
        train_y - model.mean_module(train_x),
    )
    return -log_density.sum() / train_y.shape[-1]


@fit.register
def fit_exact_gp(
    policy: ExactGPPolicy,
    inputs: Tensor | np.ndarray,
    targets: Tensor | np.ndarray,
    *,
    config: ExactGPFitConfig | None = None,
    seed: int = 0,
    progress: bool | None = None,
) -> FitResult:
    """Fit an :class:`ExactGPPolicy` by maximising the exact marginal likelihood.

    Args:
        policy: the policy, fitted in place (normalisers, training set, hyperparameters).
        inputs: `N x D` raw inputs.
        targets: `N x A` raw targets.
        config: :class:`ExactGPFitConfig` (``None``: defaults).
        seed: seeds the restarts' starting points and (CG solver) the stochastic probes.
        progress: progress bar (see :class:`LossMonitor`).

    Returns:
        A :class:`FitResult` whose ``details`` record the solver requested and the one that ran
        (with the largest matrix each routine saw), the Cholesky jitter in force and any jitter
        that had to be added, the restarts' final losses and the fitted hyperparameters.
    """
    seed = check_seed(seed, "fit(ExactGPPolicy)")
    config = _config_or_default(config, ExactGPFitConfig, policy)
    x_z, y_z = policy.prepare_training_data(inputs, targets)
    policy.set_train_data(x_z, y_z)
    model = policy.model
    generator = torch.Generator().manual_seed(seed)
    floor = policy.config.noise_variance_floor

    def loss_fn() -> Tensor:
        return negative_log_marginal_likelihood(policy)

    evals_per_restart = config.max_steps
    if config.optimizer == "lbfgs":
        evals_per_restart = config.max_steps * 5 // 4  # torch's default cap on evaluations
    num_planned = evals_per_restart * config.num_restarts
    # Few steps but each costs O(A n^3): from 1,000 points a fit is long enough for a bar.
    min_steps_for_bar = 1 if policy.num_train_points >= 1000 else 2000
    monitor = LossMonitor(
        num_planned,
        "exact GP marginal likelihood",
        progress=progress,
        min_steps_for_bar=min_steps_for_bar,
    )
    restarts: list[dict[str, Any]] = []
    best_state, best_loss = None, math.inf
    with (
        warnings.catch_warnings(record=True) as caught,
        record_linear_algebra() as linalg,
        policy.solver_settings(),
        seeded(seed),
    ):
        warnings.simplefilter("always", NumericalWarning)
        jitter_in_force = gpytorch.settings.cholesky_jitter.value(policy.dtype)
        for restart in range(config.num_restarts):
            if restart == 0:
                policy.reset_hyperparameters()
            else:
                log_f = math.log(config.restart_lengthscale_factor)
                u = torch.rand(policy.action_dim, policy.input_dim, generator=generator)
                factor = torch.exp((2 * u - 1) * log_f).to(policy.dtype)
                lo, hi = math.log(10 * floor), math.log(0.1)
                if hi <= lo:
                    lo = hi = math.log(policy.config.initial_noise_variance)
                v = torch.rand(policy.action_dim, generator=generator)
                noise = torch.exp(lo + (hi - lo) * v).to(policy.dtype)
                policy.reset_hyperparameters(lengthscale_factor=factor, noise_variance=noise)
            model.train()
            info: dict[str, Any] = {"restart": restart}
            try:
                if config.max_steps > 0:
                    info.update(_optimise_exact(model, loss_fn, config, monitor))
                with torch.no_grad():
                    final = float(loss_fn())
            except (NotPSDError, NanError) as err:
                monitor.result("exact-mll")  # closes the bar
                raise NonFiniteLossError(
                    f"exact GP fit (restart {restart}) hit a non-positive-definite or NaN "
                    f"covariance ({err}); raise noise_variance_floor or cholesky_jitter, or use "
                    "float64"
                ) from err
            if not math.isfinite(final):
                monitor.result("exact-mll")
                raise NonFiniteLossError(f"exact GP marginal likelihood became {final}")
            info["final_loss"] = final
            restarts.append(info)
            if final < best_loss:
                best_loss, best_state = final, copy.deepcopy(model.state_dict())
        model.load_state_dict(best_state)
        policy.eval()
    _reraise_other_warnings(caught)
    jitters = _jitter_events(caught)
    best = min(range(len(restarts)), key=lambda i: restarts[i]["final_loss"])
    hyper = policy.hyperparameters()
    record = {
        "optimizer": config.optimizer if config.max_steps > 0 else "none",
        "solver": policy.config.solver,
        "solver_used": linalg.solver_used,
        "linear_algebra": linalg.as_dict(),
        "cholesky_jitter": jitter_in_force,
        "jitter_added": jitters,
        "num_train_points": policy.num_train_points,
        "restarts": restarts,
        "best_restart": best,
        "final_loss": best_loss,
        "hyperparameters": {k: _as_floats(v) for k, v in hyper.items()},
        "seed": seed,
    }
    policy.fit_record = {"method": "exact-mll", **record}
    return monitor.result("exact-mll", **record)


def _optimise_exact(
    model: gpytorch.models.ExactGP,
    loss_fn: Any,
    config: ExactGPFitConfig,
    monitor: LossMonitor,
) -> dict[str, Any]:
    params = [p for p in model.parameters() if p.requires_grad]
    if config.optimizer == "adam":
        optimizer = torch.optim.Adam(params, lr=config.learning_rate or 0.1)
        for _ in range(config.max_steps):
            optimizer.zero_grad(set_to_none=True)
            loss = loss_fn()
            monitor.update(loss.item())
            loss.backward()
            optimizer.step()
        return {"iterations": config.max_steps, "converged": None}

    optimizer = torch.optim.LBFGS(
        params,
        lr=config.learning_rate or 1.0,
        max_iter=config.max_steps,
        tolerance_grad=config.tolerance_grad,
        tolerance_change=config.tolerance_change,
        line_search_fn="strong_wolfe",
    )

    # One monitored step = one loss evaluation (L-BFGS evaluates inside its line search too),
    # so a NaN anywhere stops the fit at once.
    def closure() -> Tensor:
        optimizer.zero_grad(set_to_none=True)
        loss = loss_fn()
        monitor.update(loss.item())
        loss.backward()
        return loss

    optimizer.step(closure)
    state = optimizer.state[params[0]]
    iterations = int(state.get("n_iter", 0))
    evaluations = int(state.get("func_evals", 0))
    max_evals = config.max_steps * 5 // 4
    return {
        "iterations": iterations,
        "evaluations": evaluations,
        "converged": iterations < config.max_steps and evaluations < max_evals,
    }


# --------------------------------------------------------------------------------------------
# Sparse variational GP


def _initial_inducing_points(
    x_z: Tensor, num_inducing: int, config: SparseGPFitConfig, seed: int
) -> Tensor:
    """`M x D` initial inducing points from standardised inputs (see ``inducing_init``)."""
    n = x_z.shape[0]
    generator = torch.Generator().manual_seed(seed)
    if config.inducing_init == "subset" or num_inducing >= n:
        idx = torch.randperm(n, generator=generator)[:num_inducing]
        return x_z[idx].clone()
    from sklearn.cluster import KMeans  # local: scikit-learn is only needed here

    sample = x_z
    if n > config.kmeans_max_points:
        sample = x_z[torch.randperm(n, generator=generator)[: config.kmeans_max_points]]
    data = sample.detach().cpu().double().numpy()
    # Duplicated rows (zero-padded windows, constant features) can leave fewer distinct points
    # than clusters; k-means would then warn and return duplicated centres.
    distinct = np.unique(data, axis=0)
    if distinct.shape[0] <= num_inducing:
        idx = torch.randperm(distinct.shape[0], generator=generator)[:num_inducing]
        return torch.as_tensor(distinct[idx.numpy()], dtype=x_z.dtype)
    kmeans = KMeans(
        n_clusters=num_inducing,
        n_init=1,
        max_iter=config.kmeans_max_iterations,
        random_state=seed % 2**32,  # scikit-learn takes 32-bit seeds; the same below 2**32
    )
    with warnings.catch_warnings():
        # Stopping before convergence is intended: this is an initialisation.
        warnings.filterwarnings("ignore", message="Number of distinct clusters")
        kmeans.fit(data)
    return torch.as_tensor(kmeans.cluster_centers_, dtype=x_z.dtype)


@fit.register
def fit_sparse_gp(
    policy: SparseGPPolicy,
    inputs: Tensor | np.ndarray,
    targets: Tensor | np.ndarray,
    *,
    config: SparseGPFitConfig | None = None,
    seed: int = 0,
    progress: bool | None = None,
) -> FitResult:
    """Fit a :class:`SparseGPPolicy` by maximising the minibatch ELBO with Adam.

    Args:
        policy: the policy, rebuilt and fitted in place.
        inputs: `N x D` raw inputs.
        targets: `N x A` raw targets.
        config: :class:`SparseGPFitConfig` (``None``: defaults).
        seed: seeds the inducing-point initialisation and the minibatch order.
        progress: progress bar (see :class:`LossMonitor`).

    Returns:
        A :class:`FitResult` (loss: ``-ELBO / N`` summed over outputs, per step) whose
        ``details`` record the inducing points used, the jitter and the routines that ran.
    """
    seed = check_seed(seed, "fit(SparseGPPolicy)")
    config = _config_or_default(config, SparseGPFitConfig, policy)
    x_z, y_z = policy.prepare_training_data(inputs, targets)
    n = x_z.shape[0]
    num_inducing = min(policy.config.num_inducing, n)
    start = _initial_inducing_points(x_z, num_inducing, config, seed)
    policy.build(start.unsqueeze(0).expand(policy.action_dim, -1, -1).contiguous())
    model, likelihood = policy.model, policy.likelihood
    targets_t = y_z.mT.contiguous()  # A x N
    elbo = gpytorch.mlls.VariationalELBO(likelihood, model, num_data=n)
    params = list(model.parameters()) + list(likelihood.parameters())
    optimizer = torch.optim.Adam(params, lr=config.learning_rate)
    batch = min(config.batch_size, n)
    generator = torch.Generator().manual_seed(seed + 1)
    monitor = LossMonitor(config.num_steps, "sparse GP ELBO", progress=progress)
    order, position = torch.empty(0, dtype=torch.long), n
    with (
        warnings.catch_warnings(record=True) as caught,
        record_linear_algebra() as linalg,
        policy.solver_settings(),
        seeded(seed),
    ):
        warnings.simplefilter("always", NumericalWarning)
        jitter = float(model.variational_strategy.jitter_val)
        policy.train()
        try:
            for _ in range(config.num_steps):
                if position + batch > n:
                    order, position = torch.randperm(n, generator=generator), 0
                idx = order[position : position + batch]
                position += batch
                optimizer.zero_grad(set_to_none=True)
                loss = -elbo(model(x_z[idx]), targets_t[:, idx]).sum()
                monitor.update(loss.item())
                loss.backward()
                optimizer.step()
        except (NotPSDError, NanError) as err:
            monitor.result("svgp-elbo")
            raise NonFiniteLossError(
                f"sparse GP fit hit a non-positive-definite or NaN covariance ({err}); lower the "
                "learning rate or raise the jitter"
            ) from err
        finally:
            policy.eval()
    _reraise_other_warnings(caught)
    hyper = policy.hyperparameters()
    record = {
        "solver": "cholesky",
        "solver_used": linalg.solver_used,
        "linear_algebra": linalg.as_dict(),
        "jitter": jitter,
        "jitter_added": _jitter_events(caught),
        "num_train_points": n,
        "num_inducing": num_inducing,
        "inducing_init": config.inducing_init,
        "batch_size": batch,
        "num_epochs": config.num_steps * batch / n,
        "final_loss": monitor.losses[-1],
        "hyperparameters": {k: _as_floats(v) for k, v in hyper.items() if k != "inducing_points"},
        "seed": seed,
    }
    policy.fit_record = {"method": "svgp-elbo", **record}
    return monitor.result("svgp-elbo", **record)
