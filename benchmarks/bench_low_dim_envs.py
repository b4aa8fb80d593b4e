"""Benchmark and large checks of the low-dimensional domains (not a timed test).

What it measures (each timing the median of repeats, in one process):

1. Sliding block, batched step for ``B`` parallel episodes: microseconds per ``step`` call, next to
   the bare vectorised dynamics-and-cost call it wraps (``_advance``: the bookkeeping overhead).
2. Rollout overhead: 100 sliding-block episodes (5 masses x 20) with a cheap linear policy, through
   :func:`envs.rollouts.rollout` (windows, records, checks) versus a bare loop over the batched env
   with the same policy; and the same with a NumPy stand-in for the thakur2019 BNN (25 members,
   hidden 90-30-10, window 2) to put the overhead in proportion.
3. Furuta pendulum: milliseconds per batched step for ``B`` rows, and per ``gymnasium.make`` step.
4. Furuta expert: swing-up-and-balance success over ``--furuta-episodes`` seeded episodes per listed
   context (``|alpha| < 0.2 rad`` over the last 2 s of 4 s), with swing-up time percentiles.
5. Sliding block LQR: regret of the infinite-horizon (DARE) gain against the exactly optimal
   finite-horizon gains over the 20-step episode, masses 1..100 and the original's 6 validation
   starts, both discretisations.

Run:

    nice -n 10 .venv/bin/python -m benchmarks.bench_low_dim_envs            # about a minute
    nice -n 10 .venv/bin/python -m benchmarks.bench_low_dim_envs --quick    # a few seconds
    .venv/bin/python -m benchmarks.bench_low_dim_envs --smoke    # tiny sizes (the runner's test)

It prints a table and writes JSON with its command (``benchmarks/results/low_dim_envs.json`` by
default).
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from checks.cli import (
    CommandParser,
    exit_quietly_on_interrupt,
    integer,
    output_file,
    run_command,
    seed,
)

PROG = "python -m benchmarks.bench_low_dim_envs"
# Upper bounds refuse typos that would run for days or exhaust memory (a 10^9-episode run);
# they are far above any setting the benchmarks use.


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: nothing heavy is imported to build or parse it)."""
    parser = CommandParser(prog=PROG, description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="small sizes and repeats")
    mode.add_argument("--smoke", action="store_true", help="tiny sizes, one repeat (a test)")
    parser.add_argument(
        "--furuta-episodes",
        type=integer(minimum=1, maximum=1_000_000),
        default=None,
        help="episodes per context",
    )
    parser.add_argument("--seed", type=seed, default=12345)
    parser.add_argument(
        "--output",
        type=output_file(".json"),
        default=Path("benchmarks/results/low_dim_envs.json"),
    )
    return parser


if __name__ == "__main__":
    # --help and malformed arguments are answered before the imports below (torch alone takes
    # seconds): `python -X importtime -m benchmarks.bench_low_dim_envs --help`.
    exit_quietly_on_interrupt(PROG)
    build_parser().parse_args()

# ruff: noqa: E402  (the imports below come after the early parse above, on purpose)
import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers the domains)
from benchmarks.machine import describe_machine, finish_machine
from benchmarks.timing import command_line, write_json
from envs.furuta import FurutaDomain, compute_pendulum_angles, compute_swing_up_success
from envs.rollouts import ExpertPolicy, rollout
from envs.sliding_block import (
    SlidingBlockDomain,
    SlidingBlockLQRExpert,
    get_thakur2019_validation_initial_states,
)


