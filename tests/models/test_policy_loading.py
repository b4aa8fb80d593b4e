"""load_policy on damaged files: every kind of damage is one PolicyLoadError naming the file.

A fuzz-style table: truncated, empty and random files, wrong keys, wrong types, wrong dtypes and
shapes, and small configs that ask for huge networks (refused before the memory is taken).
"""

from __future__ import annotations

import json
import random
import re
import resource
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file

from models.io import PolicyLoadError, load_policy, save_policy
from tests.models.policy_factories import POLICY_FACTORIES

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """One saved policy of each structural kind: an MLP (BBB), the batched ensemble, a GP."""
    root = tmp_path_factory.mktemp("policies")
    paths = {}
    for name in ("bbb", "ensemble", "exact_gp"):
        policy = POLICY_FACTORIES[name].fitted(input_dim=3, action_dim=2, dtype=torch.float64)
        paths[name] = save_policy(policy, root / name)
    return paths


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for name in ("policy.json", "weights.safetensors"):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def _edit_config(edit):
    def damage(path: Path) -> Path:
        meta = json.loads((path / "policy.json").read_text())
        edit(meta)
        (path / "policy.json").write_text(json.dumps(meta))
        return path / "policy.json"

    return damage


def _write(name: str, data):
    def damage(path: Path) -> Path:
        target = path / name
        original = target.read_bytes()
        target.write_bytes(data(original) if callable(data) else data)
        return target

    return damage


def _random_bytes(n: int) -> bytes:
    return random.Random(n).randbytes(n)


def _header(path: Path) -> dict:
    raw = (path / "weights.safetensors").read_bytes()
    return json.loads(raw[8 : 8 + int.from_bytes(raw[:8], "little")])


def _rewrite_header(edit):
    """Replace the weights' header by an edited one, keeping the data bytes."""

    def damage(path: Path) -> Path:
        target = path / "weights.safetensors"
        raw = target.read_bytes()
        length = int.from_bytes(raw[:8], "little")
        header = json.loads(raw[8 : 8 + length])
        edit(header)
        text = json.dumps(header).encode()
        target.write_bytes(len(text).to_bytes(8, "little") + text + raw[8 + length :])
        return target

    return damage


def _resave(edit):
    """Replace the weights by an edited copy of the valid policy's state."""

    def damage(path: Path) -> Path:
        state = {k: v.clone() for k, v in load_policy(path).state_dict().items()}
        save_file(edit(state), str(path / "weights.safetensors"))
        return path / "weights.safetensors"

    return damage


def _grow_first_vector(state: dict) -> dict:
    """The state with its first floating vector one entry longer (dtype kept)."""
    name = next(k for k, v in state.items() if v.is_floating_point() and v.ndim == 1)
    return {**state, name: torch.cat([state[name], state[name][:1]])}


def _first_tensor(header: dict) -> str:
    return sorted(k for k in header if k != "__metadata__")[0]


def _set_model(key, value):
    def edit(meta):
        meta["config"]["model" if "model" in meta["config"] else "config"][key] = value

    return edit


