"""Batched rollouts with the BBB policy in the loop, against the same envs stepping random actions.

Issue 6, "batched rollouts": how many episodes per second :func:`envs.rollouts.rollout` runs with
a BBB policy acting (its frozen controller with ``S = 100`` posterior draws, adapted by
:func:`lfd.active.make_policy_fn`, the path every learner and evaluation takes), and how much
time the policy adds on top of the physics. Two cases:

* sliding block: 100 parallel episodes (masses 5, 25, 50, 65, 90, 20 episodes each; the domain's
  20-step horizon), window 2: 6 inputs, 1 action;
* HalfCheetah: 10 parallel episodes of 1,000 steps in context 0, window 2 with the time feature
  (the original's inputs): 43 inputs, 6 actions.

The BBB (hidden 90-30-10) is fitted briefly on real expert demonstrations of the case (the
original's 36-start grid at mass 65 for the sliding block; two episodes of the committed
context-0 expert for HalfCheetah), so it acts like a policy and not like noise; the fit is not
timed here (``benchmarks/bench_training.py`` is). For every repeat the same seeded rollout runs
once with random actions (uniform in the action box: the physics and the rollout's own
bookkeeping) and once with the BBB, in alternating order, and the policy's calls are also timed
inside the loop. Reported, as medians over the repeats:

* episodes per second with each policy;
* ``policy_over_physics``: (BBB rollout time - random-action rollout time) / random-action
  rollout time, i.e. the policy's added time relative to the physics, per repeat, then the
  median. Issue target for HalfCheetah: at most 1;
* the same ratio from the in-loop timing (policy calls / everything else in the BBB rollout);
* per-call milliseconds of the policy callable, of the controller alone, and of a bare chain of
  batched matmuls on the same weights (``benchmarks.bench_predictive.bare_chain``), timed side
  by side in rotating rounds (:func:`benchmarks.timing.time_rotating`), so that the adapter's
  and the controller's overheads can be read off;
* with ``profile``: the top functions by own time (cProfile) of one HalfCheetah BBB rollout;
* with ``--baseline-rev REV``: the controller and the policy adapter as of git revision ``REV``
  (their files loaded beside today's, the weights identical), run in the same interleaved loop,
  for a before/after comparison of changes to the control path.

``torch.set_num_threads(1)``. The machine is shared: only ratios measured side by side mean much.

Run::

    nice -n 5 .venv/bin/python -m benchmarks.bench_rollouts             # about a minute
    nice -n 5 .venv/bin/python -m benchmarks.bench_rollouts --quick     # about 20 s
    nice -n 5 .venv/bin/python -m benchmarks.bench_rollouts --baseline-rev HEAD~1

It prints a table and writes JSON (``benchmarks/results/rollouts.json`` by default).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from benchmarks.machine import git_revision
from checks.cli import CommandParser, exit_quietly_on_interrupt, output_file, run_command

PROG = "python -m benchmarks.bench_rollouts"


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: nothing heavy is imported to build or parse it)."""
    parser = CommandParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (about 20 s)")
    parser.add_argument(
        "--baseline-rev",
        type=git_revision,
        default=None,
        help="also time this git revision's path",
    )
    parser.add_argument("--no-profile", action="store_true", help="skip the cProfile pass")
    parser.add_argument(
        "--output",
        type=output_file(".json"),
        default=Path("benchmarks/results/rollouts.json"),
        help="JSON file",
    )
    return parser


if __name__ == "__main__":
    # --help and malformed arguments are answered before the imports below (torch alone takes
    # seconds): `python -X importtime -m benchmarks.bench_rollouts --help`.
    exit_quietly_on_interrupt(PROG)
    build_parser().parse_args()

# ruff: noqa: E402  (the imports below come after the early parse above, on purpose)
import numpy as np
import torch

import envs  # noqa: F401  (registers the domains)
import inference  # noqa: F401  (registers the fit routines)
from benchmarks.bench_predictive import bare_chain
from benchmarks.machine import describe_machine, finish_machine
from benchmarks.timing import command_line, load_module_at, time_rotating, write_json
from envs.contexts import Context
from envs.demonstrations import collect_demonstrations
from envs.domains import Domain, get_domain
from envs.rollouts import rollout
from envs.windows import WindowConfig, build_window_dataset
from inference.fit import fit
from inference.svi import SVIConfig
from lfd.active import make_policy_fn
from models.bbb import BBBConfig, BBBPolicy
from models.validation import preserved_modes, seeded

