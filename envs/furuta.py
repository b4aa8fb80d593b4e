"""A simulated Furuta (rotary inverted) pendulum: QUBE-Servo 2 mechanics on a stronger drive.

The paper's physical robot is not available, so this is a simulation with published rotary-pendulum
equations of motion and Quanser QUBE-Servo 2 mechanics and motor constants, driven at up to
``+-48 V`` instead of the stock ``+-10 V`` (see "Why this device" below). Contexts are tip weights
on the pendulum, 0 to 100 g.

Coordinates and convention. ``theta`` is the arm angle about the vertical motor axis, ``alpha`` the
pendulum angle about the arm axis, **``alpha = 0`` upright** and ``alpha = +-pi`` hanging down;
positive ``alpha`` tilts the pendulum in the direction of positive arm motion. The internal state is
``[theta, alpha, theta_dot, alpha_dot]`` with unwrapped angles.

Model (Cazzolato & Prime 2011, "On the dynamics of the Furuta pendulum", with a thin pendulum
whose inertia about its own long axis is zero, as in the Quanser workbook). With
``a = J_r + M L_r^2``, ``b = J_p`` (pendulum inertia about its pivot, tip weight included),
``c = M l L_r`` and ``g_c = M g l`` (``M`` pendulum mass with tip, ``l`` its centre-of-mass distance
from the pivot), the Lagrangian is

    L = 1/2 (a + b sin^2 alpha) theta_dot^2 + c cos(alpha) theta_dot alpha_dot + 1/2 b alpha_dot^2
        - g_c cos(alpha)

and the equations of motion are

    (a + b s^2) theta_dd + c cos(alpha) alpha_dd
        = tau - D_r theta_dot - 2 b s cos(alpha) theta_dot alpha_dot + c s alpha_dot^2
    c cos(alpha) theta_dd + b alpha_dd = g_c s + b s cos(alpha) theta_dot^2 - D_p alpha_dot

with ``s = sin(alpha)``. The DC motor (armature inductance neglected) gives
``tau = k (V - k theta_dot) / R_m`` (torque and back-EMF constants equal in SI units). Total energy
``E = 1/2 q_dot' M(q) q_dot + g_c cos(alpha)`` obeys ``dE/dt = tau theta_dot - D_r theta_dot^2 -
D_p alpha_dot^2``, so with no damping and no motor current (``motor_constant = 0``; a motor held at
0 V still brakes through its back-EMF) it is conserved: with the default integrator the relative
drift ``|E(t) - E(0)| / g_c`` stays below ``1e-6`` over 10 s (tested).

Integration: the voltage is held over each control period ``dt = 0.01 s`` (100 Hz control) and the
ODE is integrated with classical RK4 in ``num_substeps = 10`` sub-steps (1 ms). Written here rather
than with ``scipy.integrate`` because it runs vectorised over a batch of rows with different
parameters at a fixed step, which makes single and batched stepping bit-identical.

Parameters (QUBE-Servo 2 datasheet / workbook values except the voltage limit): motor
``R_m = 8.4 ohm``, ``k = 0.042 N m / A``; rotor plus hub inertia ``4.0e-6 + 6.53e-7 kg m^2``; arm
``0.095 kg``, ``0.085 m`` (a uniform rod pivoted at its end: ``J_r = m_r L_r^2 / 3 + hub``);
pendulum ``0.024 kg``, ``0.129 m`` (uniform rod, ``J_p = m_p L_p^2 / 3``); viscous damping
``D_r = 2.7e-4``, ``D_p = 5e-5 N m s / rad`` (the values of a published QUBE-Servo 2 simulator
configuration; the workbook's larger values make the pendulum ring down in well under a second,
unlike the device); voltage saturated at ``+-48 V``. A tip weight of mass ``m_t`` is a point mass
at the pendulum's end.

Contexts (labels "0".."6"; pendulum inertia about the pivot; ``context=None`` is "0"):

    tip (g)        0          10         20         35         50         70         100
    J_p (kg m^2)   1.3313e-4  2.9954e-4  4.6595e-4  7.1557e-4  9.6518e-4  1.2980e-3  1.7972e-3

a 13.5x range of inertia. Any tip weight from 0 to 1 kg is a context, and every other device
parameter may vary within the bounds of :class:`FurutaContextFamily`.
``distance(c, training) = min_j |log(J_p(c) / J_p(j))|`` (contexts that differ only in other
parameters are at distance 0 under this measure).

Why this device. A tip weight changes the pendulum's own dynamics very little (its natural frequency
``sqrt(M g l / J_p)`` moves by at most ``sqrt(1.5)`` between a bare rod and a point mass); what
makes it matter is its coupling to the arm: the tip's inertia at the arm's end relative to the arm's
(``m_t L_r^2 / J_r``, 0 to 3.1 here) and the reaction torque the swinging pendulum puts on the motor
(about ``M g L_r``). A controller built for a light pendulum commands too little torque, too late,
for a heavy one. The stock ``+-10 V`` amplifier (stall torque 0.05 N m) cannot swing up and hold a
heavy tip, and the tips it can handle are too similar for imitation to fail between them; the
QUBE amplifier's maximum, ``+-15 V``, still fails from about 30 g on (measure it with
:func:`compute_swing_up_success` on the expert's episodes in contexts with
``voltage_limit=15.0``). At ``+-48 V`` (stall torque 0.24 N m at 5.7 A, beyond the QUBE's amplifier
and its motor's continuous rating: this stands for a stronger direct-drive actuator on the same
mechanics) the expert swings up and balances every listed context,
and the contexts have structure (``benchmarks/bench_furuta_transfer.py``,
``benchmarks/results/furuta_transfer.json``): the expert *built for* 0 g succeeds on 0, 10, 20 g and
in 72%, 16%, 8%, 0% of episodes with 35, 50, 70, 100 g (50 per cell); a BBB policy imitating the 0 g
expert (40 DART demonstrations, ``action_noise=0.2``, 8 evaluation episodes per context) swings up
0..20 g, 62% of 35 g episodes and none from 50 g on, its mean sigma_t rising from 0.0023 to 0.0097
where it fails; one imitating 35 g swings up 0..50 g and fails on 70 and 100 g with 7-10x the
uncertainty; one imitating 70 g swings up 70 g and, oddly, 0 g, half of the 50 g episodes and none
of 10..35 g or 100 g, with 3.5-6.7x the uncertainty there. Experts for heavy tips transfer to
lighter ones more easily than the other way round (as for LQR, too much gain is presumably tolerated
better than too little), and the policy imitating 100 g swings up every context with flat
uncertainty.

Action: normalised voltage ``a`` in ``[-1, 1]``; the motor gets ``V = clip(a) * voltage_limit``.

Observation (``observation``): ``"trig"`` (default) ``[cos theta, sin theta, cos alpha, sin alpha,
theta_dot, alpha_dot]``, continuous through the hanging-down start; ``"state"`` gives
``[theta, alpha, theta_dot, alpha_dot]`` with both angles wrapped to ``[-pi, pi)``.
``observe_context=True`` appends the tip mass. The velocity bounds of the Box follow from energy:
the motor delivers at most ``V^2 / (4 R_m)`` of mechanical power, so the kinetic energy after
``t`` seconds is at most ``T_0 + 2 g_c + t V^2 / (4 R_m)`` and ``|q_dot|^2`` at most twice that over
the smallest eigenvalue of ``M(q)`` (bounded below by ``(ab - c^2) / (a + 2b)``).

Reward ``= -c_t`` with the post-step cost

    c_t = w_alpha (1 - cos alpha) + w_theta (1 - cos theta)
          + w_velocity (theta_dot^2 + alpha_dot^2) + w_voltage V^2

(defaults 1, 0.1, 1e-3, 1e-3; 0 when balanced upright at the centre, about 2 hanging down).
Episodes last ``horizon = 400`` steps (4 s) and never terminate. Reset: hanging down,
``theta, alpha - pi, theta_dot, alpha_dot`` each ``U(-0.05, 0.05)`` (``initial_noise``).

Expert (:class:`FurutaSwingUpExpert`): energy-based swing-up (arm acceleration from the energy
error, through the context's computed-torque model) switching to discrete LQR; see its
docstring. It succeeded in all of 1,000 seeded episodes on every listed context (first
``|alpha| < 0.2`` after a median 0.46..0.51 s, 1.43 s with 100 g;
``benchmarks/bench_low_dim_envs.py``).
Success (:func:`compute_swing_up_success`): ``|alpha| < 0.2 rad`` at every step of the last 2 s of
the episode.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import numpy as np

from checks import check_bool, check_choice, check_int, check_number, check_positive
from envs.batched import LockstepBatchedEnv, SingleRowEnv
from envs.contexts import Context, ListedContextFamily, resolve_contexts
from envs.domains import DomainBase, register_domain, replace_config
from envs.lqr import (
    InfiniteHorizonLQRSolution,
    discretise_zero_order_hold,
    solve_infinite_horizon_lqr,
)
from envs.rendering import Canvas

__all__ = [
    "FurutaBatchedEnv",
    "FurutaConfig",
    "FurutaContextFamily",
    "FurutaDomain",
    "FurutaDynamics",
    "FurutaEnv",
    "FurutaExpertConfig",
    "FurutaSwingUpExpert",
    "compute_furuta_energy",
    "compute_furuta_linearisation",
    "compute_pendulum_angles",
    "compute_pendulum_inertia",
    "compute_swing_up_success",
    "evaluate_furuta_derivatives",
    "step_furuta_states",
]

DOMAIN_NAME = "Furuta"
ENV_ID = "unsure/Furuta-v1"
GRAVITY = 9.81  # m / s^2
_OBSERVATIONS = ("trig", "state")

# Device parameters; a context records all of them (see FurutaContextFamily). Read-only.
_DEFAULT_PARAMETERS = MappingProxyType(
    {
        "arm_damping": 2.7e-4,
        "arm_length": 0.085,
        "arm_mass": 0.095,
        "hub_inertia": 4.653e-6,  # rotor 4.0e-6 + hub disc 0.5 * 0.0106 kg * (0.0111 m)^2
        "motor_constant": 0.042,
        "motor_resistance": 8.4,
        "pendulum_damping": 5e-5,
        "pendulum_length": 0.129,
        "pendulum_mass": 0.024,
        "tip_mass": 0.0,
        "voltage_limit": 48.0,
    }
)
# Physical bounds of every parameter (SI units), FurutaContextFamily's docstring says why.
_PARAMETER_BOUNDS = MappingProxyType(
    {
        "arm_damping": (0.0, 2.7e-3),
        "arm_length": (0.05, 0.4),
        "arm_mass": (0.04, 1.0),
        "hub_inertia": (0.0, 1e-4),
        "motor_constant": (0.0, 0.084),
        "motor_resistance": (4.2, 16.8),
        "pendulum_damping": (0.0, 5e-4),
        "pendulum_length": (0.05, 0.5),
        "pendulum_mass": (0.005, 0.25),
        "tip_mass": (0.0, 1.0),
        "voltage_limit": (1.0, 48.0),
    }
)
_LISTED_TIP_MASSES = (0.0, 0.01, 0.02, 0.035, 0.05, 0.07, 0.1)


@dataclass(frozen=True, kw_only=True)
class FurutaConfig:
    """Options of the Furuta environment (everything except the context)."""

    dt: float = 0.01
    """Control period in seconds (100 Hz)."""
    num_substeps: int = 10
    """RK4 sub-steps per control period."""
    horizon: int = 400
    """Steps per episode (4 s)."""
    observation: str = "trig"
    """``"trig"`` (cos/sin of both angles and the velocities) or ``"state"`` (wrapped angles)."""
    observe_context: bool = False
    """Append the tip mass to the observation."""
    pendulum_angle_cost: float = 1.0
    """``w_alpha``: weight of ``1 - cos(alpha)``."""
    arm_angle_cost: float = 0.1
    """``w_theta``: weight of ``1 - cos(theta)``."""
    velocity_cost: float = 1e-3
    """``w_velocity``: weight of ``theta_dot^2 + alpha_dot^2``."""
    voltage_cost: float = 1e-3
    """``w_voltage``: weight of ``V^2`` (volts)."""
    initial_noise: float = 0.05
    """Half-width of the uniform noise on each state component at a seeded reset."""
    initial_speed_bound: float = 20.0
    """Largest ``|theta_dot|``, ``|alpha_dot|`` allowed in an explicit initial state (rad/s)."""

    def __post_init__(self) -> None:
        owner = "FurutaConfig"
        for name in ("num_substeps", "horizon"):
            check_int(owner, name, getattr(self, name), minimum=1)
        check_choice(owner, "observation", self.observation, _OBSERVATIONS)
        check_bool(owner, "observe_context", self.observe_context)
        for name in ("dt", "initial_speed_bound"):
            check_positive(owner, name, getattr(self, name))
        for name in (
            "pendulum_angle_cost",
            "arm_angle_cost",
            "velocity_cost",
            "voltage_cost",
            "initial_noise",
        ):
            check_number(owner, name, getattr(self, name), minimum=0)

    @property
    def observation_dim(self) -> int:
        """`O`: 6 (trig) or 4 (state), plus 1 with the tip mass."""
        return (6 if self.observation == "trig" else 4) + int(self.observe_context)


# -- contexts -----------------------------------------------------------------------------------
def compute_pendulum_inertia(context: Context) -> float:
    """``J_p``: the pendulum's inertia about its pivot (uniform rod plus point tip), kg m^2."""
    length = context["pendulum_length"]
    return context["pendulum_mass"] * length**2 / 3.0 + context["tip_mass"] * length**2


