"""Env steps per second with a committed expert in the loop (HalfCheetah, Swimmer).

Variants, each running ``--steps`` control steps after a seeded reset:

* ``gym.make single``: one ``gym.make`` env (with Gymnasium's wrappers), the expert called on
  ``obs[None]`` every step;
* ``batched B=1`` / ``batched B=N``: :class:`envs.mujoco_batched.MujocoBatchedEnv` (a Python
  loop over unwrapped envs), one expert call per step for all rows;
* ``mujoco.rollout B=N``: MuJoCo's C rollout (one thread) advancing all rows ``frame_skip``
  physics steps per call, one call per control step, with the expert in between. It computes no
  reward and skips Gymnasium's bookkeeping, so it bounds what replacing the loop could gain;
* ``expert only``: the expert's forward pass alone at B=1 and B=N.

The variants of a domain are timed side by side in rotating rounds
(:func:`benchmarks.timing.time_rotating`): after one untimed run of each, every round runs each
variant once, the order rotating between rounds; each figure is the median over ``--rounds``
rounds, and each rate's ratio to ``gym.make single`` is reported as the ratio of the medians and
as the median of the per-round ratios.

Usage::

    nice -n 5 .venv/bin/python -m benchmarks.bench_mujoco_steps --steps 1000 --batch 10

Prints a table and writes JSON with its command (default ``benchmarks/results/mujoco_steps.json``).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

from checks.cli import (
    CommandParser,
    exit_quietly_on_interrupt,
    integer,
    output_file,
    refuse_repeats,
    run_command,
)

PROG = "python -m benchmarks.bench_mujoco_steps"
# Upper bounds refuse typos that would run for days or exhaust memory (a 10^9-episode run);
# they are far above any setting the benchmarks use.
REPO_ROOT = Path(__file__).resolve().parents[1]


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: nothing heavy is imported to build or parse it)."""
    parser = CommandParser(prog=PROG, description=__doc__.split("\n")[0])
    parser.add_argument(
        "--domains",
        nargs="+",
        choices=("HalfCheetah", "Swimmer"),
        default=["HalfCheetah", "Swimmer"],
    )
    parser.add_argument(
        "--steps",
        type=integer(minimum=1, maximum=1_000_000),
        default=1000,
        help="control steps per run",
    )
    parser.add_argument(
        "--batch",
        type=integer(minimum=1, maximum=10_000),
        default=10,
        help="rows of the batched variants",
    )
    parser.add_argument(
        "--rounds",
        type=integer(minimum=1, maximum=1000),
        default=5,
        help="rotating rounds (medians over them)",
    )
    parser.add_argument(
        "--out",
        type=output_file(".json"),
        default=REPO_ROOT / "benchmarks" / "results" / "mujoco_steps.json",
    )
    return parser


def parse_arguments(argv: list[str] | None = None) -> argparse.Namespace:
    """The checked arguments; a malformed invocation exits with status 2 and one line."""
    parser = build_parser()
    args = parser.parse_args(argv)
    refuse_repeats(parser, "--domains", args.domains)
    return args


if __name__ == "__main__":
    # --help and malformed arguments are answered before the imports below (torch alone takes
    # seconds): `python -X importtime -m benchmarks.bench_mujoco_steps --help`.
    exit_quietly_on_interrupt(PROG)
    parse_arguments()

# ruff: noqa: E402  (the imports below come after the early parse above, on purpose)
import mujoco
import numpy as np
import torch
from mujoco import rollout

from benchmarks.machine import describe_machine, finish_machine
from benchmarks.timing import command_line, time_rotating, write_json
from envs.domains import get_domain


