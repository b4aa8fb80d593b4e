"""Batched rollouts of a policy over many episodes and contexts, with its per-step uncertainty.

:func:`rollout` runs ``num_episodes`` seeded episodes in each of several contexts, all
``B = len(contexts) * num_episodes`` rows in one batched env, in lock step. Rows are context-major:
row ``i * num_episodes + e`` is episode ``e`` of ``contexts[i]``.

A policy is a plain callable (``envs`` never imports ``models``): it takes the current temporal
windows `B x D` (float64, built exactly as :func:`envs.windows.build_window_dataset` builds training
rows) and returns actions `B x A`, or a tuple ``(actions, std)`` with the per-dimension predictive
standard deviation `B x A`. The paper's scalar uncertainty ``sigma_t`` is the mean of ``std`` over
action dimensions. An :class:`ExpertPolicy` (or any object satisfying :class:`envs.domains.Expert`,
which is wrapped automatically) is called with the raw observations and the step instead.

Seeds: episode ``e`` gets the reset seed ``SeedSequence(seed, spawn_key=(e,)).generate_state(1)[0]``
in *every* context (common random numbers: the same start states across contexts, as the original's
fixed validation starts), independent of how many contexts or episodes are rolled out.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from checks import check_int, check_seed
from envs.contexts import Context
from envs.domains import Domain, Expert
from envs.episodes import Episode
from envs.windows import WindowBuffer, WindowConfig

__all__ = [
    "ExpertPolicy",
    "Monitor",
    "RolloutResult",
    "WindowPolicy",
    "derive_episode_seeds",
    "rollout",
]

WindowPolicy = Callable[[np.ndarray], "np.ndarray | tuple[np.ndarray, np.ndarray]"]
"""``policy(windows B x D) -> actions B x A`` or ``(actions B x A, std B x A)``."""

Monitor = Callable[[int, np.ndarray], np.ndarray]
"""``monitor(step, uncertainty B) -> stop B`` (bool): rows to stop before acting at ``step``."""


def derive_episode_seeds(seed: int, num_episodes: int) -> np.ndarray:
    """Reset seeds `num_episodes` (int64) of episodes ``0 .. num_episodes - 1`` under ``seed``.

    Raises:
        TypeError: ``seed`` or ``num_episodes`` is not an integer (a bool, a float, ...).
        ValueError: ``seed`` is negative (or above ``checks.MAX_SEED``), ``num_episodes`` < 0.
    """
    seed = check_seed(seed, "derive_episode_seeds")
    num_episodes = check_int("derive_episode_seeds", "num_episodes", num_episodes, minimum=0)
    return np.array(
        [
            int(np.random.SeedSequence(seed, spawn_key=(e,)).generate_state(1)[0])
            for e in range(num_episodes)
        ],
        dtype=np.int64,
    )


class ExpertPolicy:
    """Adapter that lets :func:`rollout` run experts, which act on observations, not windows.

    Args:
        experts: one :class:`~envs.domains.Expert` used for every row (it may belong to another
            context: a transfer experiment), or a mapping from each rolled-out context to its
            expert.
    """

    def __init__(self, experts: Expert | Mapping[Context, Expert]) -> None:
        if isinstance(experts, Mapping):
            if not experts:
                raise ValueError("ExpertPolicy: no experts given")
            self._by_context: dict[Context, Expert] | None = dict(experts)
            self._single: Expert | None = None
        elif callable(experts):
            self._by_context, self._single = None, experts
        else:
            raise TypeError(f"ExpertPolicy: expected an Expert or a mapping, got {type(experts)}")

    def bind(self, contexts: Sequence[Context], num_episodes: int) -> Callable[..., np.ndarray]:
        """An ``act(observations, step)`` for context-major rows of ``contexts``."""
        if self._single is not None:
            single = self._single
            return lambda observations, step: single(observations, step=step)
        assert self._by_context is not None
        missing = [c.id for c in contexts if c not in self._by_context]
        if missing:
            raise ValueError(f"ExpertPolicy: no expert for contexts {missing}")
        groups = [
            (slice(i * num_episodes, (i + 1) * num_episodes), self._by_context[c])
            for i, c in enumerate(contexts)
        ]

        def act(observations: np.ndarray, step: int) -> np.ndarray:
            return np.concatenate(
                [expert(observations[rows], step=step) for rows, expert in groups]
            )

        return act


@dataclass(frozen=True, eq=False)
class RolloutResult:
    """Per-step records of `B` episodes (context-major rows), `T` the horizon.

    Entries after a row stopped are NaN (floats) or False (``active``); use :attr:`active` or
    :attr:`num_steps`.

    Attributes:
        observations: `B x (T + 1) x O`; ``observations[b, t]`` is the observation before step
            ``t`` (valid for ``t <= num_steps[b]``).
        actions: `B x T x A` actions applied.
        rewards: `B x T` rewards received.
        std: `B x T x A` the policy's predictive std when it gave one, else ``None``.
        uncertainty: `B x T` ``sigma_t`` (mean of ``std`` over action dims) or ``None``. Valid for
            ``t < num_steps[b]`` and also at ``t = num_steps[b]`` for rows the monitor stopped
            (the value that triggered the stop).
        active: `B x T` whether step ``t`` was executed.
        num_steps: `B` executed steps per row (the stop step).
        stopped_by_monitor: `B` whether the monitor stopped the row.
        terminated: `B` whether the env terminated the row.
        contexts: `B` the row contexts.
        context_ids: `B` their ids (NumPy string array).
        episode_seeds: `B` reset seeds.
        episode_indices: `B` episode index within its context.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    std: np.ndarray | None
    uncertainty: np.ndarray | None
    active: np.ndarray
    num_steps: np.ndarray
    stopped_by_monitor: np.ndarray
    terminated: np.ndarray
    contexts: tuple[Context, ...]
    context_ids: np.ndarray
    episode_seeds: np.ndarray
    episode_indices: np.ndarray

    @property
    def num_rows(self) -> int:
        """`B`."""
        return self.rewards.shape[0]

    @property
    def total_rewards(self) -> np.ndarray:
        """`B` episodic rewards ``r_d = sum_t r_t`` over the executed steps."""
        return np.where(self.active, self.rewards, 0.0).sum(axis=1)

    @property
    def uncertainty_sums(self) -> np.ndarray | None:
        """`B` the paper's ``sigma_d = sum_t sigma_t`` over the executed steps (or ``None``)."""
        if self.uncertainty is None:
            return None
        return np.where(self.active, self.uncertainty, 0.0).sum(axis=1)

    @property
    def uncertainty_means(self) -> np.ndarray | None:
        """`B` mean ``sigma_t`` over the executed steps (NaN for rows with none), or ``None``."""
        sums = self.uncertainty_sums
        if sums is None:
            return None
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.num_steps > 0, sums / self.num_steps, np.nan)

    def episodes(self) -> list[Episode]:
        """Each row as an :class:`~envs.episodes.Episode` of its executed steps only."""
        out = []
        for b in range(self.num_rows):
            n = int(self.num_steps[b])
            out.append(
                Episode(
                    observations=self.observations[b, : n + 1],
                    actions=self.actions[b, :n],
                    rewards=self.rewards[b, :n],
                    context_id=str(self.context_ids[b]),
                    seed=int(self.episode_seeds[b]),
                    terminated=bool(self.terminated[b]),
                )
            )
        return out

    def summaries(self) -> dict[str, np.ndarray]:
        """One row per episode: ids, seed, steps, ``r_d``, ``sigma_d`` (sum, mean), stop flags."""
        columns: dict[str, np.ndarray] = {
            "context_id": self.context_ids,
            "episode": self.episode_indices,
            "seed": self.episode_seeds,
            "num_steps": self.num_steps,
            "total_reward": self.total_rewards,
            "stopped_by_monitor": self.stopped_by_monitor,
            "terminated": self.terminated,
        }
        if self.uncertainty is not None:
            columns["uncertainty_sum"] = self.uncertainty_sums
            columns["uncertainty_mean"] = self.uncertainty_means
        return columns

    def to_columns(self, *, include_observations: bool = False) -> dict[str, np.ndarray]:
        """Flat per-step columns of the executed steps (a tidy table without pandas).

        Columns: ``context_id, episode, seed, step, reward``, ``uncertainty`` and ``std_<i>`` when
        the policy gave a std, ``action_<i>``, and ``observation_<i>`` (the observation the action
        was taken in) with ``include_observations``.
        """
        rows, steps = np.nonzero(self.active)
        columns: dict[str, np.ndarray] = {
            "context_id": self.context_ids[rows],
            "episode": self.episode_indices[rows],
            "seed": self.episode_seeds[rows],
            "step": steps.astype(np.int64),
            "reward": self.rewards[rows, steps],
        }
        if self.uncertainty is not None:
            columns["uncertainty"] = self.uncertainty[rows, steps]
        for i in range(self.actions.shape[2]):
            columns[f"action_{i}"] = self.actions[rows, steps, i]
        if self.std is not None:
            for i in range(self.std.shape[2]):
                columns[f"std_{i}"] = self.std[rows, steps, i]
        if include_observations:
            for i in range(self.observations.shape[2]):
                columns[f"observation_{i}"] = self.observations[rows, steps, i]
        return columns


