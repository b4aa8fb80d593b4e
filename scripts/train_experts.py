"""Train, export and score one expert per MuJoCo context (HalfCheetah, Swimmer; contexts 0..9).

Needs the ``experts`` extra (stable-baselines3, sb3-contrib); the exported experts do not.

Run one worker per core (both may run the same command: each job is claimed with a lock file, so
two workers never train the same context)::

    nohup nice -n 10 .venv/bin/python scripts/train_experts.py --domains HalfCheetah Swimmer \
        > /work/logs/train_experts_1.log 2>&1 &

What a job does (domain, context label):

1. Skip it if ``envs/experts/<Domain>/context-<label>.json`` exists (finished) .
2. Train with the domain's :class:`ExpertTrainingConfig` in the ``faithful`` physics mode, seeded,
   in chunks; after every chunk the state (policy and optimiser state dicts, observation
   statistics, counters, CPU seconds) is written atomically with ``torch.save`` and read back with
   ``torch.load(weights_only=True)``, so an interrupted run continues where it stopped. A resumed
   run is not bit-identical to an uninterrupted one (the envs restart their episodes), which is
   recorded in the expert's JSON (``training.num_resumes``).
3. Stop at ``total_timesteps`` or when the expert's ``max_cpu_seconds`` of process CPU time (for
   all its attempts together) are spent, whichever is first.
4. Export the policy to the runtime format (:func:`envs.experts.save_expert`) and check that the
   exported MLP reproduces SB3's deterministic ``predict`` on observations from a rollout
   (max abs difference ``<= 1e-5``; float32 networks agree to ~1e-7 in practice).
5. Score it: mean return of 10 seeded deterministic 1000-step episodes on its own context. Below
   the domain's quality bar, train again with the next seed (up to ``--max-attempts``) on what
   is left of the CPU budget (no new attempt with less than ``MIN_ATTEMPT_CPU_SECONDS``); the
   best-scoring attempt is exported either way and its JSON says whether it passed.
6. Record the exported expert's open-loop check data beside it (``context-<label>.check.npz``:
   observations of its check-seed episode and the network's actions on them;
   :mod:`envs.experts.check_data`, which also says how to record it again for every committed
   expert). The returns in the JSON are this machine's; the tests compare other machines' runs
   with them statistically.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import platform
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from checks.cli import (
    CommandParser,
    exit_quietly_on_interrupt,
    integer,
    output_directory,
    refuse_repeats,
    run_command,
)

PROG = "scripts/train_experts.py"
DOMAINS = ("HalfCheetah", "Swimmer")
REPO_ROOT = Path(__file__).resolve().parents[1]


def parse_labels(text: str) -> list[str]:
    """``"0-9"``, ``"0,3,5"`` or a mix (``"0-2,7"``) as context labels; argparse type."""
    labels: list[str] = []
    for part in text.split(","):
        lo, dash, hi = part.partition("-")
        if not (lo.isdigit() and (hi.isdigit() if dash else not hi)) or int(hi or lo) < int(lo):
            raise argparse.ArgumentTypeError(f"expected labels such as 0-9 or 0,3,5, got {text!r}")
        labels.extend(str(i) for i in range(int(lo), int(hi or lo) + 1))
    return labels


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: nothing heavy is imported to build or parse it)."""
    parser = CommandParser(prog=PROG, description=__doc__.split("\n")[0])
    parser.add_argument("--domains", nargs="+", choices=DOMAINS, default=list(DOMAINS))
    parser.add_argument(
        "--contexts",
        type=parse_labels,
        default=parse_labels("0-9"),
        metavar="LABELS",
        help="context labels, e.g. 0-9 or 0,3,5 (default 0-9)",
    )
    parser.add_argument(
        "--out-dir",
        type=output_directory,
        default=None,
        help="where the experts go (default: the committed experts' folder, envs/experts)",
    )
    parser.add_argument(
        "--work-dir", type=output_directory, default=REPO_ROOT / "runs" / "expert-training"
    )
    parser.add_argument(
        "--max-attempts",
        type=integer(minimum=1, maximum=3),
        default=2,
        help="attempts per expert, one training seed each (of the 3 listed; default 2)",
    )
    parser.add_argument(
        "--total-timesteps",
        type=integer(minimum=1),
        default=None,
        help="override (smoke runs only)",
    )
    parser.add_argument(
        "--checkpoint-every",
        type=integer(minimum=1),
        default=None,
        help="override (smoke runs only)",
    )
    return parser


