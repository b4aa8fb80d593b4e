"""One trial of the study: fit a policy family on one training setting, then act in every
evaluation context beside the context's expert, and score the policy's predictive calibration.

Seeds. What every family of a seed must share derives from the run seed and the part of the key
it is shared over, so the comparison between families (and between the two settings) is paired:
the demonstrations of a context (``domain, seed_index, context``), the evaluation start states and
the episodes that set Omega (``domain, seed_index``). What is the policy's own (the fit, the
controller's frozen draws, the calibration draws) derives from the trial's seed.

Reference. Every evaluation episode has the context's expert on the same start (rollouts give
every context the same seeded start states), so the regret ``expert r_d - r_d`` is the policy's
own shortfall rather than the context's difficulty; the sliding block also has its exact optimum
(the finite-horizon LQR), the Furuta pendulum its swing-up success.
"""

from __future__ import annotations

import io
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lfd.seeds import derive_seed
from studies.study import TrialContext, TrialOutput
from studies.uncertainty_reward.config import DomainSettings, UncertaintyRewardConfig

__all__ = [
    "COVERAGE_LEVELS",
    "EvaluationContext",
    "PolicyEpisodes",
    "build_episode_rows",
    "evaluation_contexts",
    "expert_reference",
    "failure_flags",
    "make_domain",
    "run_policy",
    "run_trial",
    "summarise_uncertainty",
    "training_contexts",
    "trial_keys",
]

COVERAGE_LEVELS = (0.5, 0.8, 0.9, 0.95)
"""Central-interval levels whose coverage the calibration table reports."""

Act = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""``act(windows B x D) -> (action mean, epistemic std, total std)``, each `B x A`."""


def trial_keys(config: UncertaintyRewardConfig, upstream: Any) -> list[dict]:
    """Domain x family x setting x seed."""
    return [
        {"domain": domain, "family": family, "setting": setting, "seed_index": index}
        for domain in config.domains
        for family in config.section(domain).families
        for setting in config.settings
        for index in range(config.num_seeds)
    ]


# -- contexts ------------------------------------------------------------------------------------


def make_domain(name: str, section: DomainSettings) -> Any:
    """The domain with the section's horizon (0: the domain's own)."""
    import envs  # noqa: F401  (registers the domains)
    from envs.domains import get_domain

    return get_domain(name, horizon=section.horizon) if section.horizon else get_domain(name)


def training_contexts(domain: Any, section: DomainSettings, setting: str) -> list[Any]:
    """The listed contexts of a training setting."""
    labels = [section.train_single] if setting == "single" else list(section.train_set)
    return [domain.family.resolve(label) for label in labels]


@dataclass(frozen=True)
class EvaluationContext:
    """An evaluation context and where it comes from."""

    context: Any
    listed: bool
    in_continuum: bool


def continuum_values(section: DomainSettings) -> list[float]:
    """The continuum's parameter values (6 significant digits, so that ids stay readable)."""
    if not section.continuum_num:
        return []
    start, stop, num = section.continuum_start, section.continuum_stop, section.continuum_num
    if section.continuum_spacing == "log":
        values = np.geomspace(start, stop, num)
    else:
        values = np.linspace(start, stop, num)
    return [float(f"{v:.6g}") for v in values]


def evaluation_contexts(domain: Any, section: DomainSettings) -> list[EvaluationContext]:
    """The listed evaluation contexts, then the continuum's that are not listed among them."""
    family = domain.family
    listed = (
        [family.resolve(label) for label in section.eval_labels]
        if section.eval_labels
        else list(family.contexts())
    )
    continuum = [
        family.labelled(family.make_context(**{section.continuum_parameter: value}))
        for value in continuum_values(section)
    ]
    on_continuum = set(continuum)
    out = [EvaluationContext(c, True, c in on_continuum) for c in listed]
    seen = set(listed)
    for context in continuum:
        if context not in seen:
            seen.add(context)
            out.append(EvaluationContext(context, family.label_of(context) is not None, True))
    return out


# -- demonstrations and fits -----------------------------------------------------------------------


def _cached_arrays(cache: Any, kind: str, parts: Any, compute: Callable[[], dict]) -> dict:
    return compute() if cache is None else cache.arrays(kind, parts, compute)