class FurutaContextFamily(ListedContextFamily):
    """Tip weights on the QUBE-Servo 2 pendulum (see the module docstring for the table).

    A context records every device parameter (``parameter_names``); :meth:`make_context` fills in
    the defaults for those not given, so ``make_context(tip_mass=0.01)`` is the device with a 10 g
    weight. ``distance`` is ``min_j |log(J_p / J_p,j)|``.

    Bounds (inclusive, SI units; the default in brackets):

    ==================  ==============  ==========  ===========================================
    parameter           bounds          default     why
    ==================  ==============  ==========  ===========================================
    tip_mass            0 .. 1 kg       0           10x the heaviest listed tip
    pendulum_mass       0.005 .. 0.25   0.024       about /5 .. x10
    pendulum_length     0.05 .. 0.5 m   0.129
    arm_mass            0.04 .. 1 kg    0.095       a lighter arm under a 1 kg tip needs a
                                                    finer integration step
    arm_length          0.05 .. 0.4 m   0.085
    hub_inertia         0 .. 1e-4       4.653e-6    kg m^2
    motor_constant      0 .. 0.084      0.042       N m / A; 0 is no motor; up to twice the QUBE's
    motor_resistance    4.2 .. 16.8     8.4         ohm; half to twice the QUBE's
    arm_damping         0 .. 2.7e-3     2.7e-4      N m s / rad; 0 to 10x
    pendulum_damping    0 .. 5e-4       5e-5        N m s / rad; 0 to 10x
    voltage_limit       1 .. 48 V       48
    ==================  ==============  ==========  ===========================================

    The bounds keep every combination integrable at the default step (RK4, 1 ms): a test runs all
    2,048 corners of the box for a whole episode of alternating full-voltage pushes and checks
    that the states stay finite. A motor much stronger, or an arm much lighter, than these spins
    the arm faster than a 1 ms step resolves (``FloatingPointError`` from the dynamics).
    """

    domain = DOMAIN_NAME
    parameter_names = tuple(sorted(_DEFAULT_PARAMETERS))
    parameter_bounds = _PARAMETER_BOUNDS
    default_label = "0"

    def _listed_params(self) -> Iterable[tuple[str, Mapping[str, float]]]:
        return ((str(i), {"tip_mass": m}) for i, m in enumerate(_LISTED_TIP_MASSES))

    def default_params(self, params: Mapping[str, float]) -> dict[str, float]:
        """The device's parameters with ``params`` replacing some of them."""
        return {**_DEFAULT_PARAMETERS, **params}

    def distance(self, context: Any, training: Iterable[Any]) -> float:
        """``min_j |log(J_p(context) / J_p(training_j))|`` (``ValueError`` if none are given)."""
        inertia = compute_pendulum_inertia(self.resolve(context))
        others = [compute_pendulum_inertia(self.resolve(c)) for c in training]
        if not others:
            raise ValueError("Furuta.distance: no training contexts given")
        return min(abs(math.log(inertia / j)) for j in others)


