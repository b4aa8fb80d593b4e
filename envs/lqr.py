"""Discrete-time linear-quadratic regulators: infinite horizon (DARE) and finite horizon.

Cost convention (the original sliding-block code's, ``sliding_block/Sliding_Block.py`` and
``sliding_block/LQR.py`` of
github.com/sanjaythakur/Uncertainty-aware-Imitation-Learning-on-Multiple-Tasks-using-Bayesian-Neural-Networks):
the cost of step ``t`` is charged on the state *after* the step,

    c_t = s_{t+1}' Q s_{t+1} + u_t' R u_t,        J_T(s_0) = sum_{t=0}^{T-1} c_t.

Finite horizon. Write ``V_t(s) = s' P_t s`` for the optimal cost-to-go from step ``t``. Then
``P_T = 0`` and, with ``M_{t+1} = Q + P_{t+1}`` (the post-step state carries its own stage cost plus
what follows),

    V_t(s) = min_u (A s + B u)' M_{t+1} (A s + B u) + u' R u
    K_t    = (R + B' M_{t+1} B)^{-1} B' M_{t+1} A,          u_t = -K_t s_t
    P_t    = (A - B K_t)' M_{t+1} (A - B K_t) + K_t' R K_t  (Joseph form: symmetric by construction)

so the optimal episode cost from ``s_0`` is exactly ``s_0' P_0 s_0`` and the gains vary with ``t``
(``K_{T-1}`` is the one-step-greedy gain). This is *not* the textbook recursion with
``P_T = Q_f`` and stage cost on the pre-step state; that one charges ``s_0' Q s_0`` (a constant)
and nothing at the horizon, which shifts every gain by one step.

Infinite horizon. ``sum_{t>=0} s_{t+1}' Q s_{t+1} + u_t' R u_t`` differs from the textbook
``sum_{t>=0} s_t' Q s_t + u_t' R u_t`` by the constant ``s_0' Q s_0``, so both have the same optimal
stationary gain, the one from the discrete algebraic Riccati equation (DARE)

    X = A' X A - A' X B (R + B' X B)^{-1} B' X A + Q,   K = (R + B' X B)^{-1} B' X A,

which is what the original code's ``dlqr`` solved with scipy (its cost-to-go in the post-step
convention is ``X - Q``). scipy solves the DARE; the finite recursion is a short loop written here
because scipy has none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from checks import check_int, check_positive

__all__ = [
    "FiniteHorizonLQRSolution",
    "InfiniteHorizonLQRSolution",
    "compute_dare_residual",
    "discretise_zero_order_hold",
    "solve_finite_horizon_lqr",
    "solve_infinite_horizon_lqr",
]


def _check_system(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> tuple:
    a, b, q, r = (np.atleast_2d(np.asarray(m, dtype=np.float64)) for m in (a, b, q, r))
    num_states, num_inputs = b.shape
    if a.shape != (num_states, num_states):
        raise ValueError(f"LQR: A must be {num_states} x {num_states} to match B, got {a.shape}")
    if q.shape != (num_states, num_states) or r.shape != (num_inputs, num_inputs):
        raise ValueError(
            f"LQR: Q must be {num_states} x {num_states} and R {num_inputs} x {num_inputs}, got "
            f"{q.shape} and {r.shape}"
        )
    for name, m in (("A", a), ("B", b), ("Q", q), ("R", r)):
        if not np.isfinite(m).all():
            raise ValueError(f"LQR: {name} contains NaN or inf")
    if np.linalg.eigvalsh((r + r.T) / 2).min() <= 0:
        raise ValueError("LQR: R must be positive definite")
    if np.linalg.eigvalsh((q + q.T) / 2).min() < -1e-12 * max(1.0, np.abs(q).max()):
        raise ValueError("LQR: Q must be positive semi-definite")
    return a, b, q, r


def discretise_zero_order_hold(
    a_continuous: np.ndarray, b_continuous: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of ``ds/dt = A_c s + B_c u`` over a step ``dt``.

    Uses the block matrix exponential ``expm([[A_c, B_c], [0, 0]] dt) = [[A, B], [0, I]]``
    (Van Loan), i.e. ``A = e^{A_c dt}``, ``B = int_0^dt e^{A_c tau} d tau B_c``.

    Returns:
        ``(A, B)``, `S x S` and `S x U`.
    """
    a_c = np.atleast_2d(np.asarray(a_continuous, dtype=np.float64))
    b_c = np.atleast_2d(np.asarray(b_continuous, dtype=np.float64))
    num_states, num_inputs = b_c.shape
    if a_c.shape != (num_states, num_states):
        raise ValueError(f"discretise: A_c must be square and match B_c, got {a_c.shape}")
    dt = check_positive("discretise_zero_order_hold", "dt", dt)
    block = np.zeros((num_states + num_inputs, num_states + num_inputs))
    block[:num_states, :num_states] = a_c
    block[:num_states, num_states:] = b_c
    exp = expm(block * dt)
    return exp[:num_states, :num_states], exp[:num_states, num_states:]