# (id, policy kind, damage, message): the damage returns the file it damaged.
CASES = [
    ("json-empty", "bbb", _write("policy.json", b""), "is not valid JSON"),
    ("json-truncated", "bbb", _write("policy.json", lambda b: b[: len(b) // 2]), "not valid JSON"),
    ("json-random", "bbb", _write("policy.json", _random_bytes(300)), "is not valid JSON"),
    ("json-deep", "bbb", _write("policy.json", b"[" * 100_000), "is not valid JSON"),
    ("json-a-number", "bbb", _write("policy.json", b"3"), "must hold a JSON object, got int"),
    (
        "json-too-large",
        "bbb",
        _write("policy.json", lambda b: b + b" " * (16 * 2**20)),
        "more than a policy config can be",
    ),
    (
        "format-version-true",
        "bbb",
        _edit_config(lambda m: m.update(format_version=True)),
        "unsupported format version True",
    ),
    (
        "unknown-top-key",
        "bbb",
        _edit_config(lambda m: m.update(extra=1)),
        r"unknown keys \['extra'",
    ),
    (
        "unknown-config-key",
        "bbb",
        _edit_config(lambda m: m["config"].update(extra=1)),
        r"unknown keys \['extra'\] in config",
    ),
    (
        "unknown-model-key",
        "bbb",
        _edit_config(_set_model("depth", 3)),
        r"unknown saved config fields \['depth'\]",
    ),
    (
        "input-dim-a-string",
        "bbb",
        _edit_config(lambda m: m["config"].update(input_dim="3")),
        r"input_dim must be an integer >= 1, got '3' \(str\)",
    ),
    (
        "input-dim-a-float",
        "ensemble",
        _edit_config(lambda m: m["config"].update(input_dim=3.0)),
        "input_dim",
    ),
    (
        "hidden-sizes-floats",
        "bbb",
        _edit_config(_set_model("hidden_sizes", [16.5])),
        "'hidden_sizes' must be",
    ),
    ("activation-a-number", "bbb", _edit_config(_set_model("activation", 5)), "'activation' must"),
    (
        "learn-noise-an-int",
        "bbb",
        _edit_config(_set_model("learn_noise", 1)),
        "'learn_noise' must be bool",
    ),
    (
        "kernel-unknown",
        "exact_gp",
        _edit_config(_set_model("kernel", "cubic")),
        "'kernel' must be",
    ),
    (
        "dtype-unknown",
        "bbb",
        _edit_config(lambda m: m["config"].update(dtype="float16")),
        "unknown dtype 'float16'",
    ),
    (
        "huge-hidden-layers",
        "bbb",
        _edit_config(_set_model("hidden_sizes", [100_000, 100_000])),
        "larger than .* holds",
    ),
    (
        "huge-input-dim",
        "ensemble",
        _edit_config(lambda m: m["config"].update(input_dim=10**9)),
        "larger than .* holds",
    ),
    (
        "huge-ensemble",
        "ensemble",
        _edit_config(_set_model("num_members", 10**7)),
        "larger than .* holds",
    ),
    (
        "huge-gp-data",
        "exact_gp",
        _edit_config(lambda m: m["config"].update(num_train_points=10**9)),
        "larger than .* holds",
    ),
    (
        "many-small-layers",
        "bbb",
        _edit_config(_set_model("hidden_sizes", [1] * 20_000)),
        "larger than .* holds",
    ),
    ("weights-empty", "bbb", _write("weights.safetensors", b""), "not a readable safetensors"),
    (
        "weights-truncated",
        "bbb",
        _write("weights.safetensors", lambda b: b[: len(b) - 9]),
        "not a readable safetensors",
    ),
    (
        "weights-random",
        "bbb",
        _write("weights.safetensors", _random_bytes(4096)),
        "not a readable safetensors",
    ),
    (
        "weights-header-length-huge",
        "bbb",
        _write("weights.safetensors", lambda b: (2**62).to_bytes(8, "little") + b[8:]),
        "not a readable safetensors",
    ),
    (
        "weights-header-not-json",
        "bbb",
        _write("weights.safetensors", lambda b: b[:8] + b"\xff" * (len(b) - 8)),
        "not a readable safetensors",
    ),
    (
        "weights-shape-huge",
        "bbb",
        _rewrite_header(lambda h: h[_first_tensor(h)].update(shape=[10**6, 10**6])),
        "not a readable safetensors",
    ),
    (
        "weights-offsets-overlap",
        "bbb",
        _rewrite_header(
            lambda h: [
                h[k].update(data_offsets=[0, h[k]["data_offsets"][1] - h[k]["data_offsets"][0]])
                for k in h
                if k != "__metadata__"
            ]
        ),
        "not a readable safetensors",
    ),
    (
        "weights-dtype-unknown",
        "bbb",
        _rewrite_header(lambda h: h[_first_tensor(h)].update(dtype="C128")),
        "unknown dtype 'C128'",
    ),
    (
        "weights-float32",
        "bbb",
        _resave(
            lambda state: {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
        ),
        r"stores .* as torch.float32, but .* holds torch.float64",
    ),
    (
        "weights-shape-wrong",
        "bbb",
        _resave(_grow_first_vector),
        "size mismatch for",
    ),
    (
        "weights-tensor-missing",
        "bbb",
        _resave(lambda state: dict(list(state.items())[1:])),
        r"Missing keys \['",
    ),
    (
        "weights-tensor-extra",
        "bbb",
        _resave(lambda state: {**state, "extra": torch.zeros(2)}),
        r"unexpected keys \['extra'\]",
    ),
    ("policy-json-missing", "bbb", lambda p: (p / "policy.json").unlink() or p, "not a saved"),
]


@pytest.mark.parametrize(
    ("kind", "damage", "message"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_damage_is_one_error_naming_the_file(saved, tmp_path, kind, damage, message):
    path = _copy(saved[kind], tmp_path / "policy")
    damaged = damage(path)
    with pytest.raises(PolicyLoadError) as info:
        load_policy(path)
    text = str(info.value)
    assert text.startswith("load_policy: ") and str(damaged) in text, text
    assert re.search(message, text), text
    assert info.value.path == damaged
    assert isinstance(info.value, ValueError)


def test_the_undamaged_copies_load(saved, tmp_path):
    for kind, src in saved.items():
        assert load_policy(_copy(src, tmp_path / kind)).state_dict().keys()


def test_a_huge_request_is_refused_before_the_memory_is_taken(saved, tmp_path):
    """In a process limited to 4 GiB of address space, a config asking for a 10^10-weight
    network is refused with the budget's message, not a MemoryError."""
    path = _copy(saved["bbb"], tmp_path / "policy")
    _edit_config(_set_model("hidden_sizes", [100_000, 100_000]))(path)
    code = (
        "import resource, sys\n"
        f"resource.setrlimit(resource.RLIMIT_AS, ({4 * 2**30}, {resource.RLIM_INFINITY}))\n"
        "import inference\n"
        "from models.io import PolicyLoadError, load_policy\n"
        "try:\n"
        f"    load_policy({str(path)!r})\n"
        "except PolicyLoadError as err:\n"
        "    print(err)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "larger than" in done.stdout and "policy.json" in done.stdout, done.stdout