# -- dynamics -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class FurutaDynamics:
    """Per-row model constants of `B` pendulums (each field is a `B` array).

    Attributes:
        a: ``J_r + M L_r^2``.
        b: ``J_p``, the pendulum inertia about its pivot.
        c: ``M l L_r``.
        g_c: ``M g l``.
        arm_friction: ``D_r + k^2 / R_m``: viscous plus back-EMF damping of the arm.
        pendulum_friction: ``D_p``.
        torque_per_volt: ``k / R_m``.
        voltage_limit: the saturation voltage.
        max_power: ``V_max^2 / (4 R_m)`` (0 without a motor), the most mechanical power the motor
            can deliver.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    g_c: np.ndarray
    arm_friction: np.ndarray
    pendulum_friction: np.ndarray
    torque_per_volt: np.ndarray
    voltage_limit: np.ndarray
    max_power: np.ndarray

    @classmethod
    def from_contexts(cls, contexts: Sequence[Context]) -> FurutaDynamics:
        """Constants of validated Furuta contexts, one row each."""
        p = {name: np.array([c[name] for c in contexts]) for name in _DEFAULT_PARAMETERS}
        total_mass = p["pendulum_mass"] + p["tip_mass"]
        first_moment = (
            p["pendulum_mass"] * p["pendulum_length"] / 2 + p["tip_mass"] * p["pendulum_length"]
        )  # M l
        arm_inertia = p["arm_mass"] * p["arm_length"] ** 2 / 3 + p["hub_inertia"]
        k, resistance = p["motor_constant"], p["motor_resistance"]
        return cls(
            a=arm_inertia + total_mass * p["arm_length"] ** 2,
            b=p["pendulum_mass"] * p["pendulum_length"] ** 2 / 3
            + p["tip_mass"] * p["pendulum_length"] ** 2,
            c=first_moment * p["arm_length"],
            g_c=first_moment * GRAVITY,
            arm_friction=p["arm_damping"] + k * k / resistance,
            pendulum_friction=p["pendulum_damping"],
            torque_per_volt=k / resistance,
            voltage_limit=p["voltage_limit"],
            max_power=np.where(k > 0, p["voltage_limit"] ** 2 / (4 * resistance), 0.0),
        )


def evaluate_furuta_derivatives(
    theta_dot: np.ndarray,
    alpha: np.ndarray,
    alpha_dot: np.ndarray,
    torque: np.ndarray,
    dyn: FurutaDynamics,
) -> tuple[np.ndarray, np.ndarray]:
    """Angular accelerations ``(theta_dd, alpha_dd)`` (each `B`) from the equations of motion.

    ``torque`` is the motor's voltage term ``k V / R_m``; the back-EMF part is in
    ``dyn.arm_friction``. ``theta`` does not enter (the arm axis is vertical).
    """
    s, co = np.sin(alpha), np.cos(alpha)
    b, c = dyn.b, dyn.c
    bsc = b * s * co
    m11 = dyn.a + b * s * s
    m12 = c * co
    r1 = torque - dyn.arm_friction * theta_dot - 2.0 * bsc * alpha_dot * theta_dot
    r1 += c * s * alpha_dot * alpha_dot
    r2 = bsc * theta_dot * theta_dot + dyn.g_c * s - dyn.pendulum_friction * alpha_dot
    det = m11 * b - m12 * m12
    return (b * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


def step_furuta_states(
    states: np.ndarray, voltages: np.ndarray, dyn: FurutaDynamics, dt: float, num_substeps: int
) -> np.ndarray:
    """One control period of states `B x 4`: RK4 in ``num_substeps`` sub-steps, voltage held."""
    theta, alpha, theta_dot, alpha_dot = (states[:, i].copy() for i in range(4))
    torque = dyn.torque_per_volt * voltages
    h = dt / num_substeps
    half, sixth = h / 2, h / 6
    for _ in range(num_substeps):
        k1t, k1a = evaluate_furuta_derivatives(theta_dot, alpha, alpha_dot, torque, dyn)
        td2, ad2 = theta_dot + half * k1t, alpha_dot + half * k1a
        k2t, k2a = evaluate_furuta_derivatives(td2, alpha + half * alpha_dot, ad2, torque, dyn)
        td3, ad3 = theta_dot + half * k2t, alpha_dot + half * k2a
        k3t, k3a = evaluate_furuta_derivatives(td3, alpha + half * ad2, ad3, torque, dyn)
        td4, ad4 = theta_dot + h * k3t, alpha_dot + h * k3a
        k4t, k4a = evaluate_furuta_derivatives(td4, alpha + h * ad3, ad4, torque, dyn)
        theta = theta + sixth * (theta_dot + 2.0 * (td2 + td3) + td4)
        alpha = alpha + sixth * (alpha_dot + 2.0 * (ad2 + ad3) + ad4)
        theta_dot = theta_dot + sixth * (k1t + 2.0 * (k2t + k3t) + k4t)
        alpha_dot = alpha_dot + sixth * (k1a + 2.0 * (k2a + k3a) + k4a)
    return np.stack([theta, alpha, theta_dot, alpha_dot], axis=1)


def compute_furuta_energy(states: np.ndarray, dyn: FurutaDynamics) -> np.ndarray:
    """Total mechanical energy `B` (J), zero potential at the pivot height, of states `B x 4`."""
    alpha, theta_dot, alpha_dot = states[:, 1], states[:, 2], states[:, 3]
    s, co = np.sin(alpha), np.cos(alpha)
    kinetic = 0.5 * (dyn.a + dyn.b * s * s) * theta_dot**2 + dyn.c * co * theta_dot * alpha_dot
    return kinetic + 0.5 * dyn.b * alpha_dot**2 + dyn.g_c * co


def compute_furuta_linearisation(context: Context) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time ``(A_c 4 x 4, B_c 4 x 1)`` about upright rest, input in volts."""
    dyn = FurutaDynamics.from_contexts([FurutaContextFamily().resolve(context)])
    a, b, c = dyn.a[0], dyn.b[0], dyn.c[0]
    inverse_mass = np.linalg.inv(np.array([[a, c], [c, b]]))
    stiffness = np.array([[0.0, 0.0], [0.0, dyn.g_c[0]]])
    damping = np.diag([dyn.arm_friction[0], dyn.pendulum_friction[0]])
    a_c = np.zeros((4, 4))
    a_c[:2, 2:] = np.eye(2)
    a_c[2:, :2] = inverse_mass @ stiffness
    a_c[2:, 2:] = -inverse_mass @ damping
    b_c = np.zeros((4, 1))
    b_c[2:, 0] = inverse_mass @ np.array([dyn.torque_per_volt[0], 0.0])
    return a_c, b_c


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _velocity_bound(dyn: FurutaDynamics, config: FurutaConfig) -> np.ndarray:
    """Bound `B` on ``|theta_dot|`` and ``|alpha_dot|`` within the horizon (module docstring)."""
    lambda_min = (dyn.a * dyn.b - dyn.c**2) / (dyn.a + 2 * dyn.b)  # <= smallest eig of M(q)
    speed = max(float(config.initial_speed_bound), float(config.initial_noise))
    initial_kinetic = 0.5 * (dyn.a + 2 * dyn.b) * 2 * speed**2  # lambda_max(M) <= trace(M)
    duration = config.horizon * config.dt
    kinetic = initial_kinetic + 2 * dyn.g_c + dyn.max_power * duration
    # 10% margin for the integrator's (tiny) energy error.
    return 1.1 * np.sqrt(2 * kinetic / lambda_min)


