"""The rotating-rounds timing helper of the benchmarks: order, counts and ratios, not speed."""

from __future__ import annotations

import pytest

from benchmarks.timing import RotatingTimes, command_line, time_rotating


def test_every_variant_is_timed_once_per_round_in_rotating_order():
    order: list[str] = []
    fns = {name: (lambda name=name: order.append(name)) for name in ("a", "b", "c")}
    times = time_rotating(fns, rounds=4, calls={"a": 1, "b": 1, "c": 1})

    # No warm-up or calibration for variants given a number of calls: one call per round each.
    assert order == ["a", "b", "c", "b", "c", "a", "c", "a", "b", "a", "b", "c"]
    assert times.rounds == 4 and times.calls_per_block == {"a": 1, "b": 1, "c": 1}
    assert all(len(t) == 4 and min(t) > 0 for t in times.per_round.values())


def test_calibrated_blocks_and_warm_up():
    calls = {"fast": 0}

    def fast() -> None:
        calls["fast"] += 1

    times = time_rotating({"fast": fast}, rounds=3, block_seconds=0.002, warmup=2)
    number = times.calls_per_block["fast"]
    assert number > 1  # a trivial call: many per block
    assert calls["fast"] >= 2 + 3 * number  # warm-up, calibration, then 3 blocks


def test_ratio_of_medians_and_median_of_rounds():
    times = RotatingTimes(
        rounds=3,
        block_seconds=0.01,
        calls_per_block={"slow": 1, "fast": 10},
        per_round={"slow": [10.0, 30.0, 20.0], "fast": [1.0, 2.0, 4.0]},
    )
    assert times.medians() == {"slow": 20.0, "fast": 2.0}
    ratio = times.ratio("slow", "fast")
    assert ratio["of_medians"] == 10.0
    assert ratio["median_of_rounds"] == 10.0  # rounds: 10, 15, 5
    assert (ratio["min_of_rounds"], ratio["max_of_rounds"]) == (5.0, 15.0)
    saved = times.to_json()
    assert saved["rounds"] == 3 and saved["seconds_per_round"]["fast"] == [1.0, 2.0, 4.0]


def test_arguments_are_checked_and_the_command_is_recorded():
    with pytest.raises(ValueError, match="rounds"):
        time_rotating({"a": lambda: None}, rounds=0)
    with pytest.raises(ValueError, match="unknown variants"):
        time_rotating({"a": lambda: None}, rounds=1, calls={"b": 1})
    assert command_line("python -m benchmarks.x", ["--quick"]) == "python -m benchmarks.x --quick"
    assert command_line("python -m benchmarks.x", []) == "python -m benchmarks.x"