REPO_ROOT = Path(__file__).resolve().parents[1]
SLIDING_BLOCK_MASSES = (5.0, 25.0, 50.0, 65.0, 90.0)
#: Target seconds of one block of the per-call timings (:func:`benchmarks.timing.time_rotating`).
PER_CALL_BLOCK_SECONDS = 0.04


@dataclass(frozen=True, kw_only=True)
class RolloutBenchmarkConfig:
    """Sizes and repeats of the rollout benchmark (defaults: the issue's cases)."""

    sliding_block_episodes_per_mass: int = 20
    """Sliding-block episodes per mass (5 masses: 100 parallel episodes by default)."""
    sliding_block_horizon: int = 20
    """Sliding-block episode length (the domain's 20)."""
    half_cheetah_episodes: int = 10
    """Parallel HalfCheetah episodes (context 0)."""
    half_cheetah_horizon: int = 1000
    """HalfCheetah episode length (the domain's 1,000)."""
    num_samples: int = 100
    """Posterior draws frozen into the controller."""
    hidden_sizes: tuple[int, ...] = (90, 30, 10)
    """Hidden widths of the BBB."""
    fit_epochs: int = 20
    """SVI epochs of the brief fit (batch 256)."""
    half_cheetah_demo_episodes: int = 2
    """Expert episodes the HalfCheetah BBB is fitted on."""
    sliding_block_repeats: int = 15
    """Timed rollouts per variant for the sliding block."""
    half_cheetah_repeats: int = 15
    """Timed rollouts per variant for HalfCheetah. The policy's share is a difference of two
    wall times, so single repeats scatter widely on a shared machine and the ratio is a median
    over many (the JSON of ``python -m benchmarks.bench_rollouts`` keeps every repeat)."""
    min_run_time: float = 1.0
    """Seconds per callable of the per-call timings, split into rotating rounds of blocks of
    about 40 ms (:func:`benchmarks.timing.time_rotating`; at least 3 rounds)."""
    profile: bool = True
    """Profile one HalfCheetah BBB rollout with cProfile."""
    baseline_rev: str | None = None
    """Also time the controller and the adapter as of this git revision (``None``: don't)."""
    seed: int = 0
    """Seeds the demonstrations, the fit, the controller draws and the rollouts."""

    def __post_init__(self) -> None:
        for f in (
            "sliding_block_episodes_per_mass",
            "sliding_block_horizon",
            "half_cheetah_episodes",
            "half_cheetah_horizon",
            "num_samples",
            "fit_epochs",
            "half_cheetah_demo_episodes",
            "sliding_block_repeats",
            "half_cheetah_repeats",
        ):
            value = getattr(self, f)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"RolloutBenchmarkConfig: {f} must be an int >= 1, got {value!r}")
        if not (isinstance(self.min_run_time, int | float) and self.min_run_time > 0):
            raise ValueError(
                f"RolloutBenchmarkConfig: min_run_time must be > 0, got {self.min_run_time!r}"
            )
        if not (isinstance(self.hidden_sizes, tuple) and self.hidden_sizes):
            raise ValueError("RolloutBenchmarkConfig: hidden_sizes must be a non-empty tuple")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"RolloutBenchmarkConfig: seed must be an int >= 0, got {self.seed!r}")

    @classmethod
    def quick(cls, **overrides: Any) -> RolloutBenchmarkConfig:
        """Fewer repeats and shorter per-call timings (about 20 s)."""
        values: dict[str, Any] = {
            "sliding_block_repeats": 5,
            "half_cheetah_repeats": 2,
            "min_run_time": 0.3,
            "profile": False,
        }
        return cls(**{**values, **overrides})

    @classmethod
    def smoke(cls, **overrides: Any) -> RolloutBenchmarkConfig:
        """Tiny sizes for the runner's test (structure, not speed)."""
        values: dict[str, Any] = {
            "sliding_block_episodes_per_mass": 2,
            "sliding_block_horizon": 5,
            "half_cheetah_episodes": 2,
            "half_cheetah_horizon": 5,
            "num_samples": 4,
            "hidden_sizes": (8,),
            "fit_epochs": 1,
            "half_cheetah_demo_episodes": 1,
            "sliding_block_repeats": 1,
            "half_cheetah_repeats": 1,
            "min_run_time": 0.01,
            "profile": False,
        }
        return cls(**{**values, **overrides})


