"""The content-keyed cache: keys from content, one computation under concurrent workers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from studies.cache import ContentCache, fingerprint

ROOT = Path(__file__).resolve().parents[2]


def test_fingerprints_follow_content_not_identity():
    a = np.arange(6.0).reshape(2, 3)
    assert fingerprint("fit", {"x": 1, "y": a}) == fingerprint("fit", {"y": a.copy(), "x": 1})
    assert fingerprint(a) != fingerprint(a.reshape(3, 2))
    assert fingerprint(a) != fingerprint(a.astype(np.float32))
    assert fingerprint(1) != fingerprint(1.5) and fingerprint(float("nan")) == fingerprint(
        float("nan")
    )
    frame = pd.DataFrame({"a": [1, 2]})
    assert fingerprint(frame) == fingerprint(frame.copy())
    assert fingerprint(frame) != fingerprint(pd.DataFrame({"a": [1, 3]}))
    with pytest.raises(TypeError, match="cannot fingerprint"):
        fingerprint(object())


def test_a_second_request_is_served_from_disk(tmp_path):
    calls = []

    def compute():
        calls.append(1)
        return {"x": np.arange(3)}

    first = ContentCache(tmp_path)
    assert first.arrays("demo", {"seed": 0}, compute)["x"].tolist() == [0, 1, 2]
    second = ContentCache(tmp_path)  # another run, another process: the same entry
    assert second.arrays("demo", {"seed": 0}, compute)["x"].tolist() == [0, 1, 2]
    assert len(calls) == 1 and (first.misses, second.hits) == (1, 1)
    second.arrays("demo", {"seed": 1}, compute)
    assert len(calls) == 2
    frames = second.frames("tables", [1], lambda: {"t": pd.DataFrame({"a": [1.5]})})
    assert frames["t"]["a"].tolist() == [1.5]
    assert second.json("summary", [1], lambda: {"v": 2}) == {"v": 2}


def test_a_failed_computation_stores_nothing(tmp_path):
    cache = ContentCache(tmp_path)

    def broken():
        raise RuntimeError("fit diverged")

    with pytest.raises(RuntimeError, match="diverged"):
        cache.arrays("demo", [0], broken)
    entry = cache._entry("demo", cache.key("demo", [0]))
    assert not entry.exists() and not list(tmp_path.rglob("*.tmp"))
    assert cache.arrays("demo", [0], lambda: {"x": np.zeros(1)})["x"].tolist() == [0.0]


WORKER = """
import sys, time
from pathlib import Path
import numpy as np
from studies.cache import ContentCache

root, log = Path(sys.argv[1]), Path(sys.argv[2])

def compute():
    with log.open("a") as f:
        f.write("computed\\n")
    time.sleep(1.0)
    return {"x": np.arange(4)}

print(ContentCache(root).arrays("fit", {"seed": 7}, compute)["x"].sum())
"""


def test_concurrent_workers_compute_an_entry_once(tmp_path):
    log = tmp_path / "log.txt"
    args = [sys.executable, "-c", WORKER, str(tmp_path / "cache"), str(log)]
    workers = [
        subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, text=True) for _ in range(3)
    ]
    outputs = [w.communicate(timeout=120)[0].strip() for w in workers]
    assert outputs == ["6", "6", "6"]
    assert log.read_text().count("computed") == 1
