"""The envs loaders on damaged files: every kind of damage is one LoadError naming the file.

A fuzz-style table per loader (episodes as ``.npz`` and Parquet, the committed experts):
missing, empty, truncated and random files, wrong keys, wrong dtypes and shapes, and headers or
metadata that declare sizes the file cannot hold.
"""

from __future__ import annotations

import io
import json
import random
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from safetensors.numpy import load_file, save_file

from envs.demonstrations import load_episodes_parquet, save_episodes_parquet
from envs.episodes import Episode, load_episodes, save_episodes
from envs.errors import LoadError
from envs.experts import list_expert_paths, load_expert


def make_episodes() -> list[Episode]:
    rng = np.random.default_rng(0)
    episodes = []
    for i, steps in enumerate((3, 0, 2)):
        actions = rng.normal(size=(steps, 2))
        episodes.append(
            Episode(
                observations=rng.normal(size=(steps + 1, 4)),
                actions=actions,
                rewards=rng.normal(size=steps),
                context_id=f"Block[mass={i}]",
                seed=None if i == 1 else i,
                terminated=i == 2,
                expert_actions=actions + 1.0 if i == 0 else None,
            )
        )
    return episodes


def _random_bytes(n: int) -> bytes:
    return random.Random(n).randbytes(n)


def _overwrite(data):
    def damage(path: Path) -> Path:
        path.write_bytes(data(path.read_bytes()) if callable(data) else data)
        return path

    return damage


def _remove(path: Path) -> Path:
    path.unlink()
    return path


# -- .npz ----------------------------------------------------------------------------------------
def _npz_members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def _write_npz(path: Path, members: dict[str, bytes]) -> None:
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def _npy_array(data: bytes) -> np.ndarray:
    return np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)


def _edit_npz(edit):
    """Rewrite the file with ``edit(members)`` applied to its ``name.npy -> bytes`` members."""

    def damage(path: Path) -> Path:
        members = _npz_members(path)
        edit(members)
        _write_npz(path, members)
        return path

    return damage


def _set_array(name: str, value):
    def edit(members):
        old = _npy_array(members[f"{name}.npy"])
        members[f"{name}.npy"] = _npy(value(old) if callable(value) else value)

    return _edit_npz(edit)


def _edit_meta(edit):
    def change(members):
        meta = json.loads(_npy_array(members["meta_json.npy"]).tobytes())
        meta = edit(meta) or meta
        raw = json.dumps(meta).encode() if not isinstance(meta, bytes) else meta
        members["meta_json.npy"] = _npy(np.frombuffer(raw, dtype=np.uint8))

    return _edit_npz(change)


def _lying_header(members):
    """observations.npy declares 10^12 x 4 float64 (32 TB) over a few bytes of data."""
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": "<f8", "fortran_order": False, "shape": (10**12, 4)}
    )
    members["observations.npy"] = buffer.getvalue() + b"\0" * 64