@dataclass(frozen=True)
class RolloutCase:
    """One domain's rollout: contexts (rows are context-major), episodes per context, window."""

    name: str
    domain: Domain
    contexts: list[Context]
    episodes_per_context: int
    horizon: int
    window: WindowConfig
    demo_context: Context
    """The context whose expert demonstrates (the BBB is fitted on those windows)."""
    demo_episodes: int | None
    """Demonstration episodes (``None``: one per named initial state)."""
    demo_initial_states: str | None
    """Named start states of the demonstrations (``None``: seeded random starts)."""
    target_policy_over_physics: float | None = None
    """The issue's target for the policy/physics ratio, if it states one."""

    @property
    def num_episodes(self) -> int:
        return len(self.contexts) * self.episodes_per_context


def make_cases(config: RolloutBenchmarkConfig) -> list[RolloutCase]:
    """The issue's two cases at the sizes of ``config``."""
    block = get_domain("SlidingBlock")
    cheetah = get_domain("HalfCheetah")
    cheetah_context = cheetah.family.get_context("0")
    return [
        RolloutCase(
            name="sliding_block",
            domain=block,
            contexts=[block.family.make_context(mass=m) for m in SLIDING_BLOCK_MASSES],
            episodes_per_context=config.sliding_block_episodes_per_mass,
            horizon=config.sliding_block_horizon,
            window=WindowConfig(size=2),
            demo_context=block.family.make_context(mass=65.0),
            demo_episodes=None,
            demo_initial_states="thakur2019-grid",
        ),
        RolloutCase(
            name="half_cheetah",
            domain=cheetah,
            contexts=[cheetah_context],
            episodes_per_context=config.half_cheetah_episodes,
            horizon=config.half_cheetah_horizon,
            window=WindowConfig(size=2, time_feature=True),
            demo_context=cheetah_context,
            demo_episodes=config.half_cheetah_demo_episodes,
            demo_initial_states=None,
            target_policy_over_physics=1.0,
        ),
    ]


class TimedPolicy:
    """A window policy that adds the wall time of its calls to ``seconds``."""

    def __init__(self, policy: Callable[[np.ndarray], Any]) -> None:
        self.policy = policy
        self.seconds = 0.0

    def __call__(self, windows: np.ndarray) -> Any:
        start = time.perf_counter()
        out = self.policy(windows)
        self.seconds += time.perf_counter() - start
        return out


def make_random_policy(
    low: np.ndarray, high: np.ndarray, seed: int
) -> Callable[[np.ndarray], np.ndarray]:
    """Uniform random actions in the box (what ``lfd.active.evaluate_random_actions`` does, minus
    the env it builds to read the box, which would add to the timed region)."""
    rng = np.random.default_rng(seed)

    def act(windows: np.ndarray) -> np.ndarray:
        return rng.uniform(low, high, size=(windows.shape[0], low.shape[0]))

    return act


