"""bench_gp's comparison with a baseline revision of the exact-GP loss."""

from __future__ import annotations

import pytest


def test_the_baseline_step_is_timed_beside_todays_and_leaves_todays_fit_registered():
    import inference.gp
    from benchmarks import bench_gp
    from inference.fit import fit
    from models.gp import ExactGPPolicy, SparseGPPolicy

    rows: list[dict] = []
    result = bench_gp.bench_against_baseline(
        "HEAD", ((40, 3),), ("rbf", "matern12"), 2, rows.append
    )
    assert result == rows and [r["kernel"] for r in rows] == ["rbf", "matern12"]
    for row in rows:
        assert row["n"] == 40 and row["input_dim"] == 3 and row["baseline_rev"] == "HEAD"
        assert row["today_step_s"] > 0 and row["baseline_step_s"] > 0
        assert row["loss_difference"] == pytest.approx(0.0, abs=1e-9)
        assert len(row["times"]["seconds_per_round"]["baseline"]) == 2
    # Loading the old file re-registered its fit routines; today's are back.
    assert fit.dispatch(ExactGPPolicy) is inference.gp.fit_exact_gp
    assert fit.dispatch(SparseGPPolicy) is inference.gp.fit_sparse_gp
    table = bench_gp.format_table(
        {
            "meta": {"quick": False},
            "machine": {"torch_threads": 1},
            "exact_gp_step_vs_baseline": rows,
        }
    )
    assert "today against a baseline revision" in table and "(baseline HEAD)" in table
    assert "Sparse variational GP" not in table  # --baseline-only: no other section
