"""One trial of the scaling study: fit one family at one window size ``k`` and one
demonstration size ``n``, after choosing its setting on a validation split, then measure its
accuracy (held-out expert episodes, and the states it visits itself) and its cost.

Fairness. Every family of a seed gets the same training windows (one seeded subset of the same
expert episodes, the same subset at every ``k``), the same standardisation (each policy z-scores
inputs and targets with the training set's mean and population std, ``models.normalization``),
the same validation episodes and the same number of settings to try
(:attr:`ScalingConfig.num_candidates`); the test episodes are never seen before scoring. The
windows are built by :mod:`envs.windows` in training and in scoring alike, and the windows a
rollout's policy was given are compared with the ones scoring builds from that rollout
(:func:`check_windows_aligned`): the original code evaluated its GP on inputs shifted by one step.

Seeds. What the families share derives from the run seed and ``(domain, seed_index)`` (the
episodes) or ``(domain, seed_index, n)`` (the subset); what is a policy's own (fits, frozen draws,
predictive draws) derives from the trial's seed.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lfd.seeds import derive_seed
from studies.scaling.config import GP_FAMILIES, ScalingConfig, ScalingDomainSettings
from studies.study import TrialContext, TrialOutput
from studies.uncertainty_reward.trial import (
    _cached_arrays,
    controller_act,
    convergence_record,
    expert_reference,
    make_domain,
    make_policy,
    run_policy,
)

__all__ = [
    "Candidate",
    "check_windows_aligned",
    "expert_windows",
    "fit_measured",
    "make_candidates",
    "measure_latency_ms",
    "run_trial",
    "score_predictive",
    "training_windows",
    "trial_keys",
    "visited_windows",
]


def trial_keys(config: ScalingConfig, upstream: Any) -> list[dict]:
    """Domain x k x n x family x seed."""
    keys = []
    for domain in config.domains:
        section = config.section(domain)
        for window in section.windows:
            for num_windows in section.num_windows:
                for family in section.families:
                    for index in range(config.num_seeds):
                        keys.append(
                            {
                                "domain": domain,
                                "window": window,
                                "num_windows": num_windows,
                                "family": family,
                                "seed_index": index,
                            }
                        )
    return keys


# -- expert windows ------------------------------------------------------------------------------


def expert_windows(
    domain: Any,
    context: Any,
    section: ScalingDomainSettings,
    *,
    num_episodes: int,
    window: int,
    seed: int,
    cache: Any,
) -> dict[str, np.ndarray]:
    """Windows of seeded expert episodes in ``context``: ``inputs`` `N x D`, ``targets`` `N x A`
    (the expert's clean actions), ``episode`` and ``step`` `N` (cached)."""
    from envs.demonstrations import collect_demonstrations
    from envs.windows import WindowConfig, build_window_dataset

    def compute() -> dict[str, np.ndarray]:
        episodes = collect_demonstrations(
            domain, context, None, num_episodes, seed, action_noise=section.demo_action_noise
        )
        data = build_window_dataset(episodes, WindowConfig(size=window))
        return {
            "inputs": data.inputs,
            "targets": data.targets,
            "episode": data.episode_indices,
            "step": data.steps,
        }

    parts = (
        domain.name,
        domain.config,
        context.id,
        num_episodes,
        section.demo_action_noise,
        window,
        seed,
    )
    return _cached_arrays(cache, "expert_windows", parts, compute)


def training_windows(
    domain: Any,
    section: ScalingDomainSettings,
    *,
    window: int,
    num_windows: int,
    run_seed: int,
    seed_index: int,
    cache: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """The `n x D` training windows and `n x A` expert actions of a seed.

    The episodes depend on the seed alone (episode ``e``'s start is the same in every pool that
    holds it), the subset on the seed and ``n``; the rows are the same ``(episode, step)`` at
    every ``k``, so the window size is the only thing that changes along ``k``.
    """
    context = domain.family.resolve(section.train_label)
    num_episodes = max(section.min_demo_episodes, math.ceil(num_windows / domain.horizon))
    pool = expert_windows(
        domain,
        context,
        section,
        num_episodes=num_episodes,
        window=window,
        seed=derive_seed(run_seed, "demonstrations", domain.name, seed_index),
        cache=cache,
    )
    available = pool["inputs"].shape[0]
    if available < num_windows:
        raise ValueError(
            f"{domain.name}: {num_episodes} demonstration episodes gave {available} windows, "
            f"fewer than n = {num_windows} (episodes ended early); lower num_windows"
        )
    rng = np.random.default_rng(
        derive_seed(run_seed, "subset", domain.name, seed_index, num_windows)
    )
    rows = np.sort(rng.choice(available, size=num_windows, replace=False))
    return pool["inputs"][rows], pool["targets"][rows]


# -- candidates and fits -------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Candidate:
    """One setting a family tries: its index, a description, the model and its fit config."""

    index: int
    setting: str
    model: str
    policy: Any
    fit_config: Any


def _scaled_learning_rate(fit_config: Any, factor: float) -> Any:
    """``fit_config`` with its learning rate(s) times ``factor`` (SVI or ensemble configs)."""
    changes = {"learning_rate": fit_config.learning_rate * factor}
    if getattr(fit_config, "final_learning_rate", None) is not None:
        changes["final_learning_rate"] = fit_config.final_learning_rate * factor
    return dataclasses.replace(fit_config, **changes)


def make_candidates(
    family: str,
    section: ScalingDomainSettings,
    config: ScalingConfig,
    input_dim: int,
    action_dim: int,
    num_windows: int,
) -> list[Candidate]:
    """The family's tuning candidates, each built by the uncertainty study's ``make_policy``
    with the section's budget: a kernel per candidate for the GPs, a learning-rate factor for
    the neural families."""
    out = []
    for index in range(config.num_candidates):
        model, policy, fit_config = make_policy(family, section, input_dim, action_dim, num_windows)
        if family in GP_FAMILIES:
            kernel = config.gp_kernels[index]
            structure = dataclasses.replace(policy.config, kernel=kernel)
            policy = type(policy)(input_dim=input_dim, action_dim=action_dim, config=structure)
            setting = f"kernel={kernel}"
        else:
            factor = config.learning_rate_factors[index]
            fit_config = _scaled_learning_rate(fit_config, factor)
            setting = f"learning_rate_factor={factor:g}"
        out.append(Candidate(index, setting, model, policy, fit_config))
    return out


def _status_kib() -> dict[str, int]:
    values = {}
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            name, _, rest = line.partition(":")
            if name in ("VmHWM", "VmRSS"):
                values[name] = int(rest.split()[0])
    return values


def _reset_peak_rss() -> bool:
    """Reset the kernel's resident high-water mark of this process (Linux, ``clear_refs`` 5)."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as refs:
            refs.write("5")
        return True
    except OSError:
        return False


def fit_measured(
    candidate: Candidate, inputs: np.ndarray, targets: np.ndarray, *, seed: int, cache: Any
) -> tuple[Any, dict[str, Any]]:
    """Fit ``candidate`` (or load the same fit from the cache), measuring its time and memory.

    Peak memory is the growth of the process's resident set during the fit: the kernel's
    high-water mark (``VmHWM``) is reset just before it (``/proc/self/clear_refs``) and read
    after it, minus the resident set before it. That counts what torch, GPyTorch and NumPy
    allocate alike, which ``tracemalloc`` (Python allocations only; torch's are invisible to
    it) does not, and unlike a ``ru_maxrss`` delta it is not hidden by an earlier, larger trial
    in the same worker. Where ``clear_refs`` cannot be written, the ``ru_maxrss`` delta is
    recorded instead (a lower bound, often 0) and ``memory_method`` says so. Both are measured
    when the fit runs and kept with it in the cache.
    """
    import resource

    from inference.fit import fit
    from models.io import load_policy, save_policy

    policy = candidate.policy

    def run_fit() -> dict[str, Any]:
        before = _status_kib()["VmRSS"]
        reset = _reset_peak_rss()
        maxrss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        started = time.perf_counter()
        result = fit(
            policy, inputs, targets, config=candidate.fit_config, seed=seed, progress=False
        )
        wall = time.perf_counter() - started
        if reset:
            peak_kib = max(_status_kib()["VmHWM"] - before, 0)
            method = "vmhwm_reset"
        else:
            peak_kib = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - maxrss_before, 0)
            method = "ru_maxrss_delta"
        final = result.final_loss
        return {
            "method": result.method,
            "num_steps": int(result.num_steps),
            "final_loss": float(final) if math.isfinite(final) else None,
            "wall_time_s": wall,
            "peak_memory_mb": peak_kib / 1024.0,
            "memory_method": method,
            "solver_used": str(result.details.get("solver_used", "none")),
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
        candidate.fit_config,
        inputs,
        targets,
        seed,
    )
    hits = cache.hits
    entry = cache.directory("scaling_fit", parts, build)
    record = json.loads((entry / "fit.json").read_text())
    return load_policy(entry / "policy"), {**record, "cache_hit": cache.hits > hits}


_WARM_UP_ROWS = 40
"""Rows of the warm-up fit (thakur2019 splits its data into 20 minibatches: at least 20)."""
_WARMED: set[str] = set()
"""Models this process has fitted once already (see :func:`warm_up`)."""


def warm_up(candidate: Candidate, inputs: np.ndarray, targets: np.ndarray) -> None:
    """Fit and call a throw-away copy of ``candidate`` on a few rows, once per model and process.

    The first fit of a model class in a process pays one-off costs (lazy imports, first calls
    into torch and GPyTorch: about 1.5 s for the exact GP, more than a whole fit at small n),
    which would otherwise land on whichever trial a worker happens to run first and bend the
    fitted slopes. Nothing of it is kept, and it is seeded, so the trial's rows do not depend on
    whether it ran.
    """
    import torch

    from inference.fit import fit

    if candidate.model in _WARMED:
        return
    rows = min(_WARM_UP_ROWS, len(inputs))
    x = torch.from_numpy(np.ascontiguousarray(inputs[:rows]))
    policy = copy.deepcopy(candidate.policy)
    fit(policy, inputs[:rows], targets[:rows], config=candidate.fit_config, seed=0, progress=False)
    policy.predict(x, num_samples=2, seed=0)
    policy.controller(num_samples=2, seed=0)(x[:1])
    _WARMED.add(candidate.model)


# -- scoring -------------------------------------------------------------------------------------


def score_predictive(
    policy: Any, inputs: np.ndarray, truth: np.ndarray, *, num_samples: int, seed: int
) -> dict[str, np.ndarray]:
    """Per window: squared error of the predictive mean (mean over action dims), Gaussian NLL
    (summed over action dims) and CRPS of the draws (mean over action dims)."""
    import torch

    from studies.statistics import crps_from_samples, gaussian_nll

    prediction = policy.predict(torch.from_numpy(inputs), num_samples=num_samples, seed=seed)
    mean = prediction.mean.double().numpy()
    std = prediction.std.double().numpy()
    samples = prediction.samples.double().numpy()
    return {
        "squared_error": ((mean - truth) ** 2).mean(axis=1),
        "nll": gaussian_nll(truth, mean, std).sum(axis=1),
        "crps": crps_from_samples(truth, samples).mean(axis=1),
    }


def visited_windows(result: Any, window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The windows of every executed step of a rollout, built offline from its recorded
    observations, actions and rewards by the same builder as the training windows: `M x D`
    windows and the `M` rows and steps they belong to."""
    from envs.windows import WindowConfig, build_window_dataset

    data = build_window_dataset(result.episodes(), WindowConfig(size=window))
    return data.inputs, data.episode_indices, data.steps


def check_windows_aligned(
    recorded: np.ndarray, offline: np.ndarray, rows: np.ndarray, steps: np.ndarray
) -> None:
    """Raise if the windows a policy was given while acting (`B x T x D`) differ from those built
    offline from the same episodes (`M x D` at ``rows``, ``steps``): scoring must use exactly
    the policy's inputs, not inputs shifted by a step as in the original GP evaluation."""
    given = recorded[rows, steps]
    if given.shape != offline.shape or not np.array_equal(given, offline):
        bad = (
            np.flatnonzero(~np.all(given == offline, axis=1))
            if given.shape == offline.shape
            else []
        )
        where = f" (first at row {rows[bad[0]]}, step {steps[bad[0]]})" if len(bad) else ""
        raise RuntimeError(f"the windows scored differ from the windows the policy acted on{where}")


def label_visited_states(
    domain: Any, contexts: Sequence[Any], result: Any, rows: np.ndarray, steps: np.ndarray
) -> np.ndarray:
    """The expert's action (`M x A`) at each visited state, by the row's own context's expert."""
    per_context = result.num_rows // len(contexts)
    truth = np.empty((len(rows), domain.action_dim))
    for i, context in enumerate(contexts):
        expert = domain.make_expert(context)
        mine = (rows // per_context) == i
        for t in np.unique(steps[mine]):
            where = np.flatnonzero(mine & (steps == t))
            truth[where] = expert(result.observations[rows[where], t], step=int(t))
    return truth


def measure_latency_ms(controller: Any, inputs: np.ndarray, *, repeats: int) -> float:
    """Median wall time (ms) of one controller call on ``inputs`` (`B x D`), after 3 warm-ups."""
    import torch

    x = torch.from_numpy(np.ascontiguousarray(inputs, dtype=np.float64))
    times = []
    with torch.no_grad():
        for _ in range(3):
            controller(x)
        for _ in range(repeats):
            started = time.perf_counter()
            controller(x)
            times.append(time.perf_counter() - started)
    return 1e3 * statistics.median(times)


def _context_value(context: Any, parameter: str) -> float:
    return float(context[parameter]) if parameter else math.nan


# -- the trial -----------------------------------------------------------------------------------


def run_trial(config: ScalingConfig, key: dict, context: TrialContext) -> TrialOutput:
    """Tune and fit one family at one (k, n), score it and time it (see the module docstring)."""
    import torch

    domain_name, family = key["domain"], key["family"]
    window, num_windows, seed_index = key["window"], key["num_windows"], key["seed_index"]
    section = config.section(domain_name)
    domain = make_domain(domain_name, section)
    cache = context.cache
    training = domain.family.resolve(section.train_label)
    labels = section.eval_labels or [c.label for c in domain.family.contexts()]
    contexts = [domain.family.resolve(label) for label in labels]

    inputs, targets = training_windows(
        domain,
        section,
        window=window,
        num_windows=num_windows,
        run_seed=config.seed,
        seed_index=seed_index,
        cache=cache,
    )
    validation = expert_windows(
        domain,
        training,
        section,
        num_episodes=section.num_validation_episodes,
        window=window,
        seed=derive_seed(config.seed, "validation", domain_name, seed_index),
        cache=cache,
    )

    # -- tuning: every candidate fitted on the training windows, compared on validation --------
    from inference.fit import NonFiniteLossError

    candidates = make_candidates(
        family, section, config, inputs.shape[1], targets.shape[1], num_windows
    )
    warm_up(candidates[0], inputs, targets)
    tuning_rows, fitted, curves = [], [], []
    for candidate in candidates:
        if candidate.model == "sparse_gp":
            # The exact_gp family's sparse fallback above exact_gp_max_points is the sparse_gp
            # family's fit: one seed for both (not the trial's, which names the family), so the
            # content cache serves the second from the first instead of fitting it again.
            fit_seed = derive_seed(
                config.seed,
                "sparse_gp_fit",
                domain_name,
                window,
                num_windows,
                seed_index,
                candidate.index,
            )
        else:
            fit_seed = derive_seed(context.seed, "fit", candidate.index)
        try:
            policy, record = fit_measured(candidate, inputs, targets, seed=fit_seed, cache=cache)
        except NonFiniteLossError:
            policy, record = None, None
        scores = {"squared_error": np.array([np.nan]), "nll": np.array([np.nan])}
        if policy is not None:
            scores = score_predictive(
                policy,
                validation["inputs"],
                validation["targets"],
                num_samples=config.predictive_draws,
                seed=derive_seed(context.seed, "validation", candidate.index),
            )
        mse, nll = float(np.mean(scores["squared_error"])), float(np.mean(scores["nll"]))
        fitted.append((candidate, policy, record, mse if config.selection_metric == "mse" else nll))
        tuning_rows.append(
            {
                "candidate": candidate.index,
                "setting": candidate.setting,
                "model": candidate.model,
                "fit_failed": policy is None,
                "validation_mse": mse,
                "validation_nll": nll,
                "fit_steps": -1 if record is None else int(record["num_steps"]),
                "late_improvement": np.nan
                if record is None or record.get("late_improvement") is None
                else float(record["late_improvement"]),
                "fit_time_s": math.nan if record is None else float(record["wall_time_s"]),
            }
        )
        if record is not None and record.get("loss_curve"):
            curves.append(
                pd.DataFrame(
                    {
                        "candidate": candidate.index,
                        "model": candidate.model,
                        "point": np.arange(len(record["loss_curve"]), dtype=np.int64),
                        "step": np.asarray(record["loss_curve_steps"], dtype=np.int64),
                        "loss": np.asarray(record["loss_curve"], dtype=float),
                    }
                )
            )
    finite = [item for item in fitted if item[1] is not None and math.isfinite(item[3])]
    if not finite:
        raise RuntimeError(f"{family}: every tuning candidate failed to fit or to score")
    chosen, policy, record, _ = min(finite, key=lambda item: item[3])
    tuning = pd.DataFrame(tuning_rows)
    tuning["selected"] = tuning["candidate"] == chosen.index
    tuning["selection_metric"] = config.selection_metric

    # -- held-out expert episodes of every evaluation context ----------------------------------
    test_seed = derive_seed(config.seed, "test", domain_name, seed_index)
    held_out = []
    for c in contexts:
        episodes_of_c = expert_windows(
            domain,
            c,
            section,
            num_episodes=section.num_test_episodes,
            window=window,
            seed=test_seed,
            cache=cache,
        )
        # The subset depends on the seed and the context alone: every family and every k of a
        # seed is scored at the same (episode, step) windows.
        count = len(episodes_of_c["inputs"])
        subset = np.random.default_rng(
            derive_seed(config.seed, "test_subset", domain_name, seed_index, c.id)
        ).choice(count, size=min(section.max_heldout_windows, count), replace=False)
        held_out.append({name: values[np.sort(subset)] for name, values in episodes_of_c.items()})
    held_scores = score_predictive(
        policy,
        np.concatenate([h["inputs"] for h in held_out]),
        np.concatenate([h["targets"] for h in held_out]),
        num_samples=config.predictive_draws,
        seed=derive_seed(context.seed, "held_out"),
    )
    held_context = np.repeat(np.arange(len(contexts)), [len(h["inputs"]) for h in held_out])

    # -- the policy acting: its visited states, labelled by each context's expert ---------------
    controller = policy.controller(
        num_samples=section.num_samples, seed=derive_seed(context.seed, "controller")
    )
    eval_seed = derive_seed(config.seed, "evaluation", domain_name, seed_index)
    episodes = run_policy(
        domain,
        controller_act(controller),
        contexts,
        num_episodes=section.num_eval_episodes,
        seed=eval_seed,
        window=window,
        record_windows=True,
    )
    result = episodes.result
    offline, rows, steps = visited_windows(result, window)
    check_windows_aligned(episodes.windows, offline, rows, steps)
    per_context = result.num_rows // len(contexts)
    visited_context = rows // per_context
    rng = np.random.default_rng(derive_seed(context.seed, "visited"))
    keep = np.concatenate(
        [
            np.sort(
                rng.choice(where, size=min(section.max_visited_states, len(where)), replace=False)
            )
            for where in (np.flatnonzero(visited_context == i) for i in range(len(contexts)))
        ]
    )
    rows, steps, offline, visited_context = (
        rows[keep],
        steps[keep],
        offline[keep],
        visited_context[keep],
    )
    truth = label_visited_states(domain, contexts, result, rows, steps)
    applied = result.actions[rows, steps]
    visited_scores = score_predictive(
        policy,
        offline,
        truth,
        num_samples=config.predictive_draws,
        seed=derive_seed(context.seed, "visited_scores"),
    )
    reference = expert_reference(
        domain,
        contexts,
        num_episodes=section.num_eval_episodes,
        seed=eval_seed,
        cache=cache,
    )
    reward, expert_reward = result.total_rewards, reference["reward"]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.abs(expert_reward) > 0, reward / np.abs(expert_reward), np.nan)
        relative_regret = np.where(
            np.abs(expert_reward) > 0, (expert_reward - reward) / np.abs(expert_reward), np.nan
        )

    accuracy_rows = []
    for i, c in enumerate(contexts):
        held = held_context == i
        seen = visited_context == i
        episode_rows = slice(i * per_context, (i + 1) * per_context)
        accuracy_rows.append(
            {
                "context_id": c.id,
                "context_label": c.label,
                "context_value": _context_value(c, section.context_parameter),
                "is_training_context": c == training,
                "model": chosen.model,
                "input_dim": int(inputs.shape[1]),
                "heldout_num_windows": int(held.sum()),
                "heldout_mse": float(held_scores["squared_error"][held].mean()),
                "heldout_nll": float(held_scores["nll"][held].mean()),
                "heldout_crps": float(held_scores["crps"][held].mean()),
                "visited_num_states": int(seen.sum()),
                "visited_mse": float(((applied[seen] - truth[seen]) ** 2).mean()),
                "visited_predictive_mse": float(visited_scores["squared_error"][seen].mean()),
                "visited_nll": float(visited_scores["nll"][seen].mean()),
                "visited_crps": float(visited_scores["crps"][seen].mean()),
                "num_episodes": per_context,
                "reward": float(reward[episode_rows].mean()),
                "expert_reward": float(expert_reward[episode_rows].mean()),
                "reward_ratio": float(np.nanmean(ratio[episode_rows])),
                "relative_regret": float(np.nanmean(relative_regret[episode_rows])),
            }
        )

    # -- cost: the chosen fit, and the controller's step --------------------------------------
    pool = np.concatenate([h["inputs"] for h in held_out])
    batch_rows = np.resize(np.arange(len(pool)), config.latency_batch_size)
    num_inducing = getattr(policy.config, "num_inducing", None)
    cost = pd.DataFrame(
        [
            {
                "model": chosen.model,
                "input_dim": int(inputs.shape[1]),
                "action_dim": int(targets.shape[1]),
                "selected_candidate": int(chosen.index),
                "selected_setting": chosen.setting,
                "fit_method": str(record["method"]),
                "fit_steps": int(record["num_steps"]),
                "fit_time_s": float(record["wall_time_s"]),
                "tuning_time_s": float(np.nansum(tuning["fit_time_s"].to_numpy(float))),
                "peak_memory_mb": float(record["peak_memory_mb"]),
                "memory_method": str(record["memory_method"]),
                "num_samples": int(section.num_samples),
                "latency_single_ms": measure_latency_ms(
                    controller, pool[:1], repeats=config.latency_repeats
                ),
                "latency_batch_ms": measure_latency_ms(
                    controller, pool[batch_rows], repeats=config.latency_repeats
                ),
                "latency_batch_size": int(config.latency_batch_size),
                # The exact GP's solver is pinned by its config; the sparse GP factorises its
                # inducing-point covariance by Cholesky; the neural families solve nothing.
                "solver": getattr(
                    policy.config, "solver", "cholesky" if chosen.model == "sparse_gp" else "none"
                ),
                "solver_used": str(record["solver_used"]),
                "num_inducing": pd.NA if num_inducing is None else int(num_inducing),
                "cache_hit": bool(record["cache_hit"]),
                "torch_threads": int(torch.get_num_threads()),
            }
        ]
    )
    cost["num_inducing"] = cost["num_inducing"].astype("Int64")
    return TrialOutput(
        tables={
            "accuracy": pd.DataFrame(accuracy_rows),
            "cost": cost,
            "tuning": tuning,
            "loss_curves": pd.concat(curves, ignore_index=True)
            if curves
            else pd.DataFrame(
                {
                    "candidate": np.array([], np.int64),
                    "model": np.array([], object),
                    "point": np.array([], np.int64),
                    "step": np.array([], np.int64),
                    "loss": np.array([], float),
                }
            ),
        }
    )
