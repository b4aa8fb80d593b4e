"""Pinning GPyTorch's linear algebra, and recording which routines actually ran.

GPyTorch silently switches from Cholesky to conjugate gradients / Lanczos above 800 points
(``gpytorch.settings.max_cholesky_size``; gpytorch #1757, botorch #1211). The GP policies pin the
solver with :func:`gp_solver_settings` in fitting *and* prediction, and
:func:`record_linear_algebra` records which routines ran, so a fit can report the solver it used
rather than the one it asked for.
"""

from __future__ import annotations

import logging
import re
import sys
from collections import Counter
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from typing import Any

import gpytorch

from checks import check_choice
from models.gp.config import ExactGPConfig, SolverName
from models.validation import literal_values

__all__ = ["LinearAlgebraRecord", "gp_solver_settings", "record_linear_algebra"]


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
            solvers = literal_values(ExactGPConfig, "solver")
            check_choice("gp_solver_settings", "solver", solver, solvers)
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
