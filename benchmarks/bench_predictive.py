"""Control-loop prediction speed of the Pyro MLP policies, and SVI steps per second.

Measures, for BBB on HalfCheetah's window-2 input (43 inputs, 6 actions; hidden 90-30-10 and
100-100) with S = 100 posterior draws and one observation:

* Pyro's ``Predictive(model, guide=..., num_samples=100, parallel=True)`` and ``parallel=False``
  (the baselines a Pyro user would write),
* the policy's frozen :class:`~models.mlp_controller.StackedMLPController` (the control-loop
  path: input validation, batched matmuls, mean/std over draws, a ``PredictiveDistribution``),
* the controller's network alone (``evaluate``: one GEMM for the first layer, narrow layers
  zero-padded; no validation, no moments),
* a bare chain of ``torch.baddbmm`` on the same stacked weights, unpadded (the issue's "bare
  batched matmul": what a hand-written batched evaluation of the draws costs),
* ``policy.predict`` (draws fresh weights every call) and a batch of 16 parallel episodes;

MC-dropout batched against a Python loop over 100 dropout masks; the thakur2019 ensemble's
controller; one row through a narrow layer with and without the controller's zero padding
(``baddbmm_one_row``); and SVI steps per second for BBB and thakur2019 on 20,000 synthetic
windows (with the default ``SVIConfig.loss``; ``benchmarks/bench_training.py`` compares the loss
paths).

The variants compared with each other are timed side by side in rotating rounds
(:func:`benchmarks.timing.time_rotating`): every round times each variant of a case once, as one
block of calls of about ``--block-seconds`` (the number of calls calibrated per variant after a
warm-up; one call where a call is slower than a block), the order rotating between rounds; every
number is the median over ``--rounds`` rounds of the seconds per call, and every ratio is
reported as the ratio of the medians and as the median of the per-round ratios.
``torch.set_num_threads(1)``. Targets (``benchmarks/README.md``): the controller at least 50x
faster than ``Predictive(parallel=True)`` and within 3x of the bare matmuls.

Usage: ``.venv/bin/python -m benchmarks.bench_predictive [--output PATH] [--rounds R]
[--block-seconds S] [--skip-svi]``; writes a table to stdout and JSON (with the command) to
``benchmarks/results/predictive.json``. :func:`run_predictive_benchmark` is the same run as a
function (``benchmarks/run_all.py``).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from checks.cli import (
    CommandParser,
    exit_quietly_on_interrupt,
    integer,
    number,
    output_file,
    run_command,
)

PROG = "python -m benchmarks.bench_predictive"
# Upper bounds refuse typos that would run for days or exhaust memory (a 10^9-episode run);
# they are far above any setting the benchmarks use.


def build_parser() -> argparse.ArgumentParser:
    """The command line (light: nothing heavy is imported to build or parse it)."""
    parser = CommandParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument(
        "--output", type=output_file(".json"), default=Path("benchmarks/results/predictive.json")
    )
    parser.add_argument(
        "--rounds",
        type=integer(minimum=1, maximum=10_000),
        default=20,
        help="rotating rounds per case",
    )
    parser.add_argument(
        "--block-seconds",
        type=number(positive=True, maximum=60.0),
        default=0.03,
        help="target seconds of one block of calls",
    )
    parser.add_argument("--skip-svi", action="store_true", help="skip the SVI steps/s part")
    return parser


if __name__ == "__main__":
    # --help and malformed arguments are answered before the imports below (torch alone takes
    # seconds): `python -X importtime -m benchmarks.bench_predictive --help`.
    exit_quietly_on_interrupt(PROG)
    build_parser().parse_args()

# ruff: noqa: E402  (the imports below come after the early parse above, on purpose)
import pyro
import torch
from pyro.infer import Predictive
from torch import nn

import inference  # noqa: F401  (registers the fit routines)
from benchmarks.machine import describe_machine, finish_machine
from benchmarks.timing import RotatingTimes, command_line, time_rotating, write_json
from inference.fit import fit
from inference.svi import SVIConfig, resolve_batching
from models.bbb import BBBConfig, BBBPolicy
from models.mc_dropout import MCDropoutConfig, MCDropoutPolicy
from models.mlp_controller import SMALL_MATMUL_MACS
from models.thakur2019 import Thakur2019Policy
from models.validation import preserved_modes, seeded

INPUT_DIM, ACTION_DIM, NUM_SAMPLES = 43, 6, 100


def make_windows(num_rows: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Synthetic stand-ins for HalfCheetah windows: raw-scale inputs, a smooth nonlinear target."""
    g = torch.Generator().manual_seed(seed)
    x = 3.0 * torch.randn(num_rows, INPUT_DIM, generator=g) + 1.0
    w = torch.randn(INPUT_DIM, ACTION_DIM, generator=g) / INPUT_DIM**0.5
    y = torch.tanh(x @ w) + 0.05 * torch.randn(num_rows, ACTION_DIM, generator=g)
    return x, y