def make_replay_policy(actions: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Replays recorded actions `B x T x A` open loop, one step per call.

    The envs are deterministic given the reset seeds, so replaying a policy's actions reproduces
    its trajectory (checked by the benchmark): the same physics, without the policy's cost.
    """
    steps = iter(range(actions.shape[1]))

    def act(windows: np.ndarray) -> np.ndarray:
        return actions[:, next(steps)]

    return act


@dataclass(frozen=True)
class BaselineControlPath:
    """The controller class and the policy adapter of a git revision."""

    revision: str
    controller_class: type
    make_policy_fn: Callable[..., Callable[[np.ndarray], Any]]

    @classmethod
    def load(cls, revision: str) -> BaselineControlPath:
        try:
            fast_path = load_module_at(revision, "models/mlp_controller.py")
        except subprocess.CalledProcessError:  # a revision whose controller is in models/bnn.py
            fast_path = load_module_at(revision, "models/bnn.py")
        try:
            adapter = load_module_at(revision, "lfd/evaluation.py")
        except subprocess.CalledProcessError:  # a revision whose adapter is in lfd/active.py
            adapter = load_module_at(revision, "lfd/active.py")
        return cls(revision, fast_path.StackedMLPController, adapter.make_policy_fn)

    def controller(self, policy: BBBPolicy, *, num_samples: int, seed: int) -> Any:
        """The revision's controller on exactly the weights ``policy.controller`` draws."""
        with preserved_modes(policy), torch.no_grad(), seeded(seed):
            weights = policy.draw_weights(num_samples)
        return self.controller_class(
            weights,
            activation=policy.model.activation,
            input_normalizer=policy.input_normalizer,
            output_normalizer=policy.output_normalizer,
            noise_var=policy.noise_variance(),
        )


def fit_bbb_on_demonstrations(
    case: RolloutCase, config: RolloutBenchmarkConfig
) -> tuple[BBBPolicy, np.ndarray, dict[str, Any]]:
    """A BBB briefly fitted on the case's expert demonstrations; also returns their windows."""
    demos = collect_demonstrations(
        case.domain,
        case.demo_context,
        None,
        case.demo_episodes,
        config.seed,
        initial_states=case.demo_initial_states,
        horizon=case.horizon if case.demo_initial_states is None else None,
    )
    data = build_window_dataset(demos, case.window)
    policy = BBBPolicy(
        input_dim=data.inputs.shape[1],
        action_dim=data.targets.shape[1],
        config=BBBConfig(hidden_sizes=config.hidden_sizes),
    )
    start = time.perf_counter()
    fit(
        policy,
        data.inputs,
        data.targets,
        config=SVIConfig(num_epochs=config.fit_epochs, batch_size=256),
        seed=config.seed,
        progress=False,
    )
    info = {
        "num_windows": int(data.inputs.shape[0]),
        "epochs": config.fit_epochs,
        "fit_s": time.perf_counter() - start,
        "dtype": str(policy.dtype).removeprefix("torch."),
    }
    return policy, data.inputs, info


def profile_rollout(run: Callable[[], Any], top: int = 15) -> list[dict[str, Any]]:
    """Top functions by own time (cProfile) of one call of ``run``."""
    profiler = cProfile.Profile()
    profiler.enable()
    run()
    profiler.disable()
    stats = pstats.Stats(profiler)
    total = sum(row[2] for row in stats.stats.values())  # type: ignore[attr-defined]
    rows = []
    entries = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)  # type: ignore[attr-defined]
    for (filename, line, name), (_, ncalls, tottime, cumtime, _) in entries[:top]:
        short = filename
        for prefix in (str(REPO_ROOT) + os.sep, "site-packages" + os.sep):
            if prefix in short:
                short = short.split(prefix, 1)[1]
        rows.append(
            {
                "function": f"{short}:{line}({name})",
                "ncalls": int(ncalls),
                "tottime_s": float(tottime),
                "cumtime_s": float(cumtime),
                "share_of_total": float(tottime / total) if total > 0 else 0.0,
            }
        )
    return rows


