"""scripts/evaluate_experts.py: the transfer matrix, its outputs and its cache (short episodes)."""

from __future__ import annotations

import csv
import importlib.util
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from envs.experts import list_expert_paths

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "evaluate_experts.py"


@pytest.fixture
def evaluate_experts(monkeypatch):
    spec = importlib.util.spec_from_file_location("evaluate_experts_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    # Short episodes and two seeds keep the test fast; the logic is the same as for 1000 x 10.
    monkeypatch.setattr(module, "NUM_STEPS", 30)
    monkeypatch.setattr(module, "EVAL_SEEDS", (10_000, 10_001))
    yield module
    sys.modules.pop(spec.name, None)


@pytest.fixture
def experts_dir(tmp_path):
    """Copies of two committed Swimmer experts (contexts 0 and 1)."""
    paths = list_expert_paths("Swimmer")[:2]
    if len(paths) < 2:
        pytest.fail("needs two committed Swimmer experts")
    target = tmp_path / "experts" / "Swimmer"
    target.mkdir(parents=True)
    for path in paths:
        shutil.copy(path, target / path.name)
        shutil.copy(
            path.with_suffix(".safetensors"), target / path.with_suffix(".safetensors").name
        )
    return tmp_path / "experts"


def run_script(module, experts_dir, out_dir, cache_dir, *extra):
    argv = ["--domains", "Swimmer", "--contexts", "0-2", "--experts-dir", str(experts_dir)]
    argv += ["--out-dir", str(out_dir), "--cache-dir", str(cache_dir), *extra]
    assert module.main(argv) == 0
    return {p.name: p.read_text() for p in sorted(Path(out_dir).iterdir())}


def test_transfer_matrix_outputs_and_cache(evaluate_experts, experts_dir, tmp_path, monkeypatch):
    module = evaluate_experts
    outputs = run_script(module, experts_dir, tmp_path / "out", tmp_path / "cache")
    assert set(outputs) == {"README.md", "experts.json", "scores.csv", "transfer_Swimmer.csv"}
    rows = list(csv.DictReader(outputs["transfer_Swimmer.csv"].splitlines()))
    assert [(r["expert_context"], r["eval_context"]) for r in rows] == [
        (e, c) for e in ("0", "1") for c in ("0", "1", "2")
    ]
    report = json.loads(outputs["experts.json"])
    transfer = report["domains"]["Swimmer"]["transfer"]
    # The diagonal is the expert on its own context, with exactly the direct evaluation's numbers.
    direct = module.evaluate_expert_on_contexts(
        "Swimmer", experts_dir / "Swimmer" / "context-1.json", ["1"]
    )
    assert transfer["1"]["1"] == direct["1"]
    assert len(direct["1"]) == 2 and np.all(np.isfinite(direct["1"]))
    assert "| 0 | **" in outputs["README.md"]

    # A second run reads every expert from the cache and writes the same files.
    def no_rollouts(*args, **kwargs):
        raise AssertionError("evaluated again despite a valid cache entry")

    monkeypatch.setattr(module, "evaluate_expert_on_contexts", no_rollouts)
    again = run_script(module, experts_dir, tmp_path / "out2", tmp_path / "cache")
    assert again == outputs
    # A changed expert (or --no-cache) is evaluated again.
    changed = experts_dir / "Swimmer" / "context-1.json"
    changed.write_text(changed.read_text() + "\n")  # other bytes, same expert
    with pytest.raises(AssertionError, match="evaluated again"):
        run_script(module, experts_dir, tmp_path / "out3", tmp_path / "cache")
    with pytest.raises(AssertionError, match="evaluated again"):
        run_script(module, experts_dir, tmp_path / "out4", tmp_path / "cache", "--no-cache")