@dataclass(frozen=True)
class Timing:
    """How each case's variants are timed (:func:`benchmarks.timing.time_rotating`)."""

    rounds: int
    """Rotating rounds; every variant is timed once per round."""
    block_seconds: float
    """Target wall time of one block of calls."""

    def run(self, fns: dict) -> RotatingTimes:
        """Time ``fns`` side by side in rotating rounds (each after 2 warm-up calls)."""
        return time_rotating(fns, rounds=self.rounds, block_seconds=self.block_seconds)


def timed_row(times: RotatingTimes, ratios: dict[str, tuple[str, str]]) -> dict:
    """The medians, the named ratios (of medians and median of rounds) and the raw rounds."""
    return {
        "seconds": times.medians(),
        "ratios": {key: times.ratio(num, den) for key, (num, den) in ratios.items()},
        "timing": times.to_json(),
    }


def bare_chain(policy, *, num_samples: int, seed: int) -> Callable[[torch.Tensor], torch.Tensor]:
    """The bare batched matmul: the weights ``policy.controller`` freezes, plain baddbmm + ReLU.

    The same draws (same seed), stacked `S x in x out` and evaluated as one ``torch.baddbmm``
    per layer on the expanded input, unpadded; nothing else (no validation, no normalisation,
    no moments): what a hand-written batched evaluation of the draws costs.
    """
    with preserved_modes(policy), torch.no_grad(), seeded(seed):
        weights = policy.draw_weights(num_samples)
    layers = [(w.transpose(-1, -2).contiguous(), b.unsqueeze(-2).contiguous()) for w, b in weights]

    def run(x: torch.Tensor) -> torch.Tensor:
        (w, b), *rest = layers
        h = torch.baddbmm(b, x.expand(num_samples, *x.shape), w)
        for w, b in rest:
            h = torch.baddbmm(b, torch.relu(h), w)
        return h

    return run