class FurutaBatchedEnv(LockstepBatchedEnv):
    """`B` Furuta pendulums (contexts may differ) integrated together, vectorised over rows."""

    state_dim = 4
    action_dim = 1

    def __init__(self, contexts: Sequence[Any], config: FurutaConfig | None = None) -> None:
        config = FurutaConfig() if config is None else config
        contexts = resolve_contexts(FurutaContextFamily(), contexts)
        super().__init__(contexts, horizon=config.horizon)
        self.config = config
        self.dynamics = FurutaDynamics.from_contexts(contexts)
        self.tip_masses = np.array([c["tip_mass"] for c in contexts])

    def _sample_initial_state(self, row: int, rng: np.random.Generator) -> np.ndarray:
        noise = self.config.initial_noise
        return np.array([0.0, np.pi, 0.0, 0.0]) + rng.uniform(-noise, noise, size=4)

    def _check_initial_states(self, states: np.ndarray) -> None:
        bound = max(self.config.initial_speed_bound, self.config.initial_noise)
        if np.abs(states[:, 2:]).max() > bound:
            raise ValueError(
                f"Furuta: initial speeds must be at most {bound} rad/s (initial_speed_bound), got "
                f"{np.abs(states[:, 2:]).max():.6g}"
            )

    def _advance(self, states: np.ndarray, actions: np.ndarray):
        action = np.maximum(actions[:, 0], -1.0)
        np.minimum(action, 1.0, out=action)
        voltage = action * self.dynamics.voltage_limit
        cfg = self.config
        next_states = step_furuta_states(states, voltage, self.dynamics, cfg.dt, cfg.num_substeps)
        theta, alpha, theta_dot, alpha_dot = (next_states[:, i] for i in range(4))
        cost = cfg.pendulum_angle_cost * (1.0 - np.cos(alpha))
        cost += cfg.arm_angle_cost * (1.0 - np.cos(theta))
        cost += cfg.velocity_cost * (theta_dot * theta_dot + alpha_dot * alpha_dot)
        cost += cfg.voltage_cost * (voltage * voltage)
        if not np.isfinite(next_states).all():
            raise FloatingPointError("Furuta: the integration produced NaN or inf")
        return next_states, -cost, None

    def _observe(self, states: np.ndarray) -> np.ndarray:
        theta, alpha = states[:, 0], states[:, 1]
        if self.config.observation == "trig":
            columns = [np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)]
        else:
            columns = [_wrap(theta), _wrap(alpha)]
        columns += [states[:, 2], states[:, 3]]
        if self.config.observe_context:
            columns.append(self.tip_masses)
        return np.stack(columns, axis=1)