def _median_time(fn: Callable[[], Any], *, number: int, repeats: int) -> float:
    """Median over ``repeats`` of the mean seconds per call over ``number`` calls."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - start) / number)
    return statistics.median(times)


def bench_sliding_block_step(sizes: list[int], number: int, repeats: int) -> list[dict]:
    domain = SlidingBlockDomain()
    rows = []
    for size in sizes:
        contexts = [domain.family.contexts()[i % 100] for i in range(size)]
        env = domain.make_batched_env(contexts)
        start = env.reset(list(range(size)))
        actions = np.random.default_rng(0).uniform(-0.1, 0.1, size=(size, 1))

        def step(env=env, start=start, actions=actions):
            if env.num_steps == env.horizon:
                env.reset_to(start)
            env.step(actions)

        states = env.states

        def dynamics(env=env, states=states, actions=actions):
            env._advance(states, actions)

        rows.append(
            {
                "B": size,
                "step_us": 1e6 * _median_time(step, number=number, repeats=repeats),
                "dynamics_only_us": 1e6 * _median_time(dynamics, number=number, repeats=repeats),
            }
        )
    return rows


def _linear_policy(windows: np.ndarray) -> np.ndarray:
    return -0.004 * windows[:, -2:-1] - 0.02 * windows[:, -1:]


class _EnsembleMLPPolicy:
    """A NumPy stand-in for the thakur2019 BBB: 25 one-draw members, 90-30-10 ReLU."""

    def __init__(self, input_dim: int, num_members: int = 25, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        sizes = [input_dim, 90, 30, 10, 1]
        self.layers = [
            (rng.normal(0, 1 / np.sqrt(i), size=(num_members, i, o)), np.zeros((num_members, 1, o)))
            for i, o in itertools.pairwise(sizes)
        ]

    def __call__(self, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = np.broadcast_to(windows, (self.layers[0][0].shape[0], *windows.shape))
        for k, (w, b) in enumerate(self.layers):
            h = h @ w + b
            if k < len(self.layers) - 1:
                h = np.maximum(h, 0.0)
        out = 1e-3 * h  # small actions
        return out.mean(axis=0), out.std(axis=0)


def bench_rollout_overhead(repeats: int) -> dict:
    domain = SlidingBlockDomain()
    contexts = [domain.family.make_context(mass=m) for m in (5, 25, 50, 65, 90)]
    results: dict[str, Any] = {"B": 100, "horizon": domain.horizon}
    ensemble = _EnsembleMLPPolicy(input_dim=6)
    for name, policy, window in (("linear", _linear_policy, 1), ("ensemble25", ensemble, 2)):

        def with_rollout(policy=policy, window=window):
            rollout(domain, contexts, policy, num_episodes=20, seed=0, window=window)

        env = domain.make_batched_env([c for c in contexts for _ in range(20)])

        width = 2 if window == 1 else 6

        def bare(policy=policy, env=env, width=width):
            # Env steps and policy calls only: the policy gets a fixed input of the window's width
            # (same cost), so the difference to rollout is windows, records and checks.
            obs = env.reset(list(range(100)))
            inputs = np.zeros((100, width))
            for _ in range(env.horizon):
                inputs[:, -2:] = obs
                out = policy(inputs)
                actions = out[0] if isinstance(out, tuple) else out
                obs, *_ = env.step(actions)

        t_rollout = _median_time(with_rollout, number=3, repeats=repeats)
        t_bare = _median_time(bare, number=3, repeats=repeats)
        results[name] = {
            "rollout_ms_per_batch": 1e3 * t_rollout,
            "bare_loop_ms_per_batch": 1e3 * t_bare,
            "overhead_us_per_step_incl_setup": 1e6 * (t_rollout - t_bare) / domain.horizon,
            "episodes_per_s": 100 / t_rollout,
        }
    return results


def bench_furuta_step(sizes: list[int], repeats: int) -> dict:
    domain = FurutaDomain()
    listed = domain.family.contexts()
    rows = []
    for size in sizes:
        env = domain.make_batched_env([listed[i % 7] for i in range(size)])
        env.reset(list(range(size)))
        actions = np.zeros((size, 1))

        def step(env=env, actions=actions):
            env.step(actions)

        rows.append(
            {
                "B": size,
                "step_ms": 1e3 * _median_time(step, number=20, repeats=repeats),
            }
        )
    single = gym.make("unsure/Furuta-v1")
    single.reset(seed=0)
    action = np.zeros(1)
    single_ms = 1e3 * _median_time(lambda: single.step(action), number=50, repeats=repeats)
    return {"batched": rows, "gym_make_single_step_ms": single_ms}


def check_furuta_expert(num_episodes: int, seed: int) -> dict:
    domain = FurutaDomain()
    contexts = domain.family.contexts()
    experts = ExpertPolicy({c: domain.make_expert(c) for c in contexts})
    start = time.perf_counter()
    result = rollout(domain, contexts, experts, num_episodes=num_episodes, seed=seed, window=1)
    elapsed = time.perf_counter() - start
    success = compute_swing_up_success(result.observations, domain.config).reshape(7, -1)
    near = np.abs(compute_pendulum_angles(result.observations, domain.config)) < 0.2
    first = np.where(near.any(axis=1), near.argmax(axis=1), -1).reshape(7, -1) * domain.config.dt
    per_context = []
    for i, context in enumerate(contexts):
        reached = first[i][first[i] >= 0]
        per_context.append(
            {
                "context": context.label,
                "tip_mass_g": 1000 * context["tip_mass"],
                "success_rate": float(success[i].mean()),
                "failures": int((~success[i]).sum()),
                "swing_up_s_median": float(np.median(reached)) if reached.size else None,
                "swing_up_s_p95": float(np.percentile(reached, 95)) if reached.size else None,
                "mean_episode_reward": float(result.total_rewards.reshape(7, -1)[i].mean()),
            }
        )
    return {
        "episodes_per_context": num_episodes,
        "seed": seed,
        "seconds": elapsed,
        "contexts": per_context,
    }


def lqr_regret(masses: list[float] | None = None) -> dict:
    """Regret per discretisation over the listed masses (``masses``: a subset of them)."""
    out = {}
    starts = get_thakur2019_validation_initial_states()
    for discretisation in ("zoh", "thakur2019"):
        domain = SlidingBlockDomain(discretisation=discretisation)
        contexts = [
            c for c in domain.family.contexts() if masses is None or c["mass"] in set(masses)
        ]
        regrets = []
        for context in contexts:
            finite = SlidingBlockLQRExpert(context, domain.config, gains="finite_horizon")
            infinite = SlidingBlockLQRExpert(context, domain.config)
            p_opt, p_dare = finite.solution.cost_to_go[0], infinite.episode_cost_matrix()
            cost_opt = np.einsum("bi,ij,bj->b", starts, p_opt, starts)
            cost_dare = np.einsum("bi,ij,bj->b", starts, p_dare, starts)
            regrets.append(((cost_dare - cost_opt) / cost_opt).mean())
        regrets = np.array(regrets)
        out[discretisation] = {
            "mean_relative_regret": float(regrets.mean()),
            "max_relative_regret": float(regrets.max()),
            "argmax_mass": int(contexts[int(regrets.argmax())]["mass"]),
        }
    return out


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    repeats = 1 if args.smoke else 3 if args.quick else 7
    furuta_episodes = args.furuta_episodes or (2 if args.smoke else 30 if args.quick else 1000)
    step_sizes, furuta_sizes = (
        ([1, 100], [1, 14]) if args.smoke else ([1, 100, 1000], [1, 140, 1400])
    )
    step_number = 50 if args.smoke else 500 if args.quick else 3000
    report = {
        "command": command_line("python -m benchmarks.bench_low_dim_envs", argv),
        "machine": describe_machine(),
        "sliding_block_step": bench_sliding_block_step(step_sizes, step_number, repeats),
        "rollout_overhead": bench_rollout_overhead(repeats),
        "furuta_step": bench_furuta_step(furuta_sizes, repeats),
        "furuta_expert": check_furuta_expert(furuta_episodes, args.seed),
        "sliding_block_lqr_regret": lqr_regret([1.0, 50.0, 100.0] if args.smoke else None),
    }
    machine = finish_machine(report["machine"])
    print(
        f"machine: {machine['cpu_model']}, {machine['cpu_count']} cores, load average "
        f"{machine['load_average_at_start'][0]:.2f} at start, "
        f"{machine['load_average_at_end'][0]:.2f} at end"
    )
    print("\nSliding block, batched step")
    print(f"{'B':>6} {'step (us)':>10} {'dynamics only (us)':>19}")
    for row in report["sliding_block_step"]:
        print(f"{row['B']:>6} {row['step_us']:>10.1f} {row['dynamics_only_us']:>19.1f}")
    print("\nRollout of 100 sliding-block episodes (20 steps)")
    for name in ("linear", "ensemble25"):
        r = report["rollout_overhead"][name]
        print(
            f"  {name:>10}: rollout {r['rollout_ms_per_batch']:.2f} ms, bare loop "
            f"{r['bare_loop_ms_per_batch']:.2f} ms, overhead "
            f"{r['overhead_us_per_step_incl_setup']:.1f} us/step (incl. setup), "
            f"{r['episodes_per_s']:.0f} episodes/s"
        )
    print("\nFuruta step")
    for row in report["furuta_step"]["batched"]:
        print(f"  batched B={row['B']:>5}: {row['step_ms']:.2f} ms")
    print(f"  gymnasium.make single env: {report['furuta_step']['gym_make_single_step_ms']:.2f} ms")
    fe = report["furuta_expert"]
    print(
        f"\nFuruta expert, {fe['episodes_per_context']} episodes per context "
        f"({fe['seconds']:.1f} s)"
    )
    for c in fe["contexts"]:
        print(
            f"  context {c['context']} (tip {c['tip_mass_g']:.0f} g): "
            f"success {c['success_rate']:.4f} "
            f"({c['failures']} failures), swing-up median {c['swing_up_s_median']:.2f} s, "
            f"p95 {c['swing_up_s_p95']:.2f} s, mean reward {c['mean_episode_reward']:.1f}"
        )
    print("\nSliding block: 20-step regret of the DARE gain vs the finite-horizon optimum")
    for name, r in report["sliding_block_lqr_regret"].items():
        print(
            f"  {name}: mean {100 * r['mean_relative_regret']:.1f}%, max "
            f"{100 * r['max_relative_regret']:.1f}% (mass {r['argmax_mass']})"
        )
    write_json(args.output, report, allow_nan=True)
    print(f"\nwrote {args.output}")
    return report


if __name__ == "__main__":
    raise SystemExit(run_command(PROG, main))
