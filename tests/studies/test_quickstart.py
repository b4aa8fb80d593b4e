"""The main job (``make run``: ``python -m studies.quickstart``) on a reduced setting."""

from __future__ import annotations

import json
import re
from pathlib import Path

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


# -- the README's quickstart figures ------------------------------------------------------------
ROOT = Path(__file__).resolve().parents[2]
RUN_FILES = sorted((ROOT / "reports" / "quickstart").glob("seed-*.json"))


def readme_main_job_block() -> str:
    """The tables the README prints under ``$ python -m studies.quickstart``."""
    text = (ROOT / "README.md").read_text()
    match = re.search(r"```text\n\$ python -m studies\.quickstart\n(.*?)```", text, flags=re.S)
    assert match, "the README shows a run of the quickstart example"
    return match.group(1).rstrip("\n")


def test_the_readme_prints_the_committed_seed_0_run_file():
    run = quickstart.read_run_file(ROOT / "reports" / "quickstart" / "seed-0.json")
    assert run["arguments"] == {"seed": 0, "num_episodes": 6, "families": list(quickstart.FAMILIES)}
    assert readme_main_job_block() == quickstart.format_summary(quickstart.run_table(run))
    text = (ROOT / "README.md").read_text()
    assert "reports/quickstart/seed-0.json" in text and run["machine"]["cpu_model"] in text


def test_three_seeds_are_committed_and_name_their_machine():
    assert [p.name for p in RUN_FILES] == ["seed-0.json", "seed-1.json", "seed-2.json"]
    for i, path in enumerate(RUN_FILES):
        run = quickstart.read_run_file(path)
        assert run["arguments"]["seed"] == i
        assert run["machine"]["cpu_model"] and run["git"]["commit"] and not run["git"]["dirty"]


def _ratios(path: Path) -> pd.DataFrame:
    table = quickstart.run_table(quickstart.read_run_file(path))
    return table.assign(cost=table["mean_reward"] / table["optimal_mean_reward"]).pivot_table(
        index="policy", columns="mass", values=["sigma_ratio_to_training", "cost"]
    )


@pytest.mark.parametrize("path", RUN_FILES, ids=[p.stem for p in RUN_FILES])
def test_the_readme_conclusions_hold_in_every_committed_seed(path):
    """Each statement of the README's list under the quickstart table, against one seed's run."""
    r = _ratios(path)
    sigma, cost = r["sigma_ratio_to_training"], r["cost"]
    # Mass 5: every policy fails badly and its uncertainty is above the training level.
    assert (cost[5.0] >= 9.0).all() and (cost[5.0] <= 3400.0).all()
    assert (sigma[5.0] >= 1.2).all()
    # Mass 10: every policy costs 2.3 to 4.4 times the optimum ...
    assert cost[10.0].between(2.25, 4.45).all()
    # ... the deep ensemble's and the sparse GP's uncertainty rise, BBB's barely ...
    assert sigma.loc["deep ensemble", 10.0] >= 2.65 and sigma.loc["sparse GP", 10.0] >= 1.35
    assert sigma.loc["BBB", 10.0] <= 1.275
    # ... and three families' fall below their training level.
    for family in ("MC-dropout", "thakur2019 (25 members)", "exact GP"):
        assert 0.565 <= sigma.loc[family, 10.0] < 0.935
    # Mass 100: 7% to 10% above the optimum, uncertainty above the training level.
    assert cost[100.0].between(1.065, 1.105).all()
    assert (sigma[100.0] >= 1.085).all()