def bench_bbb(
    hidden: tuple[int, ...],
    x_train,
    y_train,
    timing: Timing,
    num_samples: int = NUM_SAMPLES,
    num_check_samples: int = 20_000,
) -> dict:
    policy = BBBPolicy(
        input_dim=INPUT_DIM, action_dim=ACTION_DIM, config=BBBConfig(hidden_sizes=hidden)
    )
    fit(policy, x_train[:2000], y_train[:2000], config=SVIConfig(num_epochs=2, batch_size=256))
    obs = x_train[:1]
    batch = x_train[:16]
    z = policy.input_normalizer.transform(obs)
    controller = policy.controller(num_samples=num_samples, seed=0)
    bare = bare_chain(policy, num_samples=num_samples, seed=0)
    parallel = Predictive(policy.model, guide=policy.guide, num_samples=num_samples, parallel=True)
    serial = Predictive(policy.model, guide=policy.guide, num_samples=num_samples, parallel=False)

    def pyro_parallel():
        with torch.no_grad():
            return parallel(z)["obs"]

    def pyro_serial():
        with torch.no_grad():
            return serial(z)["obs"]

    # Same numbers from both paths (sanity): the controller's mean is the Pyro model's mean.
    with torch.no_grad():
        pyro_mean = policy.output_normalizer.inverse(
            Predictive(
                policy.model, guide=policy.guide, num_samples=num_check_samples, parallel=True
            )(z)["obs"].reshape(-1, ACTION_DIM)
        ).mean(0)
    ours = policy.predict(obs, num_samples=num_check_samples, seed=0).mean[0]
    times = timing.run(
        {
            "pyro_predictive_parallel": pyro_parallel,
            "pyro_predictive_serial": pyro_serial,
            "controller": lambda: controller(obs),
            "controller_network_only": lambda: controller.evaluate(obs),
            "bare_baddbmm": lambda: bare(obs),
            "predict_fresh_draws": lambda: policy.predict(obs, num_samples=num_samples),
            "controller_batch16": lambda: controller(batch),
        }
    )
    row = timed_row(
        times,
        {
            "speedup_vs_predictive_parallel": ("pyro_predictive_parallel", "controller"),
            "speedup_vs_predictive_serial": ("pyro_predictive_serial", "controller"),
            "controller_over_bare": ("controller", "bare_baddbmm"),
            "bare_over_controller_network": ("bare_baddbmm", "controller_network_only"),
            "predict_fresh_draws_over_controller": ("predict_fresh_draws", "controller"),
            "batch16_over_controller": ("controller_batch16", "controller"),
        },
    )
    return {
        "family": "bbb",
        "hidden_sizes": list(hidden),
        "num_samples": num_samples,
        **row,
        "speedup_vs_predictive_parallel": row["ratios"]["speedup_vs_predictive_parallel"][
            "of_medians"
        ],
        "controller_over_bare": row["ratios"]["controller_over_bare"]["of_medians"],
        "max_abs_mean_difference_vs_pyro": float((pyro_mean - ours).abs().max()),
    }