def parse_arguments(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The checked arguments; a malformed invocation exits with status 2 and one line.

    Only the context labels' check imports the envs (no torch), after parsing.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    refuse_repeats(parser, "--domains", args.domains)
    refuse_repeats(parser, "--contexts", args.contexts)
    from envs.domains import find_unlisted_labels

    for domain_name, label in find_unlisted_labels(args.domains, args.contexts)[:1]:
        parser.error(f"argument --contexts: {domain_name} has no context {label!r}")
    return args


if __name__ == "__main__":
    # --help and malformed arguments are answered before the imports below (torch and
    # stable-baselines3 take seconds): `python -X importtime scripts/train_experts.py --help`.
    exit_quietly_on_interrupt(PROG)
    parse_arguments()

# ruff: noqa: E402  (the imports below come after the early parse above, on purpose)
import gymnasium as gym
import mujoco
import numpy as np
import sb3_contrib
import stable_baselines3
import torch
from safetensors.numpy import load_file
from sb3_contrib import ARS
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from torch import nn

from envs.atomic import atomic_write, atomic_write_text
from envs.contexts import Context
from envs.domains import get_domain
from envs.experts import (
    ExpertLayerConfig,
    MlpExpert,
    MlpExpertConfig,
    expert_directory,
    load_expert,
    save_expert,
)
from envs.experts.check_data import CHECK_SEED, CHECK_STEPS, check_data_path, record_check_data

EVAL_SEEDS = tuple(range(10_000, 10_010))  # own-context score: 10 deterministic episodes
EXPORT_TOLERANCE = 1e-5
PROGRESS_SEEDS = (20_000, 20_001, 20_002)  # progress evaluation (never the scoring seeds)
MIN_ATTEMPT_CPU_SECONDS = 120.0  # no further attempt on less of the budget than this


@dataclass(frozen=True, kw_only=True)
class ExpertTrainingConfig:
    """How the experts of one domain are trained."""

    algorithm: str
    """``"PPO"`` (stable-baselines3) or ``"ARS"`` (sb3-contrib)."""
    hyperparameters: dict[str, Any]
    """Keyword arguments of the algorithm's constructor (``policy_kwargs`` included)."""
    total_timesteps: int
    """Env steps per attempt (the CPU budget may stop it earlier)."""
    num_envs: int = 1
    """Parallel envs in the (single-process) ``DummyVecEnv``."""
    normalize_observations: bool = False
    """Wrap the envs in ``VecNormalize(norm_obs=True, norm_reward=False)``."""
    checkpoint_every: int = 50_000
    """Env steps between checkpoints (and progress lines)."""
    max_cpu_seconds: float = 1800.0
    """CPU budget of one expert (process time, including evaluation), shared by its attempts: a
    second seed gets what the first left."""
    quality_bar: float = 0.0
    """Minimum own-context mean return of 10 deterministic episodes."""
    target_return: float | None = None
    """Stop an attempt early once a progress evaluation (3 deterministic episodes after each
    checkpoint, seeds distinct from the scoring seeds) has reached this mean return."""
    min_timesteps: int = 0
    """No early stop before this many env steps."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Training seed of attempt 1, 2, ... (``--max-attempts`` caps how many are used)."""
    physics: str = "faithful"
    """Physics mode of the training envs."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Anything else worth recording (free-form, for the JSON)."""

    def __post_init__(self) -> None:
        if self.algorithm not in ("PPO", "ARS"):
            raise ValueError(f"algorithm must be PPO or ARS, got {self.algorithm!r}")
        for name in ("total_timesteps", "num_envs", "checkpoint_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if self.max_cpu_seconds <= 0:
            raise ValueError("max_cpu_seconds must be positive")
        if not self.seeds:
            raise ValueError("seeds must not be empty")


def default_training_config(domain: str) -> ExpertTrainingConfig:
    """The configurations used for the committed experts (see reports/experts/README.md)."""
    if domain == "HalfCheetah":
        # rl-baselines3-zoo's tuned PPO for HalfCheetah (hyperparams/ppo.yml), with observation
        # normalisation only.
        return ExpertTrainingConfig(
            algorithm="PPO",
            hyperparameters={
                "batch_size": 64,
                "n_steps": 512,
                "gamma": 0.98,
                "learning_rate": 2.0633e-05,
                "ent_coef": 0.000401762,
                "clip_range": 0.1,
                "n_epochs": 20,
                "gae_lambda": 0.92,
                "max_grad_norm": 0.8,
                "vf_coef": 0.58096,
                "policy_kwargs": {
                    "log_std_init": -2.0,
                    "ortho_init": False,
                    "activation_fn": "relu",
                    "net_arch": {"pi": [256, 256], "vf": [256, 256]},
                },
            },
            total_timesteps=614_400,
            normalize_observations=True,
            checkpoint_every=51_200,
            quality_bar=3000.0,
            # PPO's 20 epochs of 64-sample minibatches per 512 steps make it slow per env step, so
            # a run that does not reach the target ends on the 30 CPU-minute budget before
            # total_timesteps (each expert's JSON records its steps and CPU seconds under
            # "training"); stopping once the progress evaluation passes 3,750 leaves a margin
            # above the bar for the scoring seeds.
            target_return=3750.0,
            min_timesteps=102_400,
        )
    if domain == "Swimmer":
        # sb3-contrib ARS with a linear policy, rl-baselines3-zoo's Swimmer hyperparameters
        # (hyperparams/ars.yml). ARS steps are cheap: total_timesteps is about what the CPU budget
        # holds (each expert's JSON records its steps and CPU seconds under "training").
        return ExpertTrainingConfig(
            algorithm="ARS",
            hyperparameters={
                "n_delta": 1,
                "n_top": 1,
                "delta_std": 0.01,
                "learning_rate": 0.02,
                "alive_bonus_offset": 0,
            },
            total_timesteps=4_000_000,
            # One env: ARS scores each candidate on one episode, and SB3's evaluate_policy steps
            # every env of the VecEnv until each has its quota, so a second env (the zoo runs 2)
            # would be stepped for nothing in a single process.
            num_envs=1,
            checkpoint_every=100_000,
            quality_bar=250.0,
            # ARS with one direction per update swings widely between updates, so the best
            # snapshot is kept and the run stops once one reaches 330; the 10 scoring episodes use
            # other seeds.
            target_return=330.0,
            min_timesteps=0,
        )
    raise ValueError(f"no training configuration for domain {domain!r}")


# ---------------------------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------------------------

_ACTIVATION_MODULES = {"relu": nn.ReLU, "tanh": nn.Tanh}


def _policy_kwargs(config: ExpertTrainingConfig) -> dict[str, Any]:
    kwargs = dict(config.hyperparameters.get("policy_kwargs", {}))
    if "activation_fn" in kwargs:
        kwargs["activation_fn"] = _ACTIVATION_MODULES[kwargs["activation_fn"]]
    return kwargs


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def claim_job(lock_path: Path) -> Iterator[bool]:
    """Create ``lock_path`` exclusively (holding our PID); yields whether the claim succeeded.

    A lock left by a dead process is taken over.
    """
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(2):
        try:
            fd = os.open(lock_path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                owner = int(lock_path.read_text().strip() or "0")
            except (OSError, ValueError):
                owner = 0
            if owner and _pid_alive(owner):
                yield False
                return
            lock_path.unlink(missing_ok=True)  # stale
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        try:
            yield True
        finally:
            lock_path.unlink(missing_ok=True)
        return
    yield False


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')} pid {os.getpid()}] {message}", flush=True)


# ---------------------------------------------------------------------------------------------
# Building, checkpointing, exporting
# ---------------------------------------------------------------------------------------------


def make_vec_env(
    domain_name: str, context: Context, config: ExpertTrainingConfig
) -> DummyVecEnv | VecNormalize:
    domain = get_domain(domain_name, physics=config.physics)

    def make_one() -> gym.Env:
        return Monitor(domain.make_env(context))

    venv = DummyVecEnv([make_one for _ in range(config.num_envs)])
    if config.normalize_observations:
        venv = VecNormalize(
            venv, norm_obs=True, norm_reward=False, gamma=config.hyperparameters.get("gamma", 0.99)
        )
    return venv


def make_model(config: ExpertTrainingConfig, venv: Any, seed: int) -> PPO | ARS:
    hyper = {k: v for k, v in config.hyperparameters.items() if k != "policy_kwargs"}
    cls = PPO if config.algorithm == "PPO" else ARS
    policy = "MlpPolicy" if config.algorithm == "PPO" else "LinearPolicy"
    return cls(
        policy,
        venv,
        seed=seed,
        device="cpu",
        verbose=0,
        policy_kwargs=_policy_kwargs(config),
        **hyper,
    )


def save_checkpoint(
    path: Path,
    model: PPO | ARS,
    venv: Any,
    cpu_seconds: float,
    num_resumes: int,
    stop_reason: str | None,
    best_progress: float,
) -> None:
    state: dict[str, Any] = {
        "stop_reason": stop_reason,
        "best_progress": float(best_progress),
        "policy": model.policy.state_dict(),
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(getattr(model, "_n_updates", 0)),
        "cpu_seconds": float(cpu_seconds),
        "num_resumes": int(num_resumes),
    }
    if isinstance(model, PPO):
        state["optimizer"] = model.policy.optimizer.state_dict()
    if isinstance(venv, VecNormalize):
        state["obs_mean"] = torch.as_tensor(venv.obs_rms.mean)
        state["obs_var"] = torch.as_tensor(venv.obs_rms.var)
        state["obs_count"] = float(venv.obs_rms.count)
    atomic_write(path, lambda tmp: torch.save(state, tmp))


def load_checkpoint(path: Path, model: PPO | ARS, venv: Any) -> dict[str, Any]:
    # weights_only=True: tensors, numbers and dicts only (no unpickling of arbitrary objects).
    state = torch.load(path, weights_only=True)
    model.policy.load_state_dict(state["policy"])
    if isinstance(model, PPO):
        model.policy.optimizer.load_state_dict(state["optimizer"])
    else:
        model.weights = torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach()
    model.num_timesteps = state["num_timesteps"]
    model._n_updates = state["n_updates"]
    if isinstance(venv, VecNormalize):
        venv.obs_rms.mean = state["obs_mean"].numpy().astype(np.float64)
        venv.obs_rms.var = state["obs_var"].numpy().astype(np.float64)
        venv.obs_rms.count = state["obs_count"]
    return state


def _linear_stack(module: nn.Module) -> list[tuple[nn.Linear, str]]:
    """``Linear`` layers of a Sequential with the activation after each."""
    layers: list[tuple[nn.Linear, str]] = []
    names = {nn.ReLU: "relu", nn.Tanh: "tanh"}
    for child in module.children() if isinstance(module, nn.Sequential) else [module]:
        if isinstance(child, nn.Linear):
            layers.append((child, "identity"))
        elif type(child) in names and layers:
            layers[-1] = (layers[-1][0], names[type(child)])
        elif isinstance(child, nn.Identity | nn.Flatten):
            continue
        else:
            raise ValueError(f"cannot export layer {child!r}")
    return layers


def export_policy(
    model: PPO | ARS,
    venv: Any,
    *,
    domain_name: str,
    context: Context,
    config: ExpertTrainingConfig,
    training: dict[str, Any],
) -> tuple[MlpExpertConfig, dict[str, np.ndarray]]:
    """Runtime config and tensors of an SB3 PPO (MlpPolicy) or ARS (Linear/Mlp) policy."""
    policy = model.policy
    if isinstance(model, PPO):
        stack = _linear_stack(policy.mlp_extractor.policy_net) + _linear_stack(policy.action_net)
        log_std = policy.log_std.detach().cpu().numpy().astype(np.float32)
    else:
        stack = _linear_stack(policy.action_net)
        log_std = None
    tensors: dict[str, np.ndarray] = {}
    layers = []
    for i, (linear, activation) in enumerate(stack):
        tensors[f"layers.{i}.weight"] = linear.weight.detach().cpu().numpy().astype(np.float32)
        bias_name = None
        if linear.bias is not None:
            bias_name = f"layers.{i}.bias"
            tensors[bias_name] = linear.bias.detach().cpu().numpy().astype(np.float32)
        layers.append(ExpertLayerConfig(f"layers.{i}.weight", bias_name, activation))
    obs_mean = obs_var = None
    epsilon, clip = 1e-8, 10.0
    if isinstance(venv, VecNormalize):
        tensors["obs.mean"] = np.asarray(venv.obs_rms.mean, dtype=np.float64)
        tensors["obs.var"] = np.asarray(venv.obs_rms.var, dtype=np.float64)
        obs_mean, obs_var = "obs.mean", "obs.var"
        epsilon, clip = float(venv.epsilon), float(venv.clip_obs)
    if log_std is not None:
        tensors["log_std"] = log_std
    space = venv.action_space
    expert_config = MlpExpertConfig(
        domain=domain_name,
        context_id=context.id,
        context_label=context.label,
        context_params=context.as_dict(),
        physics=config.physics,
        observation_dim=int(venv.observation_space.shape[0]),
        action_dim=int(space.shape[0]),
        layers=tuple(layers),
        observation_mean=obs_mean,
        observation_var=obs_var,
        observation_epsilon=epsilon,
        observation_clip=clip,
        action_low=tuple(float(v) for v in space.low),
        action_high=tuple(float(v) for v in space.high),
        log_std=None if log_std is None else "log_std",
        algorithm=config.algorithm,
        training=training,
    )
    return expert_config, tensors


def check_export(model: PPO | ARS, venv: Any, expert: MlpExpert, observations: np.ndarray) -> float:
    """Max abs difference between SB3's deterministic predict and the exported expert."""
    sb3_in = venv.normalize_obs(observations) if isinstance(venv, VecNormalize) else observations
    sb3_actions, _ = model.predict(sb3_in, deterministic=True)
    ours = expert(observations, step=0)
    return float(np.max(np.abs(ours - sb3_actions.astype(np.float64))))


def rollout_returns(
    domain_name: str,
    context: Context,
    expert: MlpExpert,
    seeds: Sequence[int],
    num_steps: int,
    physics: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Returns of deterministic episodes (one per seed) and the visited observations."""
    domain = get_domain(domain_name, physics=physics)
    batched = domain.make_batched_env([context] * len(seeds), horizon=num_steps)
    obs = batched.reset(list(seeds))
    total = np.zeros(len(seeds))
    visited = [obs]
    for t in range(num_steps):
        obs, rewards, _, _ = batched.step(expert(obs, step=t))
        total += rewards
        if t % 50 == 0:
            visited.append(obs)
    return total, np.concatenate(visited)


# ---------------------------------------------------------------------------------------------
# One job
# ---------------------------------------------------------------------------------------------


def train_attempt(
    domain_name: str,
    context: Context,
    config: ExpertTrainingConfig,
    seed: int,
    work_dir: Path,
    cpu_budget: float | None = None,
) -> tuple[MlpExpertConfig, dict[str, np.ndarray], float]:
    """Train (or resume) one attempt; returns the exported config, tensors and own score.

    ``cpu_budget``: CPU seconds this attempt may use (default ``config.max_cpu_seconds``; later
    attempts of a job get what the earlier ones left).

    After every chunk the policy is exported, checked against SB3's ``predict`` and evaluated on
    the progress seeds; the best snapshot so far is kept (``best.json``) and is the one exported
    and scored at the end (early stopping on held-out seeds: ARS and PPO returns fluctuate
    between updates).
    """
    torch.set_num_threads(1)  # one process per core
    cpu_budget = config.max_cpu_seconds if cpu_budget is None else cpu_budget
    checkpoint = work_dir / "checkpoint.pt"
    best_path = work_dir / "best.json"
    venv = make_vec_env(domain_name, context, config)
    model = make_model(config, venv, seed)
    cpu_before, num_resumes, stop_reason = 0.0, 0, None
    best_progress = -np.inf
    if checkpoint.is_file():
        state = load_checkpoint(checkpoint, model, venv)
        cpu_before, num_resumes = state["cpu_seconds"], state["num_resumes"] + 1
        stop_reason, best_progress = state["stop_reason"], state["best_progress"]
        log(f"{domain_name} {context.label} seed {seed}: resumed at {model.num_timesteps} steps")
    cpu_start = time.process_time()

    def cpu_used() -> float:
        return cpu_before + time.process_time() - cpu_start

    last_chunk_cpu = 0.0

    def reached_target() -> bool:
        return (
            config.target_return is not None
            and model.num_timesteps >= config.min_timesteps
            and best_progress >= config.target_return
        )

    while stop_reason is None:
        if reached_target():  # e.g. resumed with a target that an earlier snapshot reached
            stop_reason = "target_return"
            break
        if model.num_timesteps >= config.total_timesteps:
            stop_reason = "total_timesteps"
            break
        # Stop before a chunk that would overrun the budget (its cost: the previous chunk's).
        if cpu_used() + last_chunk_cpu >= cpu_budget:
            stop_reason = "max_cpu_seconds"
            break
        chunk_start = cpu_used()
        chunk = min(config.checkpoint_every, config.total_timesteps - model.num_timesteps)
        model.learn(chunk, reset_num_timesteps=False)
        recent = [info["r"] for info in model.ep_info_buffer] if model.ep_info_buffer else [np.nan]
        snapshot_config, snapshot_tensors = export_policy(
            model, venv, domain_name=domain_name, context=context, config=config, training={}
        )
        snapshot = MlpExpert(snapshot_config, snapshot_tensors)
        progress, visited = rollout_returns(
            domain_name, context, snapshot, PROGRESS_SEEDS, 1000, config.physics
        )
        max_diff = check_export(model, venv, snapshot, visited)
        if not max_diff <= EXPORT_TOLERANCE:
            raise RuntimeError(f"exported expert differs from SB3 by {max_diff:g}")
        progress_return = float(np.mean(progress))
        if progress_return > best_progress:
            best_progress = progress_return
            snapshot_config = dataclasses.replace(
                snapshot_config,
                training={
                    "selected_timesteps": int(model.num_timesteps),
                    "progress_return": progress_return,
                    "export_max_abs_diff": max_diff,
                },
            )
            save_expert(snapshot_config, snapshot_tensors, best_path)
        if reached_target():
            stop_reason = "target_return"
        last_chunk_cpu = cpu_used() - chunk_start
        save_checkpoint(
            checkpoint, model, venv, cpu_used(), num_resumes, stop_reason, best_progress
        )
        log(
            f"{domain_name} {context.label} seed {seed}: {model.num_timesteps} steps, "
            f"train return {np.mean(recent):.1f}, deterministic return {progress_return:.1f} "
            f"(best {best_progress:.1f}), cpu {cpu_used():.0f}s"
        )

    best = load_expert(best_path)
    expert_config, tensors = best.config, load_file(best_path.with_suffix(".safetensors"))
    returns, _ = rollout_returns(domain_name, context, best, EVAL_SEEDS, 1000, config.physics)
    check_return, _ = rollout_returns(
        domain_name, context, best, [CHECK_SEED], CHECK_STEPS, config.physics
    )
    training = {
        "library": {
            "stable_baselines3": stable_baselines3.__version__,
            "sb3_contrib": sb3_contrib.__version__,
            "torch": torch.__version__,
            "gymnasium": gym.__version__,
            "mujoco": mujoco.__version__,
            "python": platform.python_version(),
        },
        "config": dataclasses.asdict(config),
        "seed": seed,
        "num_timesteps": int(model.num_timesteps),
        **expert_config.training,  # selected_timesteps, progress_return, export_max_abs_diff
        "progress_seeds": list(PROGRESS_SEEDS),
        "stop_reason": stop_reason,
        "num_resumes": num_resumes,
        "cpu_seconds": round(cpu_used(), 1),
        "cpu_budget_seconds": round(cpu_budget, 1),
    }
    evaluation = {
        "own_context": {
            "seeds": list(EVAL_SEEDS),
            "num_steps": 1000,
            "returns": [float(r) for r in returns],
            "mean_return": float(np.mean(returns)),
            "std_return": float(np.std(returns)),
        },
        "quality_bar": config.quality_bar,
        "passed": bool(np.mean(returns) >= config.quality_bar),
        "check_episode": {
            "seed": CHECK_SEED,
            "num_steps": CHECK_STEPS,
            "return": float(check_return[0]),
        },
    }
    expert_config = dataclasses.replace(expert_config, training=training, evaluation=evaluation)
    venv.close()
    return expert_config, tensors, float(np.mean(returns))


def run_job(
    domain_name: str, label: str, config: ExpertTrainingConfig, args: argparse.Namespace
) -> str:
    out_path = Path(args.out_dir) / domain_name / f"context-{label}.json"
    if out_path.is_file():
        if not check_data_path(out_path).is_file():  # stopped between the two writes
            record_check_data(out_path)
        return "done already"
    job_dir = Path(args.work_dir) / domain_name / f"context-{label}"
    with claim_job(job_dir / "lock") as claimed:
        if not claimed:
            return "claimed by another worker"
        if out_path.is_file():
            return "done already"
        context = get_domain(domain_name).family.get_context(label)
        best: tuple[float, MlpExpertConfig, dict[str, np.ndarray]] | None = None
        attempts = []
        spent = 0.0
        for attempt, seed in enumerate(config.seeds[: args.max_attempts]):
            budget_left = config.max_cpu_seconds - spent
            attempt_dir = job_dir / f"seed-{seed}"
            result_path = attempt_dir / "result.json"
            if result_path.is_file():  # finished attempt of an interrupted job: reload it
                expert_config = load_expert(attempt_dir / "expert.json").config
                tensors = load_file(attempt_dir / "expert.safetensors")
                score = json.loads(result_path.read_text())["mean_return"]
            elif attempt > 0 and budget_left < MIN_ATTEMPT_CPU_SECONDS:
                log(
                    f"{domain_name} {label}: {budget_left:.0f} CPU-s of the budget left, no "
                    f"attempt with seed {seed}"
                )
                break
            else:
                expert_config, tensors, score = train_attempt(
                    domain_name, context, config, seed, attempt_dir, cpu_budget=budget_left
                )
                save_expert(expert_config, tensors, attempt_dir / "expert.json")
                atomic_write_text(result_path, json.dumps({"mean_return": score}) + "\n")
            log(
                f"{domain_name} {label} attempt {attempt + 1} (seed {seed}): own-context mean "
                f"return {score:.1f} (bar {config.quality_bar:g}), "
                f"cpu {expert_config.training['cpu_seconds']:.0f}s"
            )
            spent += expert_config.training["cpu_seconds"]
            attempts.append(
                {
                    "seed": seed,
                    "mean_return": score,
                    "cpu_seconds": expert_config.training["cpu_seconds"],
                    "num_timesteps": expert_config.training["num_timesteps"],
                }
            )
            if best is None or score > best[0]:
                best = (score, expert_config, tensors)
            if score >= config.quality_bar:
                break
        assert best is not None
        score, expert_config, tensors = best
        expert_config = dataclasses.replace(
            expert_config,
            training={**expert_config.training, "attempts": attempts},
        )
        save_expert(expert_config, tensors, out_path)
        # The tests check the network open loop on these recorded observations and actions.
        record_check_data(out_path)
        return f"exported (mean return {score:.1f}, passed {score >= config.quality_bar})"


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_arguments(argv)
    return run_command(PROG, lambda: train(args))


def train(args: argparse.Namespace) -> int:
    """Run every job (arguments checked)."""
    if args.out_dir is None:
        args.out_dir = expert_directory()
    for domain_name in args.domains:
        for label in args.contexts:
            config = default_training_config(domain_name)
            if args.total_timesteps is not None:
                config = dataclasses.replace(config, total_timesteps=args.total_timesteps)
            if args.checkpoint_every is not None:
                config = dataclasses.replace(config, checkpoint_every=args.checkpoint_every)
            status = run_job(domain_name, label, config, args)
            log(f"{domain_name} context {label}: {status}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
