"""The sliding block (double integrator) of Thakur et al. (2019): contexts, dynamics, LQR expert.

A point mass ``m`` slides without friction on a line; a force ``u`` pushes it; the goal is to stop
at ``x = 0``. State ``s = [x, v]``; the context is the block mass (``SlidingBlock[mass=65]``).

Dynamics (``discretisation``). The continuous system is ``dx/dt = v``, ``dv/dt = g u / m`` with
the actuator gain ``g = force_gain``. The original code's update, ``x' = x + v`` and ``v' = v +
0.1 u / m``, is read as a unit time step (``dt = 1``, position and velocity advance by one time
unit per step) with gain ``g = 0.1``; these are the defaults, so both discretisations below share
the original's time scale and control authority (a 20-step episode lasts 20 time units):

* ``"zoh"`` (default): the exact zero-order-hold discretisation over ``dt``. With ``A_c = [[0, 1],
  [0, 0]]`` nilpotent, ``e^{A_c dt} = I + A_c dt`` and ``int_0^dt e^{A_c tau} d tau B_c = g [dt^2
  / (2m), dt / m]'``, so

      x' = x + dt v + g dt^2 / (2 m) u,        v' = v + g dt / m u.

* ``"thakur2019"``: the original's update ``x' = x + dt v``, ``v' = v + g dt / m u``: it drops the
  ``g dt^2 / (2m) u`` term a force held over the step adds to the position, so it is not the
  discretisation of any continuous double integrator; it is kept to reproduce the original's
  numbers, which it does exactly at the defaults (``sliding_block/Sliding_Block.py`` of
  github.com/sanjaythakur/Uncertainty-aware-Imitation-Learning-on-Multiple-Tasks-using-Bayesian-Neural-Networks).

(Reading ``dt = 0.1`` into both updates instead makes the 20-step episode last 2 time units:
heavy blocks can then barely be moved, the optimal policy hardly acts, and the infinite-horizon
gain's regret reaches several hundred percent. That is a different task from the paper's.)

Cost on the *post-step* state, as in the original: ``c_t = s_{t+1}' Q s_{t+1} + R u_t^2`` with
``Q = diag(10, 1)`` and ``R = 0.1``; reward ``= -c_t``. Episodes last ``horizon = 20`` steps and
never terminate (truncation at the horizon).

Action: a normalised force ``a`` in ``[-1, 1]``; the applied force is ``u = clip(a, -1, 1) *
force_limit`` with ``force_limit = 2000 N``. Gymnasium's ``check_env`` asks for a symmetric,
normalised action Box, hence the scaling. The LQR expert's largest force over the listed masses
1..100, the start box ``[-5, 5]^2`` and both discretisations and gain types is about 753 N
(``thakur2019``; 729 N with ``zoh``), so the limit never binds for it (tested).
The cost uses the applied force in newtons.

Observation: ``[x, v]`` (``observe_context=False``, the paper's partially observed setting) or
``[x, v, m]`` (fully observed). The Box bounds are the states reachable within the horizon from the
start box under the force limit (so they depend on the mass), and ``[0, 2m]`` for the mass feature.

Reset: with a seed, ``x`` and ``v`` are independent ``U(-5, 5)`` (``initial_state_bound``); an
explicit start state (``options={"initial_state": [x, v]}``, or ``initial_states`` of the batched
env) must lie in the same box. :func:`get_thakur2019_grid_initial_states` gives the original's 6 x 6
training grid and :func:`get_thakur2019_validation_initial_states` its 6 validation starts.

Contexts: the listed contexts are the integer masses 1..100, labelled ``"1"``..``"100"`` (the
original evaluates all of them and trains on subsets; :func:`get_thakur2019_training_contexts` maps
its context codes to masses); ``context=None`` is mass 65. Any mass in ``[0.1, 1000]`` kg is a
context (:class:`SlidingBlockContextFamily`). The distance of a context from training contexts is
``min_j |log(m / m_j)|``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import numpy as np

from checks import check_bool, check_choice, check_int, check_number, check_positive
from envs.batched import LockstepBatchedEnv, SingleRowEnv
from envs.contexts import Context, ListedContextFamily, resolve_contexts
from envs.domains import DomainBase, register_domain, replace_config
from envs.lqr import (
    FiniteHorizonLQRSolution,
    InfiniteHorizonLQRSolution,
    solve_finite_horizon_lqr,
    solve_infinite_horizon_lqr,
)
from envs.rendering import Canvas

__all__ = [
    "SlidingBlockBatchedEnv",
    "SlidingBlockConfig",
    "SlidingBlockContextFamily",
    "SlidingBlockDomain",
    "SlidingBlockEnv",
    "SlidingBlockLQRExpert",
    "compute_linear_policy_cost_to_go",
    "get_thakur2019_grid_initial_states",
    "get_thakur2019_training_contexts",
    "get_thakur2019_validation_initial_states",
    "make_sliding_block_matrices",
]

DOMAIN_NAME = "SlidingBlock"
ENV_ID = "unsure/SlidingBlock-v0"
_DISCRETISATIONS = ("zoh", "thakur2019")


@dataclass(frozen=True, kw_only=True)
class SlidingBlockConfig:
    """Options of the sliding-block environment (everything except the context)."""

    discretisation: str = "zoh"
    """``"zoh"`` (exact zero-order hold, default) or ``"thakur2019"`` (the original's update)."""
    dt: float = 1.0
    """Control period in time units (the original's position update ``x' = x + v`` is a unit
    step)."""
    force_gain: float = 0.1
    """Actuator gain ``g``: the acceleration is ``g u / m`` (the original's ``v' = v + 0.1 u /
    m``)."""
    horizon: int = 20
    """Steps per episode (the original's ``MAXIMUM_NUMBER_OF_STEPS``)."""
    observe_context: bool = False
    """Append the mass to the observation (fully observed); the paper hides it."""
    position_cost: float = 10.0
    """``Q[0, 0]``, weight of ``x^2`` in the post-step cost."""
    velocity_cost: float = 1.0
    """``Q[1, 1]``, weight of ``v^2``."""
    force_cost: float = 0.1
    """``R``, weight of ``u^2`` (``u`` in newtons)."""
    force_limit: float = 2000.0
    """Force in newtons of the normalised action 1; larger commands saturate."""
    initial_state_bound: float = 5.0
    """Seeded starts are ``U(-b, b)`` in ``x`` and ``v``; explicit starts must lie in the box."""

    def __post_init__(self) -> None:
        owner = "SlidingBlockConfig"
        check_choice(owner, "discretisation", self.discretisation, _DISCRETISATIONS)
        check_int(owner, "horizon", self.horizon, minimum=1)
        check_bool(owner, "observe_context", self.observe_context)
        for name in ("dt", "force_gain", "force_limit", "initial_state_bound", "force_cost"):
            check_positive(owner, name, getattr(self, name))
        for name in ("position_cost", "velocity_cost"):
            check_number(owner, name, getattr(self, name), minimum=0)

    @property
    def state_cost_matrix(self) -> np.ndarray:
        """`2 x 2` ``Q``."""
        return np.diag([float(self.position_cost), float(self.velocity_cost)])

    @property
    def force_cost_matrix(self) -> np.ndarray:
        """`1 x 1` ``R``."""
        return np.array([[float(self.force_cost)]])

    @property
    def observation_dim(self) -> int:
        """`O`: 2, or 3 with the mass."""
        return 3 if self.observe_context else 2


# -- contexts -----------------------------------------------------------------------------------
class SlidingBlockContextFamily(ListedContextFamily):
    """Block masses. Listed: 1, 2, ..., 100 kg (labels ``"1"`` .. ``"100"``); default 65 kg.

    Bounds: any mass in ``[0.1, 1000]`` kg, ten times lighter than the lightest listed block and
    ten times heavier than the heaviest, for extrapolation studies; the LQR expert and the
    dynamics stay finite over the whole range (tested at both ends). Lighter blocks would make
    ``g / m`` so large that one step's force throws the block beyond any float cost.

    ``distance(c, training) = min_j |log(m_c / m_j)|``: a mass ratio, symmetric in heavier and
    lighter, and what the dynamics depend on (``B`` scales with ``1 / m``).
    """

    domain = DOMAIN_NAME
    parameter_names = ("mass",)
    parameter_bounds = MappingProxyType({"mass": (0.1, 1000.0)})
    default_label = "65"

    def _listed_params(self) -> Iterable[tuple[str, Mapping[str, float]]]:
        return ((str(m), {"mass": float(m)}) for m in range(1, 101))

    def default_params(self, params: Mapping[str, float]) -> dict[str, float]:
        """The mass has no default: a context needs ``mass=...``."""
        if "mass" not in params:
            raise ValueError("SlidingBlock: a context needs mass=...")
        return dict(params)

    def distance(self, context: Any, training: Iterable[Any]) -> float:
        """``min_j |log(m / m_j)|`` over the training contexts (``ValueError`` if none)."""
        mass = self.resolve(context)["mass"]
        training_masses = [self.resolve(c)["mass"] for c in training]
        if not training_masses:
            raise ValueError("SlidingBlock.distance: no training contexts given")
        return min(abs(math.log(mass / m)) for m in training_masses)


def get_thakur2019_training_contexts(code: int) -> tuple[Context, ...]:
    """Training masses of the original's context codes (``Housekeeping`` plotting helper).

    0 -> [10], 1 -> [25], 2 -> [50], 3 -> [65] (the README run), 4 -> [80], 5 -> [80, 85],
    6 -> [5, 10], 7 -> [40, 60], any other code -> [10, 90].
    """
    table = {0: [10], 1: [25], 2: [50], 3: [65], 4: [80], 5: [80, 85], 6: [5, 10], 7: [40, 60]}
    family = SlidingBlockContextFamily()
    return tuple(
        family.make_context(label=str(m), mass=float(m)) for m in table.get(code, [10, 90])
    )


def get_thakur2019_grid_initial_states() -> np.ndarray:
    """The original's 36 training starts: `36 x 2`, ``x, v`` in ``linspace(-5, 5, 6)``, x-major."""
    grid = np.linspace(-5.0, 5.0, 6)
    xs, vs = np.meshgrid(grid, grid, indexing="ij")
    return np.stack([xs.ravel(), vs.ravel()], axis=1)


def get_thakur2019_validation_initial_states() -> np.ndarray:
    """The original's 6 validation starts (``INITIALIZATION_STATES_TO_VALIDATE``): `6 x 2`."""
    return np.array([[-5.0, -5.0], [5.0, -5.0], [2.5, -2.5], [-2.5, 2.5], [-5.0, 5.0], [5.0, 5.0]])


# -- dynamics (shared by the single and batched envs and the expert) ----------------------------
def _coefficients(
    masses: np.ndarray, config: SlidingBlockConfig
) -> tuple[float, np.ndarray, np.ndarray]:
    """``(a, bx, bv)`` per row with ``x' = x + a v + bx u``, ``v' = v + bv u``."""
    dt, gain = float(config.dt), float(config.force_gain)
    if config.discretisation == "zoh":
        return dt, gain * dt * dt / (2.0 * masses), gain * dt / masses
    return dt, np.zeros_like(masses), gain * dt / masses


def make_sliding_block_matrices(
    mass: float, config: SlidingBlockConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The discrete ``(A 2 x 2, B 2 x 1)`` of one mass under ``config.discretisation``."""
    a, bx, bv = _coefficients(np.array([float(mass)]), config)
    return np.array([[1.0, a], [0.0, 1.0]]), np.array([[bx[0]], [bv[0]]])


def compute_linear_policy_cost_to_go(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, gains: np.ndarray
) -> np.ndarray:
    """Exact episode cost matrix ``P_0`` of the linear policy ``u_t = -gains[t] s_t``.

    Post-step cost: ``P_T = 0``, ``P_t = (A - B K_t)' (Q + P_{t+1}) (A - B K_t) + K_t' R K_t``; the
    episode cost from ``s_0`` is ``s_0' P_0 s_0``. ``gains`` is `T x U x S` (repeat a stationary
    gain ``T`` times).
    """
    p = np.zeros_like(np.asarray(q, dtype=np.float64))
    for gain in np.asarray(gains, dtype=np.float64)[::-1]:
        closed = a - b @ gain
        p = closed.T @ (q + p) @ closed + gain.T @ r @ gain
    return (p + p.T) / 2


def _reachable_bounds(mass: float, config: SlidingBlockConfig) -> np.ndarray:
    """Largest ``|x|`` and ``|v|`` reachable within the horizon from the start box (`2`)."""
    a, bx, bv = _coefficients(np.array([mass]), config)
    du_x, du_v = abs(bx[0]) * config.force_limit, abs(bv[0]) * config.force_limit
    x_bound = v_bound = float(config.initial_state_bound)
    x_max, v_max = x_bound, v_bound
    for _ in range(config.horizon):
        x_bound, v_bound = x_bound + abs(a) * v_bound + du_x, v_bound + du_v
        x_max, v_max = max(x_max, x_bound), max(v_max, v_bound)
    # A relative margin for rounding in the update; the bound itself is exact arithmetic.
    return np.array([x_max, v_max]) * (1 + 1e-9)


class SlidingBlockBatchedEnv(LockstepBatchedEnv):
    """`B` sliding blocks (masses may differ), vectorised: no Python loop over rows in ``step``."""

    state_dim = 2
    action_dim = 1

    def __init__(self, contexts: Sequence[Any], config: SlidingBlockConfig | None = None) -> None:
        config = SlidingBlockConfig() if config is None else config
        contexts = resolve_contexts(SlidingBlockContextFamily(), contexts)
        super().__init__(contexts, horizon=config.horizon)
        self.config = config
        self.masses = np.array([c["mass"] for c in contexts])
        self._a, self._bx, self._bv = _coefficients(self.masses, config)
        self._qx, self._qv = float(config.position_cost), float(config.velocity_cost)
        # The normalised action a in [-1, 1] is the force a * force_limit.
        force_limit = float(config.force_limit)
        self._bx_scaled, self._bv_scaled = self._bx * force_limit, self._bv * force_limit
        self._r_scaled = float(config.force_cost) * force_limit * force_limit
        self._mass_column = self.masses[:, None]

    def _sample_initial_state(self, row: int, rng: np.random.Generator) -> np.ndarray:
        bound = self.config.initial_state_bound
        return rng.uniform(-bound, bound, size=2)

    def _check_initial_states(self, states: np.ndarray) -> None:
        bound = self.config.initial_state_bound
        if np.abs(states).max() > bound:
            raise ValueError(
                f"SlidingBlock: initial states must lie in [-{bound}, {bound}]^2 "
                f"(initial_state_bound), got max |value| {np.abs(states).max():.6g}"
            )

    def _advance(self, states: np.ndarray, actions: np.ndarray):
        # Elementwise NumPy only (no matmul, whose blocking depends on the batch size), so a one-row
        # and a many-row batch do bit-identical arithmetic per row; in-place ufuncs because at these
        # sizes a NumPy call's overhead is the cost (python -m timeit -s "import numpy as np;
        # a = np.zeros(64)" "np.multiply(a, 2.0, out=a)").
        action = np.maximum(actions[:, 0], -1.0)
        np.minimum(action, 1.0, out=action)
        x, v = states[:, 0], states[:, 1]
        next_states = np.empty_like(states)
        x_next, v_next = next_states[:, 0], next_states[:, 1]
        np.multiply(v, self._a, out=x_next)
        x_next += x
        x_next += self._bx_scaled * action
        np.multiply(self._bv_scaled, action, out=v_next)
        v_next += v
        reward = x_next * x_next
        reward *= -self._qx
        reward -= self._qv * (v_next * v_next)
        reward -= self._r_scaled * (action * action)
        return next_states, reward, None

    def _observe(self, states: np.ndarray) -> np.ndarray:
        if self.config.observe_context:
            return np.concatenate([states, self._mass_column], axis=1)
        return states.copy()


# -- the Gymnasium env --------------------------------------------------------------------------
class SlidingBlockEnv(SingleRowEnv):
    """``unsure/SlidingBlock-v0``: one sliding block (see the module docstring).

    Args:
        context: any form of :func:`envs.contexts.resolve_context` (a ``Context``, an index, a
            label such as ``"65"``, ``{"mass": m}``), or ``None`` for mass 65 (the original's
            training mass).
        **options: fields of :class:`SlidingBlockConfig`.
    """

    def __init__(
        self,
        context: Any = None,
        render_mode: str | None = None,
        **options: Any,
    ) -> None:
        self.config = replace_config(SlidingBlockConfig(), options, "SlidingBlockEnv")
        # A step is a time unit, not a second: play a 20-step episode in a few seconds.
        self._set_render_mode(render_mode, render_fps=5)
        self.context = SlidingBlockContextFamily().resolve(context)
        self._batch = SlidingBlockBatchedEnv([self.context], self.config)
        mass = self.context["mass"]
        bounds = _reachable_bounds(mass, self.config)
        low, high = -bounds, bounds
        if self.config.observe_context:
            low, high = np.append(low, 0.0), np.append(high, 2.0 * mass)
        self.observation_space = gym.spaces.Box(low=low, high=high, dtype=np.float64)
        self.action_space = gym.spaces.Box(low=-1.0, high=1.0, shape=(1,), dtype=np.float64)

    def _render_frame(self, state: np.ndarray) -> np.ndarray:
        """The block on its rail, seen from the side, with the target ``x = 0``.

        The view spans twice the start box either side of the target, so every start and the
        approach to the target are in view; a block beyond it is drawn at the edge in red. The
        block's side grows with the cube root of its mass (a block of the same density), and an
        orange bar from its top shows the velocity.
        """
        height, width = _FRAME_SIZE
        canvas = Canvas(height, width, _WHITE)
        half_span = 2.0 * float(self.config.initial_state_bound)
        scale = (width - 40) / (2.0 * half_span)  # pixels per position unit

        def to_px(x: float) -> float:
            return width / 2.0 + x * scale

        rail_y = 0.7 * height
        canvas.rectangle(10, rail_y, width - 10, rail_y + 4, _GREY)
        for tick in range(-int(half_span), int(half_span) + 1):
            canvas.rectangle(to_px(tick) - 0.5, rail_y + 4, to_px(tick) + 1.5, rail_y + 9, _GREY)
        target = to_px(0.0)
        canvas.rectangle(target - 1.5, 0.15 * height, target + 1.5, rail_y, _GREEN)
        canvas.rectangle(target + 1.5, 0.15 * height, target + 18, 0.15 * height + 10, _GREEN)
        x, v = float(state[0]), float(state[1])
        side = float(np.clip(24.0 * (self.context["mass"] / 65.0) ** (1 / 3), 8.0, 0.45 * height))
        in_view = abs(x) <= half_span
        centre = to_px(float(np.clip(x, -half_span, half_span)))
        canvas.rectangle(
            centre - side / 2, rail_y - side, centre + side / 2, rail_y, _BLUE if in_view else _RED
        )
        bar = float(np.clip(v * scale, -width / 2, width / 2))
        top = rail_y - side - 6
        canvas.segment((centre, top), (centre + bar, top), 4.0, _ORANGE)
        return canvas.frame


_FRAME_SIZE = (160, 480)
_WHITE, _GREY, _GREEN = (255, 255, 255), (90, 90, 90), (40, 160, 60)
_BLUE, _RED, _ORANGE = (50, 100, 200), (200, 60, 50), (230, 140, 20)


# -- expert -------------------------------------------------------------------------------------
class SlidingBlockLQRExpert:
    """Discrete LQR of one mass, acting on the full state ``[x, v]`` (mass known by construction).

    ``gains="infinite_horizon"`` (default): the stationary DARE gain, the original's demonstrator.
    ``gains="finite_horizon"``: the time-varying gains of the backward Riccati recursion for the
    post-step cost (:mod:`envs.lqr`), exactly optimal for the ``horizon``-step episode; ``step``
    selects the gain. Use it wherever regret against the optimum is reported.

    Returns normalised actions ``-K s / force_limit``, clipped to ``[-1, 1]`` (never active on the
    listed masses and the start box).

    Attributes:
        context: the context it was built for.
        config: the env options it assumes (discretisation, costs, force limit, observation).
        solution: the :class:`~envs.lqr.InfiniteHorizonLQRSolution` or
            :class:`~envs.lqr.FiniteHorizonLQRSolution`.
        a, b: the discrete system matrices in physical units.
    """

    def __init__(
        self,
        context: Any,
        config: SlidingBlockConfig | None = None,
        *,
        gains: str = "infinite_horizon",
    ) -> None:
        check_choice(
            "SlidingBlockLQRExpert", "gains", gains, ("infinite_horizon", "finite_horizon")
        )
        self.context = SlidingBlockContextFamily().resolve(context)
        self.config = SlidingBlockConfig() if config is None else config
        self.gains_kind = gains
        self.a, self.b = make_sliding_block_matrices(self.context["mass"], self.config)
        q, r = self.config.state_cost_matrix, self.config.force_cost_matrix
        self.solution: InfiniteHorizonLQRSolution | FiniteHorizonLQRSolution
        if gains == "infinite_horizon":
            self.solution = solve_infinite_horizon_lqr(self.a, self.b, q, r)
            self._gains = self.solution.gain[None]
        else:
            self.solution = solve_finite_horizon_lqr(self.a, self.b, q, r, self.config.horizon)
            self._gains = self.solution.gains
        # Normalised-action gains, transposed for ``states @ gain``.
        self._scaled_gains = np.transpose(self._gains, (0, 2, 1)) / float(self.config.force_limit)

    def gain(self, step: int) -> np.ndarray:
        """The `1 x 2` gain in newtons per state unit used at ``step``."""
        return self._gains[self._gain_index(step)]

    def _gain_index(self, step: int) -> int:
        if self.gains_kind == "infinite_horizon":
            return 0
        if not 0 <= step < self.config.horizon:
            raise ValueError(
                f"SlidingBlockLQRExpert: step {step} outside the finite horizon "
                f"[0, {self.config.horizon})"
            )
        return step

    def episode_cost_matrix(self) -> np.ndarray:
        """`2 x 2` ``P_0``: this expert's exact (unsaturated) episode cost is ``s_0' P_0 s_0``."""
        gains = self._gains
        if self.gains_kind == "infinite_horizon":
            gains = np.repeat(gains, self.config.horizon, axis=0)
        q, r = self.config.state_cost_matrix, self.config.force_cost_matrix
        return compute_linear_policy_cost_to_go(self.a, self.b, q, r, gains)

    def __call__(self, observations: np.ndarray, *, step: int) -> np.ndarray:
        """Normalised actions `B x 1` for observations `B x O` (``[x, v]`` first) at ``step``."""
        obs = np.asarray(observations, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.config.observation_dim:
            raise ValueError(
                f"SlidingBlockLQRExpert: observations must be B x {self.config.observation_dim}, "
                f"got {obs.shape}"
            )
        gain = self._scaled_gains[self._gain_index(step)]
        # Elementwise rather than a matmul, so a row's action does not depend on the batch size.
        actions = -(obs[:, 0:1] * gain[0] + obs[:, 1:2] * gain[1])
        return np.clip(actions, -1.0, 1.0)


# -- the domain ---------------------------------------------------------------------------------
class SlidingBlockDomain(DomainBase):
    """The sliding-block :class:`~envs.domains.Domain` (options: :class:`SlidingBlockConfig`)."""

    name = DOMAIN_NAME
    env_id = ENV_ID
    action_dim = 1
    family_class = SlidingBlockContextFamily
    config_class = SlidingBlockConfig

    def _env_kwargs(self, config: SlidingBlockConfig) -> dict[str, Any]:
        return asdict(config)

    def _make_batched_env(
        self, contexts: list[Context], config: SlidingBlockConfig
    ) -> SlidingBlockBatchedEnv:
        return SlidingBlockBatchedEnv(contexts, config)

    def _make_expert(
        self, context: Context, config: SlidingBlockConfig, *, gains: str = "infinite_horizon"
    ) -> SlidingBlockLQRExpert:
        """The LQR expert (``gains="infinite_horizon"`` or ``"finite_horizon"``)."""
        return SlidingBlockLQRExpert(context, config, gains=gains)

    def get_initial_states(self, name: str) -> np.ndarray:
        """The original's start states: ``"thakur2019-grid"`` or ``"thakur2019-validation"``."""
        if name == "thakur2019-grid":
            return get_thakur2019_grid_initial_states()
        if name == "thakur2019-validation":
            return get_thakur2019_validation_initial_states()
        raise ValueError(
            f"SlidingBlock: unknown initial-state set {name!r}; known: 'thakur2019-grid', "
            "'thakur2019-validation'"
        )


register_domain(DOMAIN_NAME, SlidingBlockDomain)
if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="envs.sliding_block:SlidingBlockEnv")