def bench_domain(name: str, num_steps: int, batch: int, rounds: int) -> list[dict]:
    domain = get_domain(name)
    context = domain.family.get_context("0")
    expert = domain.make_expert(context)
    variants: dict[str, tuple[int, Callable[[], int]]] = {}  # name: (num_envs, run)

    env = domain.make_env(context)

    def run_gym() -> int:
        obs, _ = env.reset(seed=0)
        for t in range(num_steps):
            obs, *_ = env.step(expert(obs[None], step=t)[0])
        return num_steps

    variants["gym.make single"] = (1, run_gym)

    for num_envs in (1, batch):
        batched = domain.make_batched_env([context] * num_envs, horizon=num_steps)

        def run_batched(batched=batched, num_envs=num_envs) -> int:
            obs = batched.reset(list(range(num_envs)))
            for t in range(num_steps):
                obs, *_ = batched.step(expert(obs, step=t))
            return num_steps * num_envs

        variants[f"batched B={num_envs}"] = (num_envs, run_batched)

    # mujoco.rollout: same models, the observation read from the returned state.
    batched = domain.make_batched_env([context] * batch, horizon=num_steps)
    models = [e.model for e in batched.envs]
    datas = [mujoco.MjData(models[0])]  # one thread
    frame_skip = batched.envs[0].frame_skip
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nq, nv = models[0].nq, models[0].nv
    skipped = batched.envs[0].observation_structure["skipped_qpos"]

    def run_rollout() -> int:
        batched.reset(list(range(batch)))
        state = np.empty((batch, mujoco.mj_stateSize(models[0], spec)))
        out = np.empty((batch, frame_skip, state.shape[1]))
        for i, e in enumerate(batched.envs):
            mujoco.mj_getState(e.model, e.data, state[i], spec)
        for t in range(num_steps):
            # FULLPHYSICS = [time, qpos, qvel, act, ...]: the stock observation is qpos[k:], qvel.
            qpos, qvel = state[:, 1 : 1 + nq], state[:, 1 + nq : 1 + nq + nv]
            obs = np.concatenate([qpos[:, skipped:], qvel], axis=1)
            control = np.repeat(expert(obs, step=t)[:, None, :], frame_skip, axis=1)
            rollout.rollout(
                models, datas, state, control, nstep=frame_skip, skip_checks=True, state=out
            )
            state = out[:, -1, :].copy()
        return num_steps * batch

    variants[f"mujoco.rollout B={batch}"] = (batch, run_rollout)

    for num_envs in (1, batch):
        obs = np.random.default_rng(0).normal(size=(num_envs, domain.observation_dim))

        def run_expert(obs=obs, num_envs=num_envs) -> int:
            for t in range(num_steps):
                expert(obs, step=t)
            return num_steps * num_envs

        variants[f"expert only B={num_envs}"] = (num_envs, run_expert)

    steps = {variant: run() for variant, (_, run) in variants.items()}  # warm-up, and the counts
    times = time_rotating(
        {variant: run for variant, (_, run) in variants.items()},
        rounds=rounds,
        calls={variant: 1 for variant in variants},  # one whole run per round, warmed up above
    )
    single = "gym.make single"
    rows = []
    for variant, (num_envs, _) in variants.items():
        seconds = times.median(variant)
        # rate / single rate = (steps / s) / (single steps / single s)
        ratio = times.ratio(single, variant)
        scale = steps[variant] / steps[single]
        rows.append(
            {
                "domain": name,
                "variant": variant,
                "num_envs": num_envs,
                "env_steps": steps[variant],
                "seconds": seconds,
                "seconds_all": times.per_round[variant],
                "env_steps_per_second": steps[variant] / seconds,
                "rate_over_gym_single": {
                    "of_medians": scale * ratio["of_medians"],
                    "median_of_rounds": scale * ratio["median_of_rounds"],
                },
            }
        )
    env.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    args = parse_arguments(argv)
    torch.set_num_threads(1)
    machine = describe_machine()
    started = time.perf_counter()
    rows = []
    for name in args.domains:
        rows += bench_domain(name, args.steps, args.batch, args.rounds)
    print(
        f"medians over {args.rounds} rotating rounds; rate / gym.make single: of the medians "
        "(median of the per-round ratios)"
    )
    print(
        f"{'domain':<12} {'variant':<22} {'env steps/s':>12} {'us/env step':>12} {'x single':>16}"
    )
    for row in rows:
        ratio = row["rate_over_gym_single"]
        print(
            f"{row['domain']:<12} {row['variant']:<22} {row['env_steps_per_second']:>12.0f} "
            f"{1e6 / row['env_steps_per_second']:>12.1f} "
            f"{ratio['of_medians']:>7.2f} ({ratio['median_of_rounds']:.2f})"
        )
    result = {
        "benchmark": "bench_mujoco_steps",
        "command": command_line("python -m benchmarks.bench_mujoco_steps", argv),
        "steps": args.steps,
        "batch": args.batch,
        "rounds": args.rounds,
        "statistic": f"median over {args.rounds} rotating rounds (one run of each variant each)",
        "machine": finish_machine(machine),
        "wall_time_s": time.perf_counter() - started,
        "results": rows,
    }
    out = Path(args.out)
    write_json(out, result, indent=1)
    print(f"wrote {out} ({result['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(run_command(PROG, main))