def demonstration_windows(
    domain: Any,
    section: DomainSettings,
    training: Sequence[Any],
    *,
    run_seed: int,
    seed_index: int,
    cache: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """The training windows (`N x D`) and the expert's actions (`N x A`) of the training contexts.

    Each context's episodes have their own seed (shared by every setting that trains on it).
    """
    from envs.demonstrations import collect_demonstrations
    from envs.windows import WindowConfig, build_window_dataset

    episodes = []
    for context in training:
        seed = derive_seed(run_seed, "demonstrations", domain.name, seed_index, context.id)

        def compute(context: Any = context, seed: int = seed) -> dict[str, np.ndarray]:
            named = section.demo_initial_states or None
            demos = collect_demonstrations(
                domain,
                context,
                None,
                None if named else section.demos_per_context,
                seed,
                initial_states=named,
                action_noise=section.demo_action_noise,
            )
            data = build_window_dataset(demos, WindowConfig(size=section.window))
            return {"inputs": data.inputs, "targets": data.targets}

        parts = (
            domain.name,
            domain.config,
            context.id,
            section.demo_initial_states or section.demos_per_context,
            section.demo_action_noise,
            section.window,
            seed,
        )
        episodes.append(_cached_arrays(cache, "demonstrations", parts, compute))
    inputs = np.concatenate([e["inputs"] for e in episodes])
    targets = np.concatenate([e["targets"] for e in episodes])
    return inputs, targets


def svi_budget(section: Any) -> Any:
    """The SVI config of BBB and MC-dropout from a study section's ``bnn_*`` fields: a fixed
    number of steps where ``bnn_steps`` is set, else ``bnn_epochs`` passes over the data."""
    from inference.svi import SVIConfig

    return SVIConfig(
        num_epochs=section.bnn_epochs,
        num_steps=section.bnn_steps or None,
        batch_size=section.bnn_batch_size,
        learning_rate=section.bnn_learning_rate,
        final_learning_rate=section.bnn_final_learning_rate,
    )


def thakur2019_budget(section: Any) -> Any:
    """The original code's SVI config from a section's ``thakur2019_*`` fields: its
    ``thakur2019_epochs`` of 20 minibatches, or, where ``thakur2019_steps`` is set, that many
    steps on minibatches of ``thakur2019_batch_size`` rows (its optimiser, ELBO and snapshot
    rule kept)."""
    from inference.svi import SVIConfig

    if not section.thakur2019_steps:
        return SVIConfig.thakur2019(num_epochs=section.thakur2019_epochs)
    return SVIConfig.thakur2019(
        num_steps=section.thakur2019_steps,
        num_minibatches=None,
        batch_size=section.thakur2019_batch_size,
    )


def make_policy(
    family: str, section: DomainSettings, input_dim: int, action_dim: int, num_windows: int
) -> tuple[str, Any, Any]:
    """``(model name, unfitted policy, fit config)`` of a family with the section's budget.

    BBB is the paper-intended one (one mean-field posterior, ``N(0, 1)`` prior, learned Gaussian
    noise); its noise and posterior scales start small, as noiseless expert demonstrations need
    (README, "BBB training length matters"). ``exact_gp`` becomes the sparse GP above
    ``exact_gp_max_points`` windows.
    """
    from inference.ensemble import DeepEnsembleFitConfig
    from inference.gp import ExactGPFitConfig, SparseGPFitConfig
    from models import (
        BBBConfig,
        BBBPolicy,
        DeepEnsembleConfig,
        DeepEnsemblePolicy,
        ExactGPPolicy,
        MCDropoutConfig,
        MCDropoutPolicy,
        SparseGPConfig,
        SparseGPPolicy,
        Thakur2019Config,
        Thakur2019Policy,
    )

    dims = {"input_dim": input_dim, "action_dim": action_dim}
    svi = svi_budget(section)
    hidden = tuple(section.hidden_sizes)
    if family == "bbb":
        config = BBBConfig(
            hidden_sizes=hidden,
            prior_scale=1.0,
            noise_scale=0.01,
            learn_noise=True,
            init_scale=1e-3,
        )
        return "bbb", BBBPolicy(**dims, config=config), svi
    if family == "mc_dropout":
        config = MCDropoutConfig(hidden_sizes=hidden, noise_scale=0.01)
        return "mc_dropout", MCDropoutPolicy(**dims, config=config), svi
    if family == "thakur2019":
        fit_config = thakur2019_budget(section)
        return "thakur2019", Thakur2019Policy(**dims, config=Thakur2019Config()), fit_config
    if family == "exact_gp" and num_windows <= section.exact_gp_max_points:
        return "exact_gp", ExactGPPolicy(**dims), ExactGPFitConfig(max_steps=section.exact_gp_steps)
    if family in ("exact_gp", "sparse_gp"):
        config = SparseGPConfig(num_inducing=min(section.sparse_gp_inducing, num_windows))
        fit_config = SparseGPFitConfig(
            num_steps=section.sparse_gp_steps, batch_size=section.sparse_gp_batch_size
        )
        return "sparse_gp", SparseGPPolicy(**dims, config=config), fit_config
    if family == "deep_ensemble":
        config = DeepEnsembleConfig(num_members=section.ensemble_members, hidden_sizes=hidden)
        fit_config = DeepEnsembleFitConfig(
            num_steps=section.ensemble_steps,
            batch_size=section.ensemble_batch_size,
            learning_rate=section.ensemble_learning_rate,
        )
        return "deep_ensemble", DeepEnsemblePolicy(**dims, config=config), fit_config
    raise ValueError(f"unknown policy family {family!r}")


def _float_or_nan(value: Any) -> float:
    return np.nan if value is None else float(value)


def convergence_record(result: Any) -> dict[str, Any]:
    """What a fit's record keeps of its loss path: a 50-point curve and its late improvement
    (:func:`inference.fit.late_improvement`), the evidence that a step budget sufficed."""
    from inference.fit import late_improvement, loss_curve

    steps, losses = loss_curve(result.losses)
    return {
        "loss_curve_steps": steps,
        "loss_curve": losses,
        "late_improvement": late_improvement(result.losses),
    }


def fit_policy(
    policy: Any, fit_config: Any, inputs: np.ndarray, targets: np.ndarray, *, seed: int, cache: Any
) -> tuple[Any, dict[str, Any]]:
    """Fit ``policy`` (or load the same fit from the cache); returns it and the fit's record."""
    from inference.fit import fit
    from models.io import load_policy, save_policy

    def run_fit() -> dict[str, Any]:
        result = fit(policy, inputs, targets, config=fit_config, seed=seed, progress=False)
        final = result.final_loss
        return {
            "method": result.method,
            "num_steps": int(result.num_steps),
            "final_loss": float(final) if math.isfinite(final) else None,
            "wall_time_s": float(result.wall_time_s),
            **convergence_record(result),
        }

    if cache is None:
        return policy, {**run_fit(), "cache_hit": False}

    def build(tmp: Path) -> None:
        record = run_fit()
        save_policy(policy, tmp / "policy")
        (tmp / "fit.json").write_text(json.dumps(record))

    parts = (
        type(policy).__name__,
        policy.input_dim,
        policy.action_dim,
        policy.config,
        fit_config,
        inputs,
        targets,
        seed,
    )
    hits = cache.hits
    entry = cache.directory("fit", parts, build)
    record = json.loads((entry / "fit.json").read_text())
    # The loaded policy predicts bit-identically to the fitted one (models.io), so a trial gives
    # the same rows whether its fit was cached or not.
    return load_policy(entry / "policy"), {**record, "cache_hit": cache.hits > hits}


# -- acting --------------------------------------------------------------------------------------


def controller_act(controller: Any) -> Act:
    """A controller as an :data:`Act`: its predictive mean, epistemic and total std."""
    import torch

    def act(windows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with torch.no_grad():
            prediction = controller(torch.from_numpy(np.asarray(windows, dtype=np.float64)))
        if prediction.epistemic_std is None:
            raise ValueError("the policy's controller reports no epistemic_std")
        return (
            prediction.mean.double().numpy(),
            prediction.epistemic_std.double().numpy(),
            prediction.std.double().numpy(),
        )

    return act


@dataclass(frozen=True, eq=False)
class PolicyEpisodes:
    """Episodes of a policy with both of its uncertainties at every step.

    Attributes:
        result: the :class:`~envs.rollouts.RolloutResult` (its ``uncertainty`` is the epistemic
            sigma_t).
        epistemic: `B x T` epistemic sigma_t (NaN after an episode's end).
        total: `B x T` total sigma_t.
        windows: `B x T x D` the windows the policy saw (``None`` unless recorded).
    """

    result: Any
    epistemic: np.ndarray
    total: np.ndarray
    windows: np.ndarray | None


def run_policy(
    domain: Any,
    act: Act,
    contexts: Sequence[Any],
    *,
    num_episodes: int,
    seed: int,
    window: int,
    record_windows: bool = False,
) -> PolicyEpisodes:
    """Seeded episodes of ``act`` in every context, all in one batch (its mean acts)."""
    from envs.rollouts import rollout

    totals: list[np.ndarray] = []
    seen: list[np.ndarray] = []

    def policy(windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean, epistemic, total = act(windows)
        totals.append(np.asarray(total, dtype=np.float64).mean(axis=1))
        if record_windows:
            seen.append(np.array(windows, dtype=np.float64))
        return mean, epistemic

    result = rollout(
        domain, list(contexts), policy, num_episodes=num_episodes, seed=seed, window=window
    )
    num_rows, horizon = result.rewards.shape
    valid = np.arange(horizon)[None, :] < result.num_steps[:, None]
    total = np.full((num_rows, horizon), np.nan)
    total[:, : len(totals)] = np.stack(totals, axis=1)
    total[~valid] = np.nan
    epistemic = np.where(valid, result.uncertainty, np.nan)
    windows = None
    if record_windows:
        windows = np.full((num_rows, horizon, seen[0].shape[1]), np.nan)
        windows[:, : len(seen)] = np.stack(seen, axis=1)
    return PolicyEpisodes(result=result, epistemic=epistemic, total=total, windows=windows)


def compute_omega_of(
    domain: Any,
    act: Act,
    training: Sequence[Any],
    section: DomainSettings,
    *,
    seed: int,
) -> float:
    """Omega: the training contexts' mean epistemic sigma_t on their own episodes, combined by
    the section's rule (the detector's threshold basis, as after a fit in Algorithm 1)."""
    from lfd.detector import compute_omega

    episodes = run_policy(
        domain,
        act,
        training,
        num_episodes=section.num_omega_episodes,
        seed=seed,
        window=section.window,
    )
    per_context = [
        float(
            np.nanmean(
                episodes.epistemic[
                    i * section.num_omega_episodes : (i + 1) * section.num_omega_episodes
                ]
            )
        )
        for i in range(len(training))
    ]
    return compute_omega(per_context, section.detector_omega_rule)


def expert_reference(
    domain: Any,
    contexts: Sequence[Any],
    *,
    num_episodes: int,
    seed: int,
    cache: Any,
) -> dict[str, np.ndarray]:
    """Each context's expert on the evaluation start states: `B` rewards, success (NaN where the
    domain has none) and the optimum's reward (NaN where none is known), rows as the policy's."""
    from envs.rollouts import ExpertPolicy, rollout

    def compute() -> dict[str, np.ndarray]:
        experts = ExpertPolicy({c: domain.make_expert(c) for c in contexts})
        result = rollout(
            domain, list(contexts), experts, num_episodes=num_episodes, seed=seed, window=1
        )
        success = np.full(result.num_rows, np.nan)
        if domain.name == "Furuta":
            from envs.furuta import compute_swing_up_success

            success = compute_swing_up_success(result.observations, domain.config).astype(float)
        optimal = np.full(result.num_rows, np.nan)
        if domain.name == "SlidingBlock":
            # The finite-horizon LQR is the exact optimum of the episode (README, the main job).
            best = ExpertPolicy(
                {c: domain.make_expert(c, gains="finite_horizon") for c in contexts}
            )
            optimal = rollout(
                domain, list(contexts), best, num_episodes=num_episodes, seed=seed, window=1
            ).total_rewards
        return {"reward": result.total_rewards, "success": success, "optimal": optimal}

    parts = (domain.name, domain.config, [c.id for c in contexts], num_episodes, seed)
    return _cached_arrays(cache, "expert_evaluation", parts, compute)


def summarise_uncertainty(
    episodes: PolicyEpisodes, section: DomainSettings, omega: float
) -> dict[str, np.ndarray]:
    """Per episode: sigma_d (sums and means of both sigma_t), the detector's smoothed sigma_t
    (its mean, and its max from t_start on) and where the detector fired at c * Omega."""
    from lfd.detector import DetectorConfig, replay_detector

    detector = DetectorConfig(
        c=section.detector_c,
        m=section.detector_m,
        t_start=section.detector_t_start,
        omega_rule=section.detector_omega_rule,
    )
    lengths = episodes.result.num_steps
    horizon = episodes.epistemic.shape[1]
    steps = np.arange(horizon)[None, :]
    valid = steps < lengths[:, None]
    decided = valid & (steps >= section.detector_t_start - 1)
    decided = np.where(decided.any(axis=1, keepdims=True), decided, valid)
    out: dict[str, np.ndarray] = {}
    for kind, trace in (("epistemic", episodes.epistemic), ("total", episodes.total)):
        replay = replay_detector(np.nan_to_num(trace), detector, omega=omega, lengths=lengths)
        out[f"sigma_sum_{kind}"] = np.where(valid, trace, 0.0).sum(axis=1)
        out[f"sigma_mean_{kind}"] = out[f"sigma_sum_{kind}"] / np.maximum(lengths, 1)
        out[f"smoothed_mean_{kind}"] = np.where(valid, replay.smoothed, 0.0).sum(
            axis=1
        ) / np.maximum(lengths, 1)
        out[f"smoothed_max_{kind}"] = np.where(decided, replay.smoothed, -np.inf).max(axis=1)
        if kind == "epistemic":
            out["detector_fired"] = replay.fired
            out["detector_step"] = replay.fire_step.astype(np.int64)
            out["threshold"] = replay.threshold
    return out


FILMSTRIP_ROLES = ("trained", "untrained")
"""The two episodes of a filmstrip artifact: the training context, and the untrained one."""


def filmstrip_env_options(domain_name: str) -> dict[str, Any]:
    """Frame options of a domain's env: a small MuJoCo frame from the camera that follows the
    body (the stock free camera stays put while HalfCheetah runs out of view)."""
    if domain_name in ("HalfCheetah", "Swimmer"):
        return {"width": 240, "height": 180, "camera_name": "track"}
    return {}


def record_filmstrips(
    domain: Any,
    act: Act,
    section: DomainSettings,
    contexts: Sequence[Any],
    *,
    omega: float,
    seed: int,
    num_frames: int,
) -> bytes:
    """``filmstrip.npz``: for each of :data:`FILMSTRIP_ROLES` (``contexts`` in that order) one
    seeded episode's frames and its epistemic sigma_t, smoothed sigma_t and rewards, the
    detector's threshold c * Omega and the step where it would have fired (-1: never), as
    :func:`summarise_uncertainty` replays it on the evaluation episodes."""
    from envs.filmstrip import record_filmstrip
    from lfd.detector import DetectorConfig, replay_detector

    detector = DetectorConfig(
        c=section.detector_c,
        m=section.detector_m,
        t_start=section.detector_t_start,
        omega_rule=section.detector_omega_rule,
    )

    def policy(windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean, epistemic, _ = act(windows)
        return mean, epistemic

    arrays: dict[str, np.ndarray] = {
        "omega": np.float64(omega),
        "c": np.float64(section.detector_c),
        "m": np.int64(section.detector_m),
        "t_start": np.int64(section.detector_t_start),
    }
    for role, context in zip(FILMSTRIP_ROLES, contexts, strict=True):
        strip = record_filmstrip(
            domain,
            context,
            policy,
            window=section.window,
            seed=seed,
            num_frames=num_frames,
            env_options=filmstrip_env_options(domain.name),
        )
        replay = replay_detector(strip.uncertainty, detector, omega=omega)
        arrays.update(
            {
                f"{role}_context": np.array(strip.context_label),
                f"{role}_frames": strip.frames,
                f"{role}_frame_steps": strip.frame_steps,
                f"{role}_sigma": strip.uncertainty,
                f"{role}_smoothed": replay.smoothed[0],
                f"{role}_rewards": strip.rewards,
                f"{role}_fire_step": np.int64(replay.fire_step[0]),
                f"{role}_threshold": np.float64(replay.threshold[0]),
            }
        )
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def failure_flags(
    rule: str,
    fraction: float,
    *,
    reward: np.ndarray,
    expert_reward: np.ndarray,
    optimal_reward: np.ndarray,
    success: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``(failed by the domain's rule, failed against the expert)`` per episode.

    A shortfall rule fails an episode whose reward falls short of the reference's on the same
    start by more than ``fraction`` of the reference's absolute reward: for costs (negative
    rewards) at 0.5 a cost above 1.5x the reference's, for positive rewards a reward below half
    of it.
    """

    def shortfall(reference: np.ndarray) -> np.ndarray:
        return (reference - reward) > fraction * np.abs(reference)

    against_expert = shortfall(expert_reward)
    if rule == "expert_shortfall":
        return against_expert, against_expert
    if rule == "optimum_shortfall":
        if not np.isfinite(optimal_reward).all():
            raise ValueError(
                "failure rule optimum_shortfall needs the optimum (sliding block only)"
            )
        return shortfall(optimal_reward), against_expert
    if rule == "no_swing_up":
        if not np.isfinite(success).all():
            raise ValueError("failure rule no_swing_up needs swing-up success (Furuta only)")
        return success < 0.5, against_expert
    raise ValueError(f"unknown failure rule {rule!r}")


def build_episode_rows(
    domain: Any,
    section: DomainSettings,
    evaluation: Sequence[EvaluationContext],
    training: Sequence[Any],
    episodes: PolicyEpisodes,
    reference: dict[str, np.ndarray],
    summary: dict[str, np.ndarray],
    *,
    omega: float,
    model: str,
    fit_time_s: float,
) -> pd.DataFrame:
    """The ``episodes`` table of one trial (without the trial-key columns)."""
    result = episodes.result
    family = domain.family
    per_context = result.num_rows // len(evaluation)
    rows_context = [e for e in evaluation for _ in range(per_context)]
    reward = result.total_rewards
    expert = reference["reward"]
    success = np.full(result.num_rows, np.nan)
    if domain.name == "Furuta":
        from envs.furuta import compute_swing_up_success

        success = compute_swing_up_success(result.observations, domain.config).astype(float)
    failed, failed_vs_expert = failure_flags(
        section.failure,
        section.failure_fraction,
        reward=reward,
        expert_reward=expert,
        optimal_reward=reference["optimal"],
        success=success,
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.abs(expert) > 0, reward / np.abs(expert), np.nan)
    training_ids = ";".join(c.id for c in training)
    distances = {e.context: family.distance(e.context, training) for e in evaluation}

    def flag(values: np.ndarray) -> pd.array:
        return pd.array(
            [None if math.isnan(v) else bool(v >= 0.5) for v in values], dtype="boolean"
        )

    frame = pd.DataFrame(
        {
            "context_id": result.context_ids.astype(str),
            "episode": result.episode_indices.astype(np.int64),
            "context_label": pd.array([e.context.label for e in rows_context], dtype=object),
            "listed": [e.listed for e in rows_context],
            "in_continuum": [e.in_continuum for e in rows_context],
            "context_value": [
                float(e.context[section.continuum_parameter])
                if section.continuum_parameter
                else np.nan
                for e in rows_context
            ],
            "distance": [float(distances[e.context]) for e in rows_context],
            "is_training_context": [e.context in set(training) for e in rows_context],
            "training_contexts": training_ids,
            "model": model,
            "start_seed": result.episode_seeds.astype(np.int64),
            "num_steps": result.num_steps.astype(np.int64),
            "reward": reward,
            "expert_reward": expert,
            "optimal_reward": reference["optimal"],
            "regret": expert - reward,
            "reward_ratio": ratio,
            "success": flag(success),
            "expert_success": flag(reference["success"]),
            "failed": failed,
            "failed_vs_expert": failed_vs_expert,
            **{name: summary[name] for name in _SUMMARY_COLUMNS},
            "omega": float(omega),
            "threshold": summary["threshold"],
            "detector_fired": summary["detector_fired"],
            "detector_step": summary["detector_step"],
            "fit_time_s": float(fit_time_s),
        }
    )
    return frame


_SUMMARY_COLUMNS = (
    "sigma_sum_epistemic",
    "sigma_sum_total",
    "sigma_mean_epistemic",
    "sigma_mean_total",
    "smoothed_mean_epistemic",
    "smoothed_max_epistemic",
    "smoothed_mean_total",
    "smoothed_max_total",
)


# -- calibration ---------------------------------------------------------------------------------


def score_calibration(
    policy: Any,
    domain: Any,
    evaluation: Sequence[EvaluationContext],
    training: Sequence[Any],
    episodes: PolicyEpisodes,
    config: UncertaintyRewardConfig,
    *,
    model: str,
    seed: int,
) -> tuple[pd.DataFrame, pd.DataFrame, bytes]:
    """The calibration tables and the posterior-predictive artifact (``.npz`` bytes).

    At ``calibration_states`` states each context's episodes visited (drawn uniformly among the
    executed steps), the policy's posterior predictive (``calibration_draws`` draws with noise) is
    scored against the context's expert's action at that state.
    """
    import scipy.stats
    import torch

    from studies.statistics import (
        central_coverage,
        crps_from_samples,
        gaussian_nll,
        pit_values,
    )

    rng = np.random.default_rng(seed)
    result, windows = episodes.result, episodes.windows
    assert windows is not None
    per_context = result.num_rows // len(evaluation)
    picked: list[tuple[int, int, int]] = []  # (context index, row, step)
    for i in range(len(evaluation)):
        rows = np.arange(i * per_context, (i + 1) * per_context)
        cells = [(b, t) for b in rows for t in range(int(result.num_steps[b]))]
        count = min(config.calibration_states, len(cells))
        for j in np.sort(rng.choice(len(cells), size=count, replace=False)):
            picked.append((i, *cells[j]))
    context_index = np.array([p[0] for p in picked])
    rows = np.array([p[1] for p in picked])
    steps = np.array([p[2] for p in picked])
    truth = np.empty((len(picked), domain.action_dim))
    for i, item in enumerate(evaluation):
        expert = domain.make_expert(item.context)
        for t in np.unique(steps[context_index == i]):
            where = np.flatnonzero((context_index == i) & (steps == t))
            truth[where] = expert(result.observations[rows[where], t], step=int(t))
    inputs = torch.from_numpy(windows[rows, steps])
    prediction = policy.predict(inputs, num_samples=config.calibration_draws, seed=seed)
    samples = prediction.samples.double().numpy()
    mean = prediction.mean.double().numpy()
    std = prediction.std.double().numpy()
    epistemic = (
        prediction.epistemic_std.double().numpy() if prediction.epistemic_std is not None else std
    )
    nll = gaussian_nll(truth, mean, std).sum(axis=1)
    crps = crps_from_samples(truth, samples)
    coverage = central_coverage(truth, samples, COVERAGE_LEVELS)
    pit = pit_values(truth, samples)
    summary_rows, state_rows = [], []
    for i, item in enumerate(evaluation):
        where = context_index == i
        if not where.any():
            continue
        context_pit = pit[where].ravel()
        summary_rows.append(
            {
                "context_id": item.context.id,
                "distance": float(domain.family.distance(item.context, training)),
                "model": model,
                "num_states": int(where.sum()),
                "nll": float(nll[where].mean()),
                "crps": float(crps[where].mean()),
                **{
                    f"coverage_{round(100 * level)}": float(coverage[level][where].mean())
                    for level in COVERAGE_LEVELS
                },
                "pit_mean": float(context_pit.mean()),
                "pit_ks": float(scipy.stats.kstest(context_pit, "uniform").statistic),
                "rmse": float(np.sqrt(np.mean((mean[where] - truth[where]) ** 2))),
                "sharpness": float(std[where].mean()),
                "mean_epistemic_std": float(epistemic[where].mean()),
            }
        )
        for state, n in enumerate(np.flatnonzero(where)):
            for a in range(domain.action_dim):
                state_rows.append(
                    {
                        "context_id": item.context.id,
                        "state": state,
                        "action_index": a,
                        "episode": int(result.episode_indices[rows[n]]),
                        "step": int(steps[n]),
                        "expert_action": float(truth[n, a]),
                        "mean": float(mean[n, a]),
                        "std": float(std[n, a]),
                        "epistemic_std": float(epistemic[n, a]),
                        "pit": float(pit[n, a]),
                    }
                )
    keep = np.sort(
        rng.choice(len(picked), size=min(config.artifact_states, len(picked)), replace=False)
    )
    buffer = io.BytesIO()
    np.savez_compressed(
        buffer,
        context_id=np.array([evaluation[i].context.id for i in context_index[keep]], dtype=str),
        episode=result.episode_indices[rows[keep]],
        step=steps[keep],
        window=windows[rows[keep], steps[keep]],
        expert_action=truth[keep],
        samples=samples[: config.artifact_draws, keep].astype(np.float32),
        mean=mean[keep],
        std=std[keep],
        epistemic_std=epistemic[keep],
    )
    return pd.DataFrame(summary_rows), pd.DataFrame(state_rows), buffer.getvalue()


# -- the trial -----------------------------------------------------------------------------------


def run_trial(config: UncertaintyRewardConfig, key: dict, context: TrialContext) -> TrialOutput:
    """Fit one family on one setting and evaluate it (see the module docstring)."""
    domain_name, family, setting = key["domain"], key["family"], key["setting"]
    seed_index = key["seed_index"]
    section = config.section(domain_name)
    domain = make_domain(domain_name, section)
    if section.detector_t_start > domain.horizon:
        raise ValueError(
            f"{domain_name}: detector_t_start {section.detector_t_start} exceeds the horizon "
            f"{domain.horizon}"
        )
    training = training_contexts(domain, section, setting)
    evaluation = evaluation_contexts(domain, section)
    contexts = [e.context for e in evaluation]
    cache = context.cache
    inputs, targets = demonstration_windows(
        domain, section, training, run_seed=config.seed, seed_index=seed_index, cache=cache
    )
    model, policy, fit_config = make_policy(
        family, section, inputs.shape[1], targets.shape[1], inputs.shape[0]
    )
    started = time.perf_counter()
    policy, record = fit_policy(
        policy, fit_config, inputs, targets, seed=derive_seed(context.seed, "fit"), cache=cache
    )
    fit_time = record["wall_time_s"] if record["cache_hit"] else time.perf_counter() - started

    act = controller_act(
        policy.controller(
            num_samples=section.num_samples, seed=derive_seed(context.seed, "controller")
        )
    )
    omega = compute_omega_of(
        domain,
        act,
        training,
        section,
        seed=derive_seed(config.seed, "omega", domain_name, seed_index),
    )
    eval_seed = derive_seed(config.seed, "evaluation", domain_name, seed_index)
    episodes = run_policy(
        domain,
        act,
        contexts,
        num_episodes=section.num_eval_episodes,
        seed=eval_seed,
        window=section.window,
        record_windows=True,
    )
    reference = expert_reference(
        domain, contexts, num_episodes=section.num_eval_episodes, seed=eval_seed, cache=cache
    )
    summary = summarise_uncertainty(episodes, section, omega)
    episode_rows = build_episode_rows(
        domain,
        section,
        evaluation,
        training,
        episodes,
        reference,
        summary,
        omega=omega,
        model=model,
        fit_time_s=fit_time,
    )
    calibration, states, artifact = score_calibration(
        policy,
        domain,
        evaluation,
        training,
        episodes,
        config,
        model=model,
        seed=derive_seed(context.seed, "calibration"),
    )
    fits = pd.DataFrame(
        [
            {
                "model": model,
                "training_contexts": ";".join(c.id for c in training),
                "num_windows": int(inputs.shape[0]),
                "input_dim": int(inputs.shape[1]),
                "omega": float(omega),
                "omega_rule": section.detector_omega_rule,
                "fit_method": str(record["method"]),
                "fit_steps": int(record["num_steps"]),
                "final_loss": np.nan
                if record["final_loss"] is None
                else float(record["final_loss"]),
                "late_improvement": _float_or_nan(record.get("late_improvement")),
                "fit_time_s": float(fit_time),
                "cache_hit": bool(record["cache_hit"]),
            }
        ]
    )
    loss_curves = pd.DataFrame(
        {
            "model": model,
            "fit_method": str(record["method"]),
            "point": np.arange(len(record.get("loss_curve", ())), dtype=np.int64),
            "step": np.asarray(record.get("loss_curve_steps", ()), dtype=np.int64),
            "loss": np.asarray(record.get("loss_curve", ()), dtype=float),
        }
    )
    artifacts = {"posterior_predictive.npz": artifact}
    if config.filmstrip_frames and setting == "single" and seed_index == 0:
        untrained = domain.family.resolve(section.filmstrip_context)
        artifacts["filmstrip.npz"] = record_filmstrips(
            domain,
            act,
            section,
            [training[0], untrained],
            omega=omega,
            seed=eval_seed,
            num_frames=config.filmstrip_frames,
        )
    return TrialOutput(
        tables={
            "episodes": episode_rows,
            "fits": fits,
            "loss_curves": loss_curves,
            "calibration": calibration,
            "calibration_states": states,
        },
        artifacts=artifacts,
    )