def _split_policy_output(out: Any, num_rows: int, action_dim: int) -> tuple[np.ndarray, Any]:
    if isinstance(out, tuple):
        if len(out) != 2:
            raise ValueError(
                f"rollout: a policy tuple must be (actions, std), got {len(out)} items"
            )
        actions, std = out
    else:
        actions, std = out, None
    actions = np.asarray(actions, dtype=np.float64)
    if actions.shape != (num_rows, action_dim):
        raise ValueError(
            f"rollout: the policy must return actions of shape {(num_rows, action_dim)}, got "
            f"{actions.shape}"
        )
    if std is not None:
        std = np.asarray(std, dtype=np.float64)
        if std.shape != (num_rows, action_dim):
            raise ValueError(
                f"rollout: the policy's std must have shape {(num_rows, action_dim)}, got "
                f"{std.shape}"
            )
    return actions, std


def rollout(
    domain: Domain,
    contexts: Sequence[Context],
    policy: WindowPolicy | ExpertPolicy | Expert,
    *,
    num_episodes: int,
    seed: int,
    window: WindowConfig | int,
    horizon: int | None = None,
    monitor: Monitor | None = None,
    env_options: Mapping[str, Any] | None = None,
    initial_states: np.ndarray | None = None,
) -> RolloutResult:
    """Roll ``policy`` out for ``num_episodes`` seeded episodes in each of ``contexts``.

    Args:
        domain: the :class:`~envs.domains.Domain`.
        contexts: the contexts (each gets ``num_episodes`` rows), in any form of
            :func:`envs.contexts.resolve_context`.
        policy: a window policy (see the module docstring), an :class:`ExpertPolicy`, or an
            expert (wrapped in an :class:`ExpertPolicy`).
        num_episodes: episodes per context.
        seed: derives the episodes' reset seeds (:func:`derive_episode_seeds`).
        window: the window the policy was trained on (:class:`~envs.windows.WindowConfig` or
            ``k``).
        horizon: episode length (default: the domain's).
        monitor: optional ``monitor(step, uncertainty B) -> stop B``, called at every step after
            the policy and before the env step with ``sigma_t`` per row (only rows still running
            are meaningful); rows it flags stop at once without acting (the uncertainty detector
            aborts an episode this way). Needs a policy that returns a std.
        env_options: options for ``domain.make_batched_env``.
        initial_states: optional `num_episodes x S` explicit start states (episode ``e`` starts in
            ``initial_states[e]`` in every context); the seeds are still recorded.

    Returns:
        A :class:`RolloutResult`.
    """
    contexts = [domain.family.resolve(c) for c in contexts]
    if not contexts:
        raise ValueError("rollout: no contexts given")
    check_int("rollout", "num_episodes", num_episodes, minimum=1)
    window_config = WindowConfig.coerce(window)
    options = dict(env_options or {})
    if horizon is not None:
        if "horizon" in options and options["horizon"] != horizon:
            raise ValueError(
                f"rollout: horizon={horizon} conflicts with env_options "
                f"horizon={options['horizon']}"
            )
        options["horizon"] = horizon
    episode_seeds = derive_episode_seeds(seed, num_episodes)
    row_contexts = [c for c in contexts for _ in range(num_episodes)]
    num_rows = len(row_contexts)
    env = domain.make_batched_env(row_contexts, **options)
    if initial_states is not None:
        initial_states = np.asarray(initial_states, dtype=np.float64)
        if initial_states.ndim != 2 or initial_states.shape[0] != num_episodes:
            raise ValueError(
                f"rollout: initial_states must be num_episodes ({num_episodes}) x S, got "
                f"{initial_states.shape}"
            )
        initial_states = np.tile(initial_states, (len(contexts), 1))
    row_seeds = np.tile(episode_seeds, len(contexts))
    if initial_states is None:
        obs = env.reset(row_seeds.tolist())  # the BatchedEnv protocol's reset
    else:
        obs = env.reset(row_seeds.tolist(), initial_states=initial_states)

    if isinstance(policy, Expert) and not isinstance(policy, ExpertPolicy):
        policy = ExpertPolicy(policy)
    expert_act = policy.bind(contexts, num_episodes) if isinstance(policy, ExpertPolicy) else None
    if monitor is not None and expert_act is not None:
        raise ValueError("rollout: a monitor needs a policy that returns a std; experts do not")

    action_dim = domain.action_dim
    num_t = env.horizon
    obs_dim = obs.shape[1]
    buffer = WindowBuffer(num_rows, obs_dim, action_dim, window_config)
    windows = buffer.reset(obs)

    observations = np.full((num_rows, num_t + 1, obs_dim), np.nan)
    observations[:, 0] = obs
    actions_log = np.full((num_rows, num_t, action_dim), np.nan)
    rewards_log = np.full((num_rows, num_t), np.nan)
    std_log: np.ndarray | None = None
    active = np.zeros((num_rows, num_t), dtype=bool)
    running = np.ones(num_rows, dtype=bool)
    num_steps = np.full(num_rows, num_t, dtype=np.int64)
    stopped_by_monitor = np.zeros(num_rows, dtype=bool)
    terminated = np.zeros(num_rows, dtype=bool)

    # The loop avoids per-step reductions where it can (at these sizes a NumPy call's overhead is
    # the cost: python -m timeit -s "import numpy as np; a = np.ones(64, bool)" "a.all()"):
    # ``all_running`` is a Python flag updated only when a row stops.
    all_running = True
    for t in range(num_t):
        if expert_act is not None:
            actions, std = _split_policy_output(expert_act(obs, t), num_rows, action_dim)
        else:
            actions, std = _split_policy_output(policy(windows), num_rows, action_dim)
        live_actions = actions if all_running else actions[running]
        if not np.isfinite(live_actions).all():
            raise ValueError(f"rollout: the policy returned NaN or inf actions at step {t}")
        if std is not None:
            if std_log is None:
                if t > 0:
                    raise ValueError(f"rollout: the policy returned a std only from step {t} on")
                std_log = np.full((num_rows, num_t, action_dim), np.nan)
            live = std if all_running else std[running]
            if not (np.isfinite(live).all() and live.min() >= 0):
                raise ValueError(f"rollout: the policy's std is negative, NaN or inf at step {t}")
            std_log[:, t] = std
        elif std_log is not None:
            raise ValueError(f"rollout: the policy stopped returning a std at step {t}")
        if monitor is not None:
            if std is None:
                raise ValueError("rollout: a monitor needs a policy that returns (actions, std)")
            stop = np.asarray(monitor(t, std.mean(axis=1)))
            if stop.shape != (num_rows,) or stop.dtype != np.bool_:
                raise ValueError(
                    f"rollout: the monitor must return a bool array of shape ({num_rows},), got "
                    f"{stop.dtype} {stop.shape}"
                )
            newly = stop & running
            if newly.any():
                running &= ~newly
                stopped_by_monitor |= newly
                num_steps[newly] = t
                all_running = False
                if not running.any():
                    break
        if not all_running:
            # Stopped rows step along (lock step) with a harmless action; their records are blanked.
            actions = np.where(running[:, None], actions, 0.0)
        obs, rewards, term, _ = env.step(actions)
        active[:, t] = running
        actions_log[:, t] = actions
        rewards_log[:, t] = rewards
        observations[:, t + 1] = obs
        if term.any():
            ended = term & running
            running &= ~ended
            terminated |= ended
            num_steps[ended] = t + 1
            all_running = False
            if not running.any():
                break
        if t + 1 < num_t:
            windows = buffer.push(actions, rewards, obs)

    # Blank everything after each row's stop so that stale values cannot be mistaken for data.
    steps = np.arange(num_t)
    actions_log[~active] = np.nan
    rewards_log[~active] = np.nan
    observations[np.arange(num_t + 1)[None, :] > num_steps[:, None]] = np.nan
    uncertainty = None
    if std_log is not None:
        queried = steps[None, :] < num_steps[:, None]
        queried |= (steps[None, :] == num_steps[:, None]) & stopped_by_monitor[:, None]
        std_log[~queried] = np.nan
        uncertainty = std_log.mean(axis=2)
    return RolloutResult(
        observations=observations,
        actions=actions_log,
        rewards=rewards_log,
        std=std_log,
        uncertainty=uncertainty,
        active=active,
        num_steps=num_steps,
        stopped_by_monitor=stopped_by_monitor,
        terminated=terminated,
        contexts=tuple(row_contexts),
        context_ids=np.repeat(np.array([c.id for c in contexts]), num_episodes),
        episode_seeds=row_seeds.astype(np.int64),
        episode_indices=np.tile(np.arange(num_episodes, dtype=np.int64), len(contexts)),
    )