def compute_pendulum_angles(observations: np.ndarray, config: FurutaConfig) -> np.ndarray:
    """Wrapped pendulum angles ``alpha`` in ``[-pi, pi)`` from observations `... x O`."""
    obs = np.asarray(observations, dtype=np.float64)
    if obs.shape[-1] != config.observation_dim:
        raise ValueError(
            f"Furuta: observations must end in {config.observation_dim} features, got {obs.shape}"
        )
    if config.observation == "trig":
        return np.arctan2(obs[..., 3], obs[..., 2])
    return _wrap(obs[..., 1])


def compute_swing_up_success(
    observations: np.ndarray,
    config: FurutaConfig,
    *,
    angle: float = 0.2,
    duration: float = 2.0,
) -> np.ndarray:
    """Whether each episode ended balanced: ``|alpha| < angle`` over the last ``duration`` seconds.

    Args:
        observations: `B x (T + 1) x O` observations of whole episodes (including the final one).
        config: the env options they were recorded with.
        angle: largest allowed ``|alpha|`` (rad) in the final window.
        duration: length of the final window in seconds (``round(duration / dt)`` observations).

    Returns:
        `B` booleans.
    """
    alphas = compute_pendulum_angles(observations, config)
    num_final = round(duration / config.dt)
    if alphas.ndim != 2 or alphas.shape[1] < num_final:
        raise ValueError(
            f"compute_swing_up_success: need B x (T + 1) observations with T + 1 >= {num_final}, "
            f"got {alphas.shape}"
        )
    return (np.abs(alphas[:, -num_final:]) < angle).all(axis=1)