def bench_case(
    case: RolloutCase,
    config: RolloutBenchmarkConfig,
    repeats: int,
    baseline: BaselineControlPath | None,
    log: Callable[[str], None],
) -> dict[str, Any]:
    """Interleaved timed rollouts of one case with random actions, the BBB (and the baseline)."""
    policy, windows_data, fit_info = fit_bbb_on_demonstrations(case, config)
    controller = policy.controller(num_samples=config.num_samples, seed=config.seed)
    bbb = make_policy_fn(controller, "epistemic")
    env = case.domain.make_env(case.contexts[0])
    low, high = env.action_space.low, env.action_space.high
    env.close()

    policies: dict[str, Callable[[], Callable[[np.ndarray], Any]]] = {
        "random_actions": lambda: make_random_policy(low, high, config.seed),
        "bbb_actions_replayed": lambda: make_replay_policy(recorded_actions),
        "bbb": lambda: bbb,
    }
    if baseline is not None:
        base_controller = baseline.controller(
            policy, num_samples=config.num_samples, seed=config.seed
        )
        base_fn = baseline.make_policy_fn(base_controller, "epistemic")
        policies["bbb_baseline"] = lambda: base_fn

    def run(name: str, horizon: int | None = None) -> tuple[float, float, Any]:
        timed = TimedPolicy(policies[name]())
        start = time.perf_counter()
        result = rollout(
            case.domain,
            case.contexts,
            timed,
            num_episodes=case.episodes_per_context,
            seed=config.seed + 1,
            window=case.window,
            horizon=case.horizon if horizon is None else horizon,
        )
        return time.perf_counter() - start, timed.seconds, result

    # The BBB's own actions, replayed open loop: the same physics trajectory without the policy.
    reference = run("bbb")[2]
    recorded_actions = reference.actions
    names = list(policies)
    for name in names:  # warm-up (first-call allocations, model compiles, caches)
        run(name, horizon=min(case.horizon, 50))
    replayed = run("bbb_actions_replayed")[2]
    walls: dict[str, list[float]] = {n: [] for n in names}
    in_loop: dict[str, list[float]] = {n: [] for n in names}
    rewards: dict[str, float] = {}
    for repeat in range(repeats):
        # Rotate the order so that no variant always runs first after the other's cache effects.
        order = names[repeat % len(names) :] + names[: repeat % len(names)]
        for name in order:
            wall, policy_s, result = run(name)
            walls[name].append(wall)
            in_loop[name].append(policy_s)
            rewards[name] = float(result.total_rewards.mean())
        log(
            f"  {case.name} repeat {repeat + 1}/{repeats}: "
            + ", ".join(f"{n} {walls[n][-1]:.3f} s" for n in names)
        )

    def ratio_over(name: str, physics: str) -> list[float]:
        return [(w - r) / r for w, r in zip(walls[name], walls[physics], strict=True)]

    variants: dict[str, Any] = {}
    for name in names:
        wall = statistics.median(walls[name])
        variants[name] = {
            "wall_s_median": wall,
            "wall_s_all": walls[name],
            "in_loop_policy_s_median": statistics.median(in_loop[name]),
            "episodes_per_s": case.num_episodes / wall,
            "env_steps_per_s": case.num_episodes * case.horizon / wall,
            "mean_episode_reward": rewards[name],
        }
        if name.startswith("bbb") and name != "bbb_actions_replayed":
            for physics, suffix in (("random_actions", ""), ("bbb_actions_replayed", "_same")):
                ratios = ratio_over(name, physics)
                variants[name][f"policy_added_s{suffix}_median"] = statistics.median(
                    w - r for w, r in zip(walls[name], walls[physics], strict=True)
                )
                variants[name][f"policy_over_physics{suffix}_median"] = statistics.median(ratios)
                variants[name][f"policy_over_physics{suffix}_all"] = ratios
            variants[name]["policy_over_rest_in_loop_median"] = statistics.median(
                p / (w - p) for p, w in zip(in_loop[name], walls[name], strict=True)
            )

    # Per-call costs on real windows of the demonstrations, `B` rows as in the rollout.
    windows = np.ascontiguousarray(windows_data[: case.num_episodes], dtype=np.float64)
    if windows.shape[0] < case.num_episodes:
        windows = np.resize(windows, (case.num_episodes, windows.shape[1]))
    x64 = torch.from_numpy(windows)
    x = x64.to(controller.dtype)
    bare = bare_chain(policy, num_samples=config.num_samples, seed=config.seed)
    calls: dict[str, Callable[[], Any]] = {
        "policy_fn_ms": lambda: bbb(windows),
        "controller_ms": lambda: controller(x64),
        "bare_matmuls_ms": lambda: bare(x),
    }
    if baseline is not None:
        calls["baseline_policy_fn_ms"] = lambda: base_fn(windows)
    # Side by side in rotating rounds of ~40 ms blocks, about min_run_time seconds per callable.
    rounds = max(3, round(config.min_run_time / PER_CALL_BLOCK_SECONDS))
    call_times = time_rotating(
        calls, rounds=rounds, block_seconds=config.min_run_time / rounds, warmup=3
    )
    per_call = {name: 1e3 * seconds for name, seconds in call_times.medians().items()}
    per_call["physics_and_rollout_per_step_ms"] = (
        1e3 * variants["random_actions"]["wall_s_median"] / case.horizon
    )
    row: dict[str, Any] = {
        "case": case.name,
        "domain": case.domain.name,
        "contexts": [c.id for c in case.contexts],
        "num_episodes": case.num_episodes,
        "horizon": case.horizon,
        "window": asdict(case.window),
        "input_dim": policy.input_dim,
        "action_dim": policy.action_dim,
        "hidden_sizes": list(config.hidden_sizes),
        "num_samples": config.num_samples,
        "fit": fit_info,
        "repeats": repeats,
        "variants": variants,
        "policy_over_physics": variants["bbb"]["policy_over_physics_median"],
        "policy_over_physics_same_actions": variants["bbb"]["policy_over_physics_same_median"],
        "replay_reproduces_bbb_rewards": bool(
            np.array_equal(replayed.total_rewards, reference.total_rewards)
        ),
        "target_policy_over_physics": case.target_policy_over_physics,
        "per_call": per_call,
        "per_call_timing": call_times.to_json(),
    }
    if case.target_policy_over_physics is not None:
        row["meets_target"] = bool(row["policy_over_physics"] <= case.target_policy_over_physics)
    if baseline is not None:
        speedups = [
            (b - r) / (n - r)
            for b, n, r in zip(
                walls["bbb_baseline"], walls["bbb"], walls["bbb_actions_replayed"], strict=True
            )
        ]
        row["baseline_rev"] = baseline.revision
        row["policy_added_baseline_over_current_median"] = statistics.median(speedups)
    if config.profile and case.name == "half_cheetah":
        row["profile_bbb_rollout"] = profile_rollout(lambda: run("bbb"))
    return row