NPZ_CASES = [
    ("missing", _remove, "no such file"),
    ("empty", _overwrite(b""), "not a readable .npz"),
    ("truncated", _overwrite(lambda b: b[: len(b) // 2]), "not a readable .npz"),
    ("truncated-tail", _overwrite(lambda b: b[:-30]), "not a readable .npz"),
    ("random", _overwrite(_random_bytes(2000)), "not a readable .npz"),
    ("text", _overwrite(b"observations,actions\n1,2\n"), "not a readable .npz"),
    (
        "flipped-bytes",
        _overwrite(lambda b: b[:200] + bytes(x ^ 0xFF for x in b[200:400]) + b[400:]),
        "not a readable .npz|invalid",
    ),
    (
        "array-missing",
        _edit_npz(lambda m: m.pop("rewards.npy")),
        r"missing arrays \['rewards.npy'\]",
    ),
    (
        "array-extra",
        _edit_npz(lambda m: m.update({"x.npy": _npy(np.zeros(2))})),
        r"unexpected \['x.npy'\]",
    ),
    ("member-not-npy", _edit_npz(lambda m: m.update({"rewards.npy": b"junk"})), "not a readable"),
    ("huge-declared-shape", _edit_npz(_lying_header), r"declares observations of shape"),
    ("float32", _set_array("observations", lambda a: a.astype(np.float32)), "as float32"),
    ("strings", _set_array("actions", np.array(["a", "b"])), "stores actions as <U1"),
    ("lengths-float", _set_array("num_steps", lambda a: a.astype(float)), "num_steps as float64"),
    ("lengths-negative", _set_array("num_steps", np.array([6, -1, 0])), "invalid episode lengths"),
    ("lengths-short", _set_array("num_steps", np.array([3, 0])), "need 3 actions"),
    ("lengths-long", _set_array("num_steps", np.array([3, 0, 2, 1])), "need 6 actions"),
    (
        "lengths-huge",
        _set_array("num_steps", np.array([2**62, 2**62, -(2**63) + 5])),
        "invalid episode lengths",
    ),
    ("rewards-2d", _set_array("rewards", lambda a: a[:, None]), "wrong rank"),
    (
        "labels-shape",
        _set_array("expert_actions", lambda a: a[:, :1]),
        "expert_actions of shape",
    ),
    ("nan", _set_array("observations", lambda a: a * np.nan), "invalid episode 0 .*NaN"),
    (
        "meta-not-json",
        _edit_npz(lambda m: m.update({"meta_json.npy": _npy(np.frombuffer(b"{x", np.uint8))})),
        "invalid metadata JSON",
    ),
    (
        "meta-not-utf8",
        _edit_npz(lambda m: m.update({"meta_json.npy": _npy(np.frombuffer(b"\xff", np.uint8))})),
        "invalid metadata JSON",
    ),
    ("meta-a-list", _edit_meta(lambda m: [m]), "has metadata list"),
    ("meta-key-missing", _edit_meta(lambda m: m.pop("seeds") and None), "expected the keys"),
    ("meta-key-extra", _edit_meta(lambda m: m.update(extra=1)), "expected the keys"),
    ("meta-version", _edit_meta(lambda m: m.update(format_version=1)), "format version 1"),
    ("meta-list-short", _edit_meta(lambda m: m["seeds"].pop() and None), "lists 2 seeds for 3"),
    (
        "meta-context-ids-ints",
        _edit_meta(lambda m: m.update(context_ids=[1, 2, 3])),
        "context_ids that are not all strings",
    ),
    (
        "meta-seeds-bools",
        _edit_meta(lambda m: m.update(seeds=[True, None, 2])),
        "seeds that are not all ints",
    ),
    (
        "meta-terminated-ints",
        _edit_meta(lambda m: m.update(terminated=[0, 0, 1])),
        "terminated that are not all bools",
    ),
    (
        "meta-flags-a-dict",
        _edit_meta(lambda m: m.update(has_expert_actions={})),
        "has_expert_actions that are not all bools",
    ),
]


@pytest.mark.parametrize(
    ("damage", "message"), [c[1:] for c in NPZ_CASES], ids=[c[0] for c in NPZ_CASES]
)
def test_load_episodes_turns_damage_into_one_error(tmp_path, damage, message):
    path = save_episodes(make_episodes(), tmp_path / "episodes.npz")
    damage(path)
    with pytest.raises(LoadError) as info:
        load_episodes(path)
    _check_error(info.value, "load_episodes", path, message)


def test_load_episodes_reads_its_own_file(tmp_path):
    episodes = make_episodes()
    loaded = load_episodes(save_episodes(episodes, tmp_path / "episodes.npz"))
    _check_same(episodes, loaded)


# -- Parquet -------------------------------------------------------------------------------------
def _edit_parquet(edit_table=None, edit_meta=None):
    def damage(path: Path) -> Path:
        table = pq.read_table(path)
        meta = json.loads(table.schema.metadata[b"unsure"])
        if edit_table is not None:
            table = edit_table(table)
        if edit_meta is not None:
            meta = edit_meta(meta) or meta
        raw = meta if isinstance(meta, bytes) else json.dumps(meta).encode()
        pq.write_table(table.replace_schema_metadata({"unsure": raw}), path)
        return path

    return damage


def _set_column(name: str, values):
    def edit(table: pa.Table) -> pa.Table:
        i = table.schema.get_field_index(name)
        column = values(table.column(name)) if callable(values) else values
        return table.set_column(i, name, column)

    return edit


PARQUET_CASES = [
    ("missing", _remove, "no such file"),
    ("empty", _overwrite(b""), "not a readable Parquet"),
    ("truncated", _overwrite(lambda b: b[: len(b) // 2]), "not a readable Parquet"),
    ("random", _overwrite(_random_bytes(3000)), "not a readable Parquet"),
    ("footer-magic", _overwrite(lambda b: b[:-4] + b"PK\x05\x06"), "not a readable Parquet"),
    (
        "no-metadata",
        lambda p: pq.write_table(pq.read_table(p).replace_schema_metadata({}), p) or p,
        "not an unsure episode file",
    ),
    ("meta-not-json", _edit_parquet(edit_meta=lambda m: b"{x"), "invalid metadata JSON"),
    ("meta-a-list", _edit_parquet(edit_meta=lambda m: [m]), "has metadata list"),
    ("meta-key-missing", _edit_parquet(edit_meta=lambda m: m.pop("format") and None), "keys"),
    ("meta-format", _edit_parquet(edit_meta=lambda m: m.update(format="x")), "unsupported format"),
    (
        "meta-dim-huge",
        _edit_parquet(edit_meta=lambda m: m.update(observation_dim=10**9)),
        r"observation_dim 1000000000, not an integer in \[1, \d+\]",
    ),
    (
        "meta-dim-a-string",
        _edit_parquet(edit_meta=lambda m: m.update(action_dim="2")),
        "action_dim '2'",
    ),
    (
        "meta-dim-small",
        _edit_parquet(edit_meta=lambda m: m.update(observation_dim=3)),
        "does not have the columns",
    ),
    (
        "meta-flags-short",
        _edit_parquet(edit_meta=lambda m: m["has_expert_actions"].pop()),
        "does not hold episodes 0..1",
    ),
    (
        "meta-flags-ints",
        _edit_parquet(edit_meta=lambda m: m.update(has_expert_actions=[1, 0, 0])),
        "not all bools",
    ),
    (
        "column-missing",
        _edit_parquet(edit_table=lambda t: t.drop_columns(["reward"])),
        r"does not have the columns .*reward",
    ),
    (
        "column-extra",
        _edit_parquet(edit_table=lambda t: t.append_column("x", pa.array([0.0] * t.num_rows))),
        r"does not have the columns .*'x'",
    ),
    (
        "column-strings",
        _edit_parquet(edit_table=_set_column("observation_0", lambda c: c.cast(pa.string()))),
        r"does not have the columns .*observation_0",
    ),
    (
        "column-float32",
        _edit_parquet(edit_table=_set_column("reward", lambda c: c.cast(pa.float32()))),
        r"does not have the columns .*reward",
    ),
    (
        "episodes-out-of-order",
        _edit_parquet(
            edit_table=_set_column("episode", lambda c: pa.array(c.to_numpy()[::-1].copy()))
        ),
        "does not hold episodes",
    ),
    (
        "steps-wrong",
        _edit_parquet(edit_table=_set_column("step", lambda c: pa.array(c.to_numpy() * 2))),
        "steps that do not count",
    ),
    (
        "observation-null",
        _edit_parquet(
            edit_table=_set_column(
                "observation_1", lambda c: pa.array([None, *c.to_pylist()[1:]], pa.float64())
            )
        ),
        "invalid episode 0 .*NaN",
    ),
    (
        "episode-null",
        _edit_parquet(
            edit_table=_set_column(
                "episode", lambda c: pa.array([None, *c.to_pylist()[1:]], pa.int64())
            )
        ),
        "nulls in column 'episode'",
    ),
    (
        "no-rows",
        _edit_parquet(edit_table=lambda t: t.slice(0, 0)),
        "has no rows",
    ),
]


@pytest.mark.parametrize(
    ("damage", "message"), [c[1:] for c in PARQUET_CASES], ids=[c[0] for c in PARQUET_CASES]
)
def test_load_episodes_parquet_turns_damage_into_one_error(tmp_path, damage, message):
    path = save_episodes_parquet(make_episodes(), tmp_path / "episodes.parquet")
    damage(path)
    with pytest.raises(LoadError) as info:
        load_episodes_parquet(path)
    _check_error(info.value, "load_episodes_parquet", path, message)


def test_load_episodes_parquet_reads_its_own_file(tmp_path):
    episodes = make_episodes()
    loaded = load_episodes_parquet(save_episodes_parquet(episodes, tmp_path / "e.parquet"))
    _check_same(episodes, loaded)


# -- experts -------------------------------------------------------------------------------------
def _edit_json(edit):
    def damage(path: Path) -> Path:
        data = json.loads(path.read_text())
        data = edit(data) or data
        path.write_text(json.dumps(data))
        return path

    return damage


def _weights(damage):
    """Apply a file damage to the expert's safetensors file instead of its JSON."""

    def apply(path: Path) -> Path:
        return damage(path.with_suffix(".safetensors"))

    return apply


def _edit_tensors(edit):
    def damage(path: Path) -> Path:
        weights = path.with_suffix(".safetensors")
        tensors = dict(load_file(weights))
        save_file(edit(tensors) or tensors, weights)
        return weights

    return damage


EXPERT_CASES = [
    ("json-missing", _remove, "no such file"),
    ("weights-missing", _weights(_remove), "no such file"),
    ("json-empty", _overwrite(b""), "not valid JSON"),
    ("json-truncated", _overwrite(lambda b: b[: len(b) // 2]), "not valid JSON"),
    ("json-random", _overwrite(_random_bytes(500)), "not valid JSON"),
    ("json-a-list", _edit_json(lambda d: [d]), "expected a JSON object"),
    ("version", _edit_json(lambda d: d.update(format_version=2)), "format version 2"),
    ("field-missing", _edit_json(lambda d: d.pop("layers") and None), r"missing fields \['layers'"),
    (
        "dim-a-string",
        _edit_json(lambda d: d.update(observation_dim="17")),
        "observation_dim must be an integer",
    ),
    ("dim-a-float", _edit_json(lambda d: d.update(action_dim=6.0)), "action_dim must be"),
    ("dim-a-bool", _edit_json(lambda d: d.update(action_dim=True)), "action_dim must be"),
    ("dim-zero", _edit_json(lambda d: d.update(action_dim=0)), "action_dim must be"),
    (
        "dim-wrong",  # the weights no longer fit the config: the error names the weights
        lambda p: _edit_json(lambda d: d.update(observation_dim=5))(p).with_suffix(".safetensors"),
        "obs.mean of shape",
    ),
    ("bounds-strings", _edit_json(lambda d: d.update(action_low=["a"])), "must be a number"),
    ("bounds-short", _edit_json(lambda d: d.update(action_low=[0.0])), "action bounds"),
    ("layers-a-dict", _edit_json(lambda d: d.update(layers={})), "layers must be a list"),
    (
        "activation-unknown",
        _edit_json(lambda d: d["layers"][0].update(activation="gelu")),
        "unknown activation 'gelu'",
    ),
    ("params-a-list", _edit_json(lambda d: d.update(context_params=[1])), "context_params must"),
    ("epsilon-negative", _edit_json(lambda d: d.update(observation_epsilon=-1)), "epsilon"),
    ("weights-empty", _weights(_overwrite(b"")), "not a readable safetensors"),
    ("weights-truncated", _weights(_overwrite(lambda b: b[:-7])), "not a readable safetensors"),
    ("weights-random", _weights(_overwrite(_random_bytes(999))), "not a readable safetensors"),
    (
        "weights-header-huge",
        _weights(_overwrite(lambda b: (2**40).to_bytes(8, "little") + b[8:])),
        "not a readable safetensors",
    ),
    (
        "tensor-missing",
        _edit_tensors(lambda t: t.pop("layers.0.weight") is None),
        r"holds the tensors .*its config names",
    ),
    (
        "tensor-extra",
        _edit_tensors(lambda t: t.update(extra=np.zeros(2, np.float32))),
        r"holds the tensors .*'extra'",
    ),
    (
        "tensor-ints",
        _edit_tensors(lambda t: t.update({"layers.0.weight": t["layers.0.weight"].astype(int)})),
        "layers.0.weight as int64, not floating-point",
    ),
    (
        "tensor-nan",
        _edit_tensors(lambda t: t.update({"layers.0.weight": t["layers.0.weight"] * np.nan})),
        "NaN or inf in layers.0.weight",
    ),
    (
        "tensor-shape",
        _edit_tensors(lambda t: t.update({"layers.0.weight": t["layers.0.weight"][:, :-1]})),
        "does not fit its config",
    ),
    (
        "mean-shape",
        _edit_tensors(lambda t: t.update({"obs.mean": t["obs.mean"][:3]})),
        r"obs.mean of shape \(3,\)",
    ),
]


@pytest.fixture(scope="module")
def committed_expert() -> Path:
    """A committed expert with every optional part (normalisation, biases, a learned std)."""
    paths = list_expert_paths("HalfCheetah")
    if not paths:
        pytest.fail("no committed HalfCheetah expert")
    return paths[0]


@pytest.mark.parametrize(
    ("damage", "message"), [c[1:] for c in EXPERT_CASES], ids=[c[0] for c in EXPERT_CASES]
)
def test_load_expert_turns_damage_into_one_error(tmp_path, committed_expert, damage, message):
    path = tmp_path / committed_expert.name
    shutil.copy(committed_expert, path)
    shutil.copy(committed_expert.with_suffix(".safetensors"), path.with_suffix(".safetensors"))
    damaged = damage(path)
    with pytest.raises(LoadError) as info:
        load_expert(path)
    _check_error(info.value, "load_expert", damaged, message)


def test_load_expert_keeps_bad_arguments_a_plain_value_error(committed_expert):
    with pytest.raises(ValueError, match="stochastic experts only") as info:
        load_expert(committed_expert, action_std=0.1)
    assert not isinstance(info.value, LoadError)


# -- helpers -------------------------------------------------------------------------------------
def _check_error(error: LoadError, loader: str, path: Path, message: str) -> None:
    text = str(error)
    assert text.startswith(f"{loader}: {path} "), text
    assert re.search(message, text), text
    assert error.path == path and isinstance(error, ValueError)


def _check_same(episodes: list[Episode], loaded: list[Episode]) -> None:
    assert len(loaded) == len(episodes)
    for a, b in zip(episodes, loaded, strict=True):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.rewards, b.rewards)
        np.testing.assert_array_equal(a.targets, b.targets)
        assert (a.context_id, a.seed, a.terminated) == (b.context_id, b.seed, b.terminated)
        assert (a.expert_actions is None) == (b.expert_actions is None)
