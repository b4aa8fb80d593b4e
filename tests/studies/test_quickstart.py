"""The main job (``make run``: ``python -m studies.quickstart``) on a reduced setting."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from studies import quickstart


@pytest.mark.slow
def test_quickstart_prints_both_tables_and_writes_the_csv_and_the_run_file(tmp_path, capsys):
    out = tmp_path / "sub" / "quickstart.csv"
    run_file = tmp_path / "runs" / "run.json"
    families = ["exact GP", "deep ensemble"]
    argv = ["--num-episodes", "1", "--families", *families, "--out", str(out)]
    assert quickstart.main([*argv, "--run-file", str(run_file)]) == 0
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

    # The run file names its machine and arguments and prints the same tables.
    run = json.loads(run_file.read_text())
    assert run["arguments"] == {"seed": 0, "num_episodes": 1, "families": families}
    assert run["machine"]["cpu_model"] and run["machine"]["cpu_count"] >= 1
    assert run["packages"]["torch"] and "commit" in run["git"]
    assert run["command"].startswith("python -m studies.quickstart --num-episodes 1")
    pd.testing.assert_frame_equal(quickstart.run_table(run), table, check_exact=False)
    assert quickstart.main(["--from-run-file", str(run_file)]) == 0
    assert capsys.readouterr().out == printed


def test_every_family_has_a_quick_fit():
    assert tuple(quickstart.quick_policies()) == quickstart.FAMILIES


def test_run_quickstart_refuses_unknown_and_repeated_families():
    with pytest.raises(ValueError, match="unknown policy families"):
        quickstart.run_quickstart(families=["no such policy"])
    with pytest.raises(ValueError, match="repeated"):
        quickstart.run_quickstart(families=["BBB", "BBB"])


def test_quickstart_refuses_bad_arguments_before_any_work(capsys, tmp_path):
    cases = [
        (["--families", "no such policy"], "--families: invalid choice: 'no such policy'"),
        (["--families", "BBB", "BBB"], "--families: 'BBB' given more than once"),
        (["--num-episodes", "0"], "--num-episodes: must be an integer in [1, 1000], got 0"),
        (["--out", str(tmp_path)], "must end in .csv"),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit) as exit_info:
            quickstart.main(argv)
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{", "is not a readable run file"),
        ('{"kind": "other"}', "is not a quickstart run file"),
        ('{"kind": "unsure.quickstart-run", "format_version": 9}', "unsupported format version"),
        ('{"kind": "unsure.quickstart-run", "format_version": 1, "rows": []}', "no table rows"),
    ],
)
def test_a_bad_run_file_is_refused_in_one_line(tmp_path, capsys, content, message):
    path = tmp_path / "run.json"
    path.write_text(content)
    with pytest.raises(SystemExit) as exit_info:
        quickstart.main(["--from-run-file", str(path)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and str(path) in err, err