def run_rollout_benchmark(
    config: RolloutBenchmarkConfig, log: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Run both cases; returns the results (see the module docstring)."""
    log = log or (lambda message: print(message, file=sys.stderr, flush=True))
    torch.set_num_threads(1)
    torch.manual_seed(config.seed)
    baseline = (
        None if config.baseline_rev is None else BaselineControlPath.load(config.baseline_rev)
    )
    started = time.perf_counter()
    results: dict[str, Any] = {
        "benchmark": "bench_rollouts",
        "config": asdict(config),
        "machine": describe_machine(),
        "cases": [],
    }
    repeats = {"sliding_block": config.sliding_block_repeats}
    repeats["half_cheetah"] = config.half_cheetah_repeats
    for case in make_cases(config):
        results["cases"].append(bench_case(case, config, repeats[case.name], baseline, log))
    finish_machine(results["machine"])
    results["wall_time_s"] = time.perf_counter() - started
    return results


def format_table(results: dict[str, Any]) -> str:
    machine = results["machine"]
    lines = [
        f"threads {machine['torch_threads']}, load average at start "
        f"{machine['load_average_at_start'][0]:.2f}, at end "
        f"{machine['load_average_at_end'][0]:.2f}",
        "",
        "policy/physics: (BBB rollout - random-action rollout) / random-action rollout; same"
        " actions: against the BBB's own actions replayed open loop (the same physics)",
        f"{'case':<14}{'B x T':>11}{'random eps/s':>14}{'BBB eps/s':>11}{'policy/physics':>16}"
        f"{'target':>8}{'same actions':>14}{'policy fn ms':>14}{'controller ms':>15}"
        f"{'bare ms':>9}",
    ]
    for row in results["cases"]:
        v, c = row["variants"], row["per_call"]
        target = row["target_policy_over_physics"]
        lines.append(
            f"{row['case']:<14}{row['num_episodes']:>5} x {row['horizon']:<4}"
            f"{v['random_actions']['episodes_per_s']:>14.1f}{v['bbb']['episodes_per_s']:>11.1f}"
            f"{row['policy_over_physics']:>15.2f}x{'<= 1' if target else '-':>8}"
            f"{row['policy_over_physics_same_actions']:>13.2f}x"
            f"{c['policy_fn_ms']:>14.3f}{c['controller_ms']:>15.3f}{c['bare_matmuls_ms']:>9.3f}"
        )
        if "baseline_rev" in row:
            b = v["bbb_baseline"]
            lines.append(
                f"{'  at ' + row['baseline_rev']:<25}{'':>14}{b['episodes_per_s']:>11.1f}"
                f"{b['policy_over_physics_median']:>15.2f}x{'':>8}"
                f"{b['policy_over_physics_same_median']:>13.2f}x{c['baseline_policy_fn_ms']:>14.3f}"
                f"   (policy time before / after: "
                f"{row['policy_added_baseline_over_current_median']:.2f}x)"
            )
    for row in results["cases"]:
        if "profile_bbb_rollout" in row:
            lines += ["", f"cProfile of one {row['case']} BBB rollout (own time):"]
            for entry in row["profile_bbb_rollout"][:10]:
                lines.append(
                    f"  {entry['tottime_s']:7.3f} s {100 * entry['share_of_total']:5.1f}%  "
                    f"{entry['ncalls']:>7}  {entry['function']}"
                )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = build_parser().parse_args(argv)
    config = RolloutBenchmarkConfig.quick() if args.quick else RolloutBenchmarkConfig()
    config = replace(config, baseline_rev=args.baseline_rev)
    if args.no_profile:
        config = replace(config, profile=False)
    results = run_rollout_benchmark(config)
    results["command"] = command_line("python -m benchmarks.bench_rollouts", argv)
    print(format_table(results))
    write_json(args.output, results)
    print(f"wrote {args.output} ({results['wall_time_s']:.0f} s)")
    return results


if __name__ == "__main__":
    raise SystemExit(run_command(PROG, main))
