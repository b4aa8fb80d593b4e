"""Every benchmark records the machine the same way: ``benchmarks.machine``, not a dict of its own.

Runs no benchmark: it calls the recording functions directly, imports each ``bench_*`` module and
the runner of ``python -m benchmarks`` (``benchmarks.suite``) and reads their source, and feeds the
table formatters a results dict of the recorded shape.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import pkgutil

import pytest
import torch

import benchmarks
from benchmarks import machine as machine_module
from benchmarks.machine import describe_machine, finish_machine

AT_START = {
    "cpu_model",
    "cpu_count",
    "cpus_usable",
    "platform",
    "load_average_at_start",
    "nice",
    "busy_processes_at_start",
    "python",
    "versions",
    "torch_threads",
    "omp_num_threads",
    "git_sha",
    "git_tracked_changes",
    "date_utc",
}
AT_END = {"load_average_at_end", "busy_processes_at_end"}
VERSIONS = {"torch", "numpy", "mujoco", "pyro", "gpytorch", "gymnasium", "scipy"}

BENCH_MODULES = sorted(
    info.name
    for info in pkgutil.iter_modules(benchmarks.__path__)
    if info.name.startswith("bench_")
)
RECORDING_MODULES = [*BENCH_MODULES, "suite"]  # suite: the runner of python -m benchmarks


@pytest.fixture(scope="module")
def recorded() -> dict:
    """One machine record, as a benchmark holds it at the end of its run."""
    return finish_machine(describe_machine())


def test_describe_and_finish_give_the_documented_keys(recorded):
    machine = describe_machine()
    assert set(machine) == AT_START
    assert set(machine["versions"]) == VERSIONS
    assert machine["torch_threads"] == torch.get_num_threads()
    assert len(machine["load_average_at_start"]) == 3

    finished = finish_machine(machine)
    assert finished is machine  # in place, and returned for use in an expression
    assert set(finished) == AT_START | AT_END
    assert len(finished["load_average_at_end"]) == 3
    assert set(recorded) == AT_START | AT_END
    json.loads(json.dumps(recorded, allow_nan=False))  # plain JSON values only


def test_the_bench_modules_are_all_found():
    assert {
        "bench_predictive",
        "bench_training",
        "bench_rollouts",
        "bench_gp",
        "bench_low_dim_envs",
        "bench_mujoco_steps",
        "bench_furuta_transfer",
    } <= set(BENCH_MODULES)


@pytest.mark.parametrize("name", RECORDING_MODULES)
def test_every_benchmark_records_the_shared_machine(name):
    module = importlib.import_module(f"benchmarks.{name}")
    tree = ast.parse(inspect.getsource(module))
    # Imported from benchmarks.machine, at the top or inside main (a CLI that answers --help
    # before its heavy imports), and never shadowed by a function of its own.
    imported = {
        alias.asname or alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module == "benchmarks.machine"
        for alias in node.names
    }
    assert {"describe_machine", "finish_machine"} <= imported, name
    for function in ("describe_machine", "finish_machine"):
        bound = getattr(module, function, None)
        assert bound is None or bound is getattr(machine_module, function), (name, function)

    calls = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            calls.add(
                func.id
                if isinstance(func, ast.Name)
                else f"{getattr(func.value, 'id', '?')}.{func.attr}"
                if isinstance(func, ast.Attribute)
                else "?"
            )
    assert {"describe_machine", "finish_machine"} <= calls, name
    # A machine dict of its own would read these directly.
    assert not calls & {"os.getloadavg", "platform.platform", "platform.processor"}, name


def test_the_table_formatters_read_the_recorded_shape(recorded):
    from benchmarks import bench_gp, bench_predictive, bench_rollouts, bench_training

    predictive = bench_predictive.format_table(
        {"machine": recorded, "timing": {"rounds": 3, "block_seconds": 0.01}, "predictive": []}
    )
    assert f"torch {recorded['versions']['torch']}" in predictive

    training = bench_training.format_table({"machine": recorded, "fits": [], "steps": []})
    assert f"pyro {recorded['versions']['pyro']}" in training
    assert f"at end {recorded['load_average_at_end'][0]:.2f}" in training

    rollouts = bench_rollouts.format_table({"machine": recorded, "cases": []})
    assert f"threads {recorded['torch_threads']}" in rollouts

    gp = bench_gp.format_table(
        {
            "meta": {"quick": True},
            "machine": recorded,
            "exact_gp_vs_n": [],
            "exact_gp_vs_dim": [],
            "sparse_gp": [],
            "controllers": [],
        }
    )
    assert gp.startswith(f"threads={recorded['torch_threads']}")
