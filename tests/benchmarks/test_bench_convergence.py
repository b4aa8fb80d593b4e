"""The step-budget benchmark: a cell is the family's fit at the given budget, scored on held-out
windows, and the output file gathers cells across calls."""

from __future__ import annotations

import json

import pytest

from benchmarks.bench_convergence import main


def test_cells_score_each_budget_and_a_second_call_adds_to_the_file(tmp_path, capsys):
    out = tmp_path / "convergence.json"
    argv = ["--domains", "SlidingBlock", "--families", "bbb", "--profile", "smoke"]
    assert main([*argv, "--steps", "5", "40", "--out", str(out)]) == 0
    assert main([*argv, "--steps", "40", "--contexts", "2", "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    cells = record["cells"]
    assert set(cells) == {
        "SlidingBlock/bbb/1/5/0",
        "SlidingBlock/bbb/1/40/0",
        "SlidingBlock/bbb/2/40/0",
    }
    short, longer = cells["SlidingBlock/bbb/1/5/0"], cells["SlidingBlock/bbb/1/40/0"]
    # Exactly the budget's steps, whatever the data; more data from more contexts.
    assert (short["steps_taken"], longer["steps_taken"]) == (5, 40)
    assert cells["SlidingBlock/bbb/2/40/0"]["num_windows"] > longer["num_windows"]
    # Forty steps fit the expert better than five on held-out windows.
    assert longer["validation_nmse"] < short["validation_nmse"]
    assert len(longer["loss_curve"]) == len(longer["loss_curve_steps"]) <= 50
    assert len(record["commands"]) == 2 and "machine" in record
    assert "val nMSE" in capsys.readouterr().out
    # The summary pools seeds: one row per (domain, family, contexts, steps).
    assert main(["--summary", "--out", str(out)]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| Sliding")]
    assert len(rows) == 3
    assert rows[0].split(" | ")[:5] == [
        "| SlidingBlock",
        "bbb",
        "1",
        str(short["num_windows"]),
        "5",
    ]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--domains", "Nope", "--families", "bbb", "--steps", "5"], "invalid choice"),
        (["--domains", "SlidingBlock", "--families", "bbb", "--steps", "0"], "--steps"),
        (["--domains", "SlidingBlock", "--steps", "5"], "required: --families"),
        (["--summary", "--out", "nowhere/convergence.json"], "does not exist"),
    ],
)
def test_bad_arguments_are_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2 and message in capsys.readouterr().err