# -- the Gymnasium env --------------------------------------------------------------------------
class FurutaEnv(SingleRowEnv):
    """``unsure/Furuta-v1``: one simulated pendulum, QUBE-Servo 2 mechanics (module docstring).

    Args:
        context: any form of :func:`envs.contexts.resolve_context` (a ``Context``, an index, a
            label ``"0"``..``"6"``, a mapping of parameters with defaults for the rest), or
            ``None`` for the device without a tip weight.
        **options: fields of :class:`FurutaConfig`.
    """

    def __init__(
        self,
        context: Any = None,
        render_mode: str | None = None,
        **options: Any,
    ) -> None:
        self.config = replace_config(FurutaConfig(), options, "FurutaEnv")
        # One frame per control step, played in real time.
        self._set_render_mode(render_mode, render_fps=1.0 / self.config.dt)
        self.context = FurutaContextFamily().resolve(context)
        self._batch = FurutaBatchedEnv([self.context], self.config)
        speed = float(_velocity_bound(self._batch.dynamics, self.config)[0])
        if self.config.observation == "trig":
            high = np.array([1.0, 1.0, 1.0, 1.0, speed, speed])
        else:
            high = np.array([np.pi, np.pi, speed, speed])
        low = -high
        if self.config.observe_context:
            tip = self.context["tip_mass"]
            low, high = np.append(low, 0.0), np.append(high, max(1.0, 2.0 * tip))
        self.observation_space = gym.spaces.Box(low=low, high=high, dtype=np.float64)
        self.action_space = gym.spaces.Box(low=-1.0, high=1.0, shape=(1,), dtype=np.float64)

    def _render_frame(self, state: np.ndarray) -> np.ndarray:
        """Two views side by side: from above (the arm swings about the motor axis) and along the
        arm from its tip (the pendulum swings about the arm, upright is up; the grey line marks
        upright). The pendulum is blue, the arm black, the tip weight a red disc whose size grows
        with its mass; lengths are to the context's scale."""
        height, width = _FRAME_SIZE
        canvas = Canvas(height, width, _WHITE)
        theta, alpha = float(state[0]), float(state[1])
        arm, pendulum = self.context["arm_length"], self.context["pendulum_length"]
        tip_radius = 3.0 + 6.0 * min(self.context["tip_mass"] / 0.1, 1.0)
        panel = width / 2.0
        canvas.rectangle(panel - 1, 0, panel + 1, height, _LIGHT_GREY)
        # Above: x right, y up on the page; the pendulum's horizontal part lies along the arm's
        # direction of positive motion.
        centre = np.array([panel / 2.0, height / 2.0])
        scale = 0.42 * min(panel, height) / (arm + pendulum)
        radial = np.array([math.cos(theta), -math.sin(theta)])
        tangent = np.array([-math.sin(theta), -math.cos(theta)])
        pivot = centre + scale * arm * radial
        tip = pivot + scale * pendulum * math.sin(alpha) * tangent
        canvas.disc(tuple(centre), 10.0, _GREY)
        canvas.segment(tuple(centre), tuple(pivot), 6.0, _BLACK)
        canvas.segment(tuple(pivot), tuple(tip), 4.0, _BLUE)
        canvas.disc(tuple(tip), tip_radius, _RED)
        # Along the arm: the pivot in the middle, the pendulum at angle alpha from upright.
        pivot = np.array([1.5 * panel, height / 2.0])
        scale = 0.42 * min(panel, height) / pendulum
        canvas.segment(tuple(pivot), (pivot[0], pivot[1] - scale * pendulum), 1.0, _LIGHT_GREY)
        tip = pivot + scale * pendulum * np.array([math.sin(alpha), -math.cos(alpha)])
        canvas.segment(tuple(pivot), tuple(tip), 4.0, _BLUE)
        canvas.disc(tuple(tip), tip_radius, _RED)
        canvas.disc(tuple(pivot), 6.0, _BLACK)
        return canvas.frame