def bench_small_matmul(timing: Timing, num_samples: int = NUM_SAMPLES) -> dict:
    """One row through a 30 x 10 layer of ``S`` draws (below :data:`SMALL_MATMUL_MACS`, where
    torch's ``baddbmm`` loops elementwise), the same layer zero-padded to 30 x 14 (as
    :class:`~models.mlp_controller.StackedMLPController` stores it), and a 20 x 20 one for scale."""
    g = torch.Generator().manual_seed(0)

    def layer(inputs: int, outputs: int):
        w = torch.randn(num_samples, inputs, outputs, generator=g)
        b = torch.randn(num_samples, 1, outputs, generator=g)
        h = torch.randn(num_samples, 1, inputs, generator=g)
        return lambda: torch.baddbmm(b, h, w)

    padded = -(-SMALL_MATMUL_MACS // 30)
    times = timing.run(
        {
            "layer_30x10": layer(30, 10),
            f"layer_30x{padded}_padded": layer(30, padded),
            "layer_20x20": layer(20, 20),
        }
    )
    row = timed_row(times, {"unpadded_over_padded": ("layer_30x10", f"layer_30x{padded}_padded")})
    return {
        "family": "baddbmm_one_row",
        "hidden_sizes": [30, 10],
        "num_samples": num_samples,
        **row,
    }


def bench_mc_dropout(
    hidden: tuple[int, ...], x_train, y_train, timing: Timing, num_samples: int = NUM_SAMPLES
) -> dict:
    policy = MCDropoutPolicy(
        input_dim=INPUT_DIM, action_dim=ACTION_DIM, config=MCDropoutConfig(hidden_sizes=hidden)
    )
    fit(policy, x_train[:2000], y_train[:2000], config=SVIConfig(num_epochs=2, batch_size=256))
    obs = x_train[:1]
    controller = policy.controller(num_samples=num_samples, seed=0)

    # The usual MC-dropout code: a torch MLP with the MAP weights, dropout layers in train mode,
    # everything else in eval mode, one forward pass per mask.
    layers: list[nn.Module] = []
    g = policy.guide
    for i, (w, b) in enumerate(zip(g.weight_loc, g.bias_loc, strict=True)):
        linear = nn.Linear(w.shape[1], w.shape[0])
        linear.weight.data.copy_(w.detach())
        linear.bias.data.copy_(b.detach())
        layers.append(linear)
        if i < len(g.weight_loc) - 1:
            layers += [nn.ReLU(), nn.Dropout(policy.config.dropout_rate)]
    net = nn.Sequential(*layers).eval()
    for m in net.modules():
        if isinstance(m, nn.Dropout):
            m.train()
    normalize, denormalize = policy.input_normalizer, policy.output_normalizer

    def python_loop():
        with torch.no_grad():
            z = normalize.transform(obs)
            f = torch.stack([denormalize.inverse(net(z)) for _ in range(num_samples)])
            return f.mean(0), f.std(0, correction=0)

    times = timing.run(
        {"python_loop_over_masks": python_loop, "controller": lambda: controller(obs)}
    )
    row = timed_row(times, {"speedup_vs_python_loop": ("python_loop_over_masks", "controller")})
    return {
        "family": "mc_dropout",
        "hidden_sizes": list(hidden),
        "num_samples": num_samples,
        **row,
        "speedup_vs_python_loop": row["ratios"]["speedup_vs_python_loop"]["of_medians"],
    }


def bench_thakur(x_train, y_train, timing: Timing) -> dict:
    policy = Thakur2019Policy(input_dim=INPUT_DIM, action_dim=ACTION_DIM)
    fit(policy, x_train[:2000], y_train[:2000], config=SVIConfig.thakur2019(num_epochs=1))
    obs = x_train[:1]
    controller = policy.controller(num_samples=25, seed=0)
    z = policy.input_normalizer.transform(obs)
    parallel = Predictive(policy.model, guide=policy.guide, num_samples=1, parallel=True)

    def pyro_one_pass():  # one guide draw = one weight sample per member, as the original
        with torch.no_grad():
            return parallel(z)["obs"]

    bare = bare_chain(policy, num_samples=25, seed=0)
    times = timing.run(
        {
            "pyro_predictive_one_pass_of_25_members": pyro_one_pass,
            "controller": lambda: controller(obs),
            "bare_baddbmm": lambda: bare(obs),
        }
    )
    row = timed_row(
        times,
        {
            "speedup_vs_pyro_one_pass": ("pyro_predictive_one_pass_of_25_members", "controller"),
            "controller_over_bare": ("controller", "bare_baddbmm"),
        },
    )
    return {"family": "thakur2019", "hidden_sizes": [90, 30, 10], "num_samples": 25, **row}


def bench_svi(x_train, y_train, num_steps: int = 100) -> list[dict]:
    rows = []
    cases = [
        ("bbb", BBBPolicy, BBBConfig(hidden_sizes=(90, 30, 10)), {"batch_size": 256}),
        ("bbb", BBBPolicy, BBBConfig(hidden_sizes=(100, 100)), {"batch_size": 256}),
        ("thakur2019", Thakur2019Policy, None, {"num_minibatches": 20, "drop_remainder": True}),
    ]
    num_data = x_train.shape[0]
    for family, cls, config, batching in cases:
        policy = cls(input_dim=INPUT_DIM, action_dim=ACTION_DIM, config=config)
        probe = SVIConfig(num_epochs=1, **batching)
        batch_size, per_epoch = resolve_batching(probe, num_data)
        epochs = max(1, round(num_steps / per_epoch))
        if family == "thakur2019":
            svi = SVIConfig.thakur2019(num_epochs=epochs, snapshot="final")
        else:
            svi = SVIConfig(num_epochs=epochs, learning_rate=1e-3, **batching)
        result = fit(policy, x_train, y_train, config=svi, seed=0, progress=False)
        rows.append(
            {
                "family": family,
                "hidden_sizes": list(policy.config.hidden_sizes),
                "num_data": num_data,
                "batch_size": batch_size,
                "num_steps": result.num_steps,
                "steps_per_second": result.details["steps_per_second"],
            }
        )
    return rows


def format_table(results: dict) -> str:
    timing, machine = results["timing"], results["machine"]
    lines = [
        f"threads: {machine['torch_threads']}, torch {machine['versions']['torch']}; "
        f"medians over {timing['rounds']} rotating rounds of ~{1e3 * timing['block_seconds']:.0f}"
        " ms blocks; ratios: of the medians (median of the per-round ratios)"
    ]
    for row in results["predictive"]:
        label = f"{row['family']} hidden={row['hidden_sizes']} S={row['num_samples']}"
        for name, seconds in row["seconds"].items():
            lines.append(f"{label:<34} {name:<40} {seconds * 1e3:10.4f} ms")
        for key, ratio in row["ratios"].items():
            lines.append(
                f"{label:<34} {key:<40} {ratio['of_medians']:10.2f} x "
                f"({ratio['median_of_rounds']:.2f})"
            )
    for row in results.get("svi", []):
        label = f"SVI {row['family']} hidden={row['hidden_sizes']}"
        lines.append(
            f"{label:<34} N={row['num_data']} B={row['batch_size']:<24} "
            f"{row['steps_per_second']:10.1f} steps/s"
        )
    return "\n".join(lines)


def run_predictive_benchmark(
    *,
    rounds: int = 20,
    block_seconds: float = 0.03,
    hidden_sizes: Sequence[tuple[int, ...]] = ((90, 30, 10), (100, 100)),
    num_samples: int = NUM_SAMPLES,
    num_rows: int = 20_000,
    num_check_samples: int = 20_000,
    include_thakur: bool = True,
    include_svi: bool = True,
) -> dict:
    """The benchmark as a function; the defaults are the script's run.

    Args:
        rounds: rotating rounds per case (every variant timed once per round).
        block_seconds: target wall time of one block of calls.
        hidden_sizes: BBB / MC-dropout architectures to measure.
        num_samples: posterior draws `S` of the BBB and MC-dropout paths.
        num_rows: synthetic windows (the SVI part trains on all of them).
        num_check_samples: draws of the controller-against-Pyro mean check.
        include_thakur: also the thakur2019 ensemble's controller.
        include_svi: also SVI steps per second.
    """
    timing = Timing(rounds=rounds, block_seconds=block_seconds)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    pyro.set_rng_seed(0)
    x_train, y_train = make_windows(num_rows)
    start = time.time()
    results: dict = {
        "benchmark": "bench_predictive",
        "machine": describe_machine(),
        "dtype": str(torch.get_default_dtype()),
        "timing": {"rounds": rounds, "block_seconds": block_seconds},
        "predictive": [],
    }
    for hidden in hidden_sizes:
        results["predictive"].append(
            bench_bbb(hidden, x_train, y_train, timing, num_samples, num_check_samples)
        )
    for hidden in hidden_sizes:
        results["predictive"].append(
            bench_mc_dropout(hidden, x_train, y_train, timing, num_samples)
        )
    if include_thakur:
        results["predictive"].append(bench_thakur(x_train, y_train, timing))
    results["predictive"].append(bench_small_matmul(timing, num_samples))
    if include_svi:
        results["svi"] = bench_svi(x_train, y_train)
    finish_machine(results["machine"])
    results["wall_time_s"] = time.time() - start
    return results


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    results = run_predictive_benchmark(
        rounds=args.rounds, block_seconds=args.block_seconds, include_svi=not args.skip_svi
    )
    results["command"] = command_line("python -m benchmarks.bench_predictive", argv)
    print(format_table(results))
    write_json(args.output, results)
    print(f"wrote {args.output} ({results['wall_time_s']:.0f} s)")
    return results


if __name__ == "__main__":
    raise SystemExit(run_command(PROG, main))
