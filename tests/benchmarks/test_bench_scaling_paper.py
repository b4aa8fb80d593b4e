"""The paper-profile estimate of the scaling study: which measured trial fills each cell."""

from __future__ import annotations

import pytest

from benchmarks.bench_scaling_paper import cell_time, estimate
from studies.config import resolve_config
from studies.registry import get_study


def _cell(domain: str, family: str, n: int, seconds: float) -> tuple[str, dict]:
    return f"{domain}/{family}/{n}", {"cpu_s": seconds, "wall_s": 2 * seconds}


CELLS = dict(
    [
        _cell("SlidingBlock", "bbb", 2000, 10.0),
        _cell("SlidingBlock", "bbb", 20000, 80.0),
        _cell("SlidingBlock", "exact_gp", 2000, 40.0),
        _cell("SlidingBlock", "exact_gp", 20000, 20.0),
        _cell("Swimmer", "bbb", 2000, 30.0),
        _cell("Swimmer", "exact_gp", 2000, 100.0),
    ]
)


def test_a_cell_is_measured_or_scaled_from_the_sliding_blocks_growth():
    assert cell_time(CELLS, "Swimmer", "exact_gp", 2000) == (100.0, "measured")
    # n = 20,000 on Swimmer: its n = 2,000 trial times the sliding block's 20,000 / 2,000 ratio.
    value, rule = cell_time(CELLS, "Swimmer", "exact_gp", 20000)
    assert value == pytest.approx(100.0 * 20.0 / 40.0) and "growth" in rule
    # A family never measured on Swimmer: its BBB trial times the sliding block's family / BBB.
    without = {key: cell for key, cell in CELLS.items() if key != "Swimmer/exact_gp/2000"}
    value, rule = cell_time(without, "Swimmer", "exact_gp", 2000)
    assert value == pytest.approx(30.0 * 40.0 / 10.0) and "BBB" in rule
    # ... where the sliding block's own cell may itself be scaled (MC-dropout at 20,000 by BBB's
    # growth), so a family measured once fills every domain and n.
    cells = {**CELLS, **dict([_cell("SlidingBlock", "mc_dropout", 2000, 6.0)])}
    value, _ = cell_time(cells, "Swimmer", "mc_dropout", 20000)
    assert value == pytest.approx(30.0 * 8.0 * (6.0 * 8.0) / 80.0)
    assert cell_time(CELLS, "Furuta", "bbb", 2000) is None
    # MC-dropout trains epochs like BBB: without its own growth it takes BBB's.
    cells = {**CELLS, **dict([_cell("Swimmer", "mc_dropout", 2000, 5.0)])}
    value, _ = cell_time(cells, "Swimmer", "mc_dropout", 20000)
    assert value == pytest.approx(5.0 * 80.0 / 10.0)


def test_the_estimate_counts_every_k_and_seed_and_lists_what_it_could_not_fill():
    study = get_study("scaling")
    config = resolve_config(
        study.config_class,
        profile=study.profiles["paper"],
        sets=[("domains", ["Swimmer"]), ("swimmer.families", ["bbb", "exact_gp", "mc_dropout"])],
    )
    result = estimate(config, CELLS)
    per_trial = 30.0 + 100.0 + 30.0 * 8.0 + 100.0 * 0.5  # bbb and exact_gp at 2,000 and 20,000
    seeds_and_windows = config.num_seeds * len(config.swimmer.windows)
    assert result["total_s"] == pytest.approx(per_trial * seeds_and_windows)
    assert result["total_wall_s"] == pytest.approx(2 * result["total_s"])
    # n = 200 was measured nowhere, and mc_dropout nowhere at all.
    assert "Swimmer/bbb/200" in result["unfilled_cells"]
    assert "Swimmer/mc_dropout/2000" in result["unfilled_cells"]
    assert result["num_trials"] == 3 * 3 * 3 * config.num_seeds