_FRAME_SIZE = (240, 480)
_WHITE, _LIGHT_GREY, _GREY = (255, 255, 255), (200, 200, 200), (120, 120, 120)
_BLACK, _BLUE, _RED = (20, 20, 20), (50, 100, 200), (200, 60, 50)


# -- expert -------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class FurutaExpertConfig:
    """Hyperparameters of :class:`FurutaSwingUpExpert`.

    One setting serves every listed context (the context enters through its model, see the
    expert's docstring). The defaults were chosen by a grid search over ``pump_acceleration``,
    ``energy_gain``, ``arm_frequency``, ``energy_target`` and ``catch_angle`` for the smallest
    success rate over the listed contexts at ``+-48 V`` (24 episodes each; all 1.0 here).
    """

    catch_angle: float = 0.5
    """Use LQR when ``|alpha| <`` this (rad), the energy swing-up otherwise."""
    pump_acceleration: float = 4.0
    """Largest pivot acceleration the energy pump asks for, in units of ``g``: the arm's angular
    acceleration is at most ``pump_acceleration * g / L_r`` (Astrom & Furuta's ``n g``)."""
    energy_gain: float = 3.0
    """Pump command per unit of relative energy error (``(E_target - E_p) / (M g l)``) times the
    normalised pendulum speed ``alpha_dot cos(alpha) / omega_p`` (saturates at 1)."""
    energy_target: float = 0.0
    """Target pendulum energy above upright rest, in units of ``M g l``."""
    arm_frequency: float = 4.0
    """Natural frequency (rad/s) of the weak PD term that pulls the arm back to the centre during
    the swing-up."""
    arm_damping: float = 0.7
    """Damping ratio of that PD term."""
    lqr_state_cost: tuple[float, float, float, float] = (1.0, 10.0, 0.1, 0.1)
    """Diagonal of the LQR state cost on ``[theta, alpha, theta_dot, alpha_dot]``."""
    lqr_voltage_cost: float = 1.0
    """LQR input cost (per volt squared)."""

    def __post_init__(self) -> None:
        owner = "FurutaExpertConfig"
        if not isinstance(self.lqr_state_cost, tuple):
            raise TypeError(f"{owner}: lqr_state_cost must be a tuple of 4 numbers")
        if len(self.lqr_state_cost) != 4:
            raise ValueError(f"{owner}: lqr_state_cost needs 4 entries")
        for f in fields(self):
            values = getattr(self, f.name)
            for value in values if isinstance(values, tuple) else (values,):
                check_number(owner, f.name, value, minimum=0)
        check_positive(owner, "lqr_voltage_cost", self.lqr_voltage_cost)


