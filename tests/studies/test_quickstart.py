"""The main job (``make run``: ``python -m studies.quickstart``) on a reduced setting."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from studies import quickstart


@pytest.mark.slow
def test_quickstart_prints_both_tables_and_writes_the_csv(tmp_path, capsys):
    out = tmp_path / "sub" / "quickstart.csv"
    families = ["exact GP", "deep ensemble"]
    argv = ["--num-episodes", "1", "--families", *families, "--out", str(out)]
    assert quickstart.main(argv) == 0
    printed = capsys.readouterr().out
    assert "mean sigma_t / mean sigma_t at the training mass" in printed
    assert "episode cost / the optimal cost (finite-horizon LQR)" in printed
    for name in families:
        assert name in printed
    table = pd.read_csv(out)
    assert list(dict.fromkeys(table["policy"])) == families
    assert sorted(table["mass"].unique()) == sorted(quickstart.EVAL_MASSES)
    assert np.isfinite(table.select_dtypes("number").to_numpy()).all()
    at_training = table[table["in_training_data"]]
    np.testing.assert_allclose(at_training["sigma_ratio_to_training"], 1.0)
    # The reference is the exact optimum of each episode, so no policy beats it.
    cost_ratio = table["mean_reward"] / table["optimal_mean_reward"]
    assert (cost_ratio >= 1.0 - 1e-9).all()
    # Both families' uncertainty grows far from the training mass (mass 5 vs 65).
    far = table[table["mass"] == 5.0]
    assert (far["sigma_ratio_to_training"] > 1.5).all()


def test_quickstart_refuses_bad_arguments(capsys):
    with pytest.raises(SystemExit) as exit_info:
        quickstart.main(["--families", "no such policy"])
    assert exit_info.value.code == 2
    assert "unknown policy families" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        quickstart.main(["--num-episodes", "0"])
    assert exit_info.value.code == 2
    assert "--num-episodes >= 1" in capsys.readouterr().err