@dataclass(frozen=True)
class InfiniteHorizonLQRSolution:
    """The stationary LQR gain and the DARE solution.

    Attributes:
        gain: `U x S` gain ``K``; the control is ``u = -K s``.
        dare_solution: `S x S` stabilising solution ``X`` of the DARE (pre-step convention).
        cost_to_go: `S x S` matrix ``X - Q``: the infinite-horizon cost ``s_0' (X - Q) s_0`` in the
            post-step convention of this module.
    """

    gain: np.ndarray
    dare_solution: np.ndarray
    cost_to_go: np.ndarray


@dataclass(frozen=True)
class FiniteHorizonLQRSolution:
    """Time-varying gains of the backward Riccati recursion (post-step cost, ``P_T = 0``).

    Attributes:
        gains: `T x U x S`; ``u_t = -gains[t] @ s_t`` is optimal at step ``t``.
        cost_to_go: `(T + 1) x S x S`; ``s' cost_to_go[t] s`` is the optimal remaining cost from
            step ``t`` (``cost_to_go[T] = 0``), so the optimal episode cost is
            ``s_0' cost_to_go[0] s_0``.
    """

    gains: np.ndarray
    cost_to_go: np.ndarray

    @property
    def horizon(self) -> int:
        """`T`, the number of steps the gains cover."""
        return self.gains.shape[0]


def solve_infinite_horizon_lqr(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray
) -> InfiniteHorizonLQRSolution:
    """Stationary discrete LQR gain from ``scipy.linalg.solve_discrete_are``.

    Args:
        a: `S x S` state matrix.
        b: `S x U` input matrix.
        q: `S x S` state cost (positive semi-definite).
        r: `U x U` input cost (positive definite).
    """
    a, b, q, r = _check_system(a, b, q, r)
    x = solve_discrete_are(a, b, q, r)
    x = (x + x.T) / 2
    gain = np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a)
    return InfiniteHorizonLQRSolution(gain=gain, dare_solution=x, cost_to_go=x - q)


def solve_finite_horizon_lqr(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, horizon: int
) -> FiniteHorizonLQRSolution:
    """Exactly optimal time-varying gains for ``horizon`` steps of post-step cost.

    See the module docstring for the recursion and why it differs from the textbook one.
    """
    a, b, q, r = _check_system(a, b, q, r)
    horizon = check_int("solve_finite_horizon_lqr", "horizon", horizon, minimum=1)
    num_states, num_inputs = b.shape
    gains = np.empty((horizon, num_inputs, num_states))
    cost_to_go = np.zeros((horizon + 1, num_states, num_states))
    for t in range(horizon - 1, -1, -1):
        m = q + cost_to_go[t + 1]
        gain = np.linalg.solve(r + b.T @ m @ b, b.T @ m @ a)
        closed = a - b @ gain
        p = closed.T @ m @ closed + gain.T @ r @ gain
        gains[t] = gain
        cost_to_go[t] = (p + p.T) / 2
    return FiniteHorizonLQRSolution(gains=gains, cost_to_go=cost_to_go)


def compute_dare_residual(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, x: np.ndarray
) -> np.ndarray:
    """Residual ``A'XA - X - A'XB (R + B'XB)^{-1} B'XA + Q`` of the DARE at ``X`` (`S x S`)."""
    a, b, q, r = _check_system(a, b, q, r)
    x = np.asarray(x, dtype=np.float64)
    return a.T @ x @ a - x - a.T @ x @ b @ np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a) + q