class FurutaSwingUpExpert:
    """Energy-based swing-up switching to LQR about upright, built for one context.

    Swing-up (Astrom & Furuta 2000, "Swinging up a pendulum by energy control"): the pendulum
    energy ``E_p = 1/2 J_p alpha_dot^2 + M g l (cos alpha - 1)`` (zero upright at rest, with this
    context's ``J_p`` and ``M g l``) changes at the rate ``-M l L_r cos(alpha) alpha_dot
    theta_dd`` when the arm accelerates, so the arm is asked for the acceleration

        theta_dd* = u_max sat(k (E_target - E_p) / (M g l) * (-alpha_dot cos(alpha) / omega_p))
                    - omega_a^2 theta - 2 zeta_a omega_a theta_dot

    with ``u_max = pump_acceleration * g / L_r`` and ``omega_p = sqrt(M g l / J_p)``: energy is
    pumped in while it is short and taken out once it overshoots, smoothly near the target (the
    proportional form avoids the arm slamming that a bang-bang pump causes), and the weak PD
    term keeps the arm from running away. The acceleration is turned into a voltage by the
    context's computed-torque inverse (exact while the voltage does not saturate). So the
    expert is context-specific through its model: the same law built for another tip weight
    commands the wrong torques, which is what makes far contexts fail (module docstring).

    Balance: discrete LQR on the zero-order-hold discretisation of the linearisation about upright
    at the control rate (``scipy.linalg.solve_discrete_are``), used while ``|alpha| <
    catch_angle``. The switch depends only on the current state, so the expert is stateless.

    Output: normalised voltage ``V / voltage_limit`` clipped to ``[-1, 1]``.

    Attributes:
        context: the context it was built for.
        config: the env options it assumes (control rate, observation layout).
        expert_config: its :class:`FurutaExpertConfig`.
        lqr: the :class:`~envs.lqr.InfiniteHorizonLQRSolution` (gain in volts per state unit).
        a, b: the discrete linearised system it was designed on.
    """

    def __init__(
        self,
        context: Any,
        config: FurutaConfig | None = None,
        expert_config: FurutaExpertConfig | None = None,
    ) -> None:
        self.context = FurutaContextFamily().resolve(context)
        if self.context["motor_constant"] <= 0:
            raise ValueError("FurutaSwingUpExpert: the context has no motor (motor_constant = 0)")
        self.config = FurutaConfig() if config is None else config
        self.expert_config = FurutaExpertConfig() if expert_config is None else expert_config
        self._dyn = FurutaDynamics.from_contexts([self.context])
        a_c, b_c = compute_furuta_linearisation(self.context)
        self.a, self.b = discretise_zero_order_hold(a_c, b_c, self.config.dt)
        ec = self.expert_config
        self.lqr: InfiniteHorizonLQRSolution = solve_infinite_horizon_lqr(
            self.a, self.b, np.diag(ec.lqr_state_cost), np.array([[float(ec.lqr_voltage_cost)]])
        )
        self._gain = self.lqr.gain[0]
        self._max_accel = ec.pump_acceleration * GRAVITY / self.context["arm_length"]
        self._pendulum_frequency = float(np.sqrt(self._dyn.g_c[0] / self._dyn.b[0]))

    def _decode(self, obs: np.ndarray) -> tuple[np.ndarray, ...]:
        if self.config.observation == "trig":
            theta = np.arctan2(obs[:, 1], obs[:, 0])
            alpha = np.arctan2(obs[:, 3], obs[:, 2])
            return theta, alpha, obs[:, 4], obs[:, 5]
        return _wrap(obs[:, 0]), _wrap(obs[:, 1]), obs[:, 2], obs[:, 3]

    def compute_voltages(self, observations: np.ndarray) -> np.ndarray:
        """Unsaturated voltages `B` for observations `B x O`."""
        obs = np.asarray(observations, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.config.observation_dim:
            raise ValueError(
                f"FurutaSwingUpExpert: observations must be B x {self.config.observation_dim}, got "
                f"{obs.shape}"
            )
        theta, alpha, theta_dot, alpha_dot = self._decode(obs)
        dyn, ec = self._dyn, self.expert_config
        s, co = np.sin(alpha), np.cos(alpha)
        # Swing-up: energy pump -> arm acceleration -> computed torque.
        energy = (0.5 * dyn.b * alpha_dot**2 + dyn.g_c * (co - 1.0)) / dyn.g_c
        pump = ec.energy_gain * (ec.energy_target - energy)
        pump = pump * (-alpha_dot * co / self._pendulum_frequency)
        omega = ec.arm_frequency
        accel = self._max_accel * np.clip(pump, -1.0, 1.0)
        accel = accel - omega**2 * theta - 2 * ec.arm_damping * omega * theta_dot
        m11, m12 = dyn.a + dyn.b * s * s, dyn.c * co
        gravity_etc = (
            dyn.g_c * s + dyn.b * s * co * theta_dot**2 - dyn.pendulum_friction * alpha_dot
        )
        coriolis = 2 * dyn.b * s * co * alpha_dot * theta_dot - dyn.c * s * alpha_dot**2
        torque = (m11 - m12 * m12 / dyn.b) * accel + m12 * gravity_etc / dyn.b + coriolis
        swing = (torque + dyn.arm_friction * theta_dot) / dyn.torque_per_volt
        # Balance: LQR about upright.
        balance = -(
            self._gain[0] * theta
            + self._gain[1] * alpha
            + self._gain[2] * theta_dot
            + self._gain[3] * alpha_dot
        )
        return np.where(np.abs(alpha) < ec.catch_angle, balance, swing)

    def __call__(self, observations: np.ndarray, *, step: int) -> np.ndarray:
        """Normalised actions `B x 1` (``step`` is unused: the expert is stationary)."""
        volts = self.compute_voltages(observations)
        return np.clip(volts / self._dyn.voltage_limit, -1.0, 1.0)[:, None]


# -- the domain ---------------------------------------------------------------------------------
class FurutaDomain(DomainBase):
    """The Furuta-pendulum :class:`~envs.domains.Domain` (options: :class:`FurutaConfig`)."""

    name = DOMAIN_NAME
    env_id = ENV_ID
    action_dim = 1
    family_class = FurutaContextFamily
    config_class = FurutaConfig

    def _env_kwargs(self, config: FurutaConfig) -> dict[str, Any]:
        return asdict(config)

    def _make_batched_env(self, contexts: list[Context], config: FurutaConfig) -> FurutaBatchedEnv:
        return FurutaBatchedEnv(contexts, config)

    def _make_expert(
        self,
        context: Context,
        config: FurutaConfig,
        *,
        expert_config: FurutaExpertConfig | None = None,
    ) -> FurutaSwingUpExpert:
        """The swing-up-and-balance expert."""
        return FurutaSwingUpExpert(context, config, expert_config)


register_domain(DOMAIN_NAME, FurutaDomain)
if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="envs.furuta:FurutaEnv")
