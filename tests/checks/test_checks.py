"""The shared argument checks: a wrong type is a TypeError, a wrong value a ValueError."""

from __future__ import annotations

import ast
import math
import sys
from pathlib import Path

import numpy as np
import pytest

import checks
from checks import (
    MAX_SEED,
    check_bool,
    check_choice,
    check_int,
    check_num_samples,
    check_number,
    check_positive,
    check_seed,
)


@pytest.mark.parametrize("value", [True, np.bool_(False), 1.0, "3", None, [1]])
def test_check_int_refuses_non_integers_with_type_error(value):
    with pytest.raises(TypeError, match=r"Owner: count must be an integer >= 0"):
        check_int("Owner", "count", value, minimum=0)


@pytest.mark.parametrize(("value", "bounds"), [(-1, {"minimum": 0}), (11, {"maximum": 10})])
def test_check_int_refuses_out_of_range_with_value_error(value, bounds):
    with pytest.raises(ValueError, match="Owner: count must be an integer"):
        check_int("Owner", "count", value, **bounds)


def test_check_int_accepts_numpy_integers_and_returns_python_int():
    result = check_int("Owner", "count", np.int64(7), minimum=1, maximum=7)
    assert result == 7 and type(result) is int


@pytest.mark.parametrize("value", [True, "1.5", None, 1j])
def test_check_number_refuses_non_numbers_with_type_error(value):
    with pytest.raises(TypeError, match="Owner: rate must be a number"):
        check_number("Owner", "rate", value)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, np.float64("nan")])
def test_check_number_refuses_non_finite_values(value):
    with pytest.raises(ValueError, match="finite"):
        check_number("Owner", "rate", value)


def test_check_number_allows_inf_only_when_asked_and_never_nan():
    assert check_number("Owner", "cap", math.inf, finite=False) == math.inf
    with pytest.raises(ValueError, match="finite"):
        check_number("Owner", "cap", math.nan, finite=False)


def test_check_number_bounds_and_positivity():
    assert check_number("Owner", "x", np.float32(0.5), minimum=0, maximum=1) == 0.5
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        check_number("Owner", "x", 1.5, minimum=0, maximum=1)
    with pytest.raises(ValueError, match="positive"):
        check_positive("Owner", "x", 0.0)
    with pytest.raises(ValueError, match="too large"):
        check_number("Owner", "x", 10**400)


def test_check_bool_refuses_integers_and_strings():
    assert check_bool("Owner", "flag", np.bool_(True)) is True
    for value in (1, 0, "True", None):
        with pytest.raises(TypeError, match="Owner: flag must be True or False"):
            check_bool("Owner", "flag", value)


def test_check_choice_names_the_allowed_values():
    assert check_choice("Owner", "kernel", "rbf", ("rbf", "matern52")) == "rbf"
    with pytest.raises(ValueError, match="'rbf', 'matern52'"):
        check_choice("Owner", "kernel", "linear", ("rbf", "matern52"))
    with pytest.raises(TypeError, match="kernel must be one of"):
        check_choice("Owner", "kernel", 3, ("rbf", "matern52"))


def test_check_seed_bounds_and_types():
    assert check_seed(np.uint64(MAX_SEED), "Owner") == MAX_SEED
    with pytest.raises(ValueError, match=r"\[0, 2\*\*63 - 1\]"):
        check_seed(MAX_SEED + 1, "Owner")
    with pytest.raises(ValueError):
        check_seed(-1, "Owner")
    for value in (1.0, True, "1", None):
        with pytest.raises(TypeError, match="Owner: seed must be a non-negative integer"):
            check_seed(value, "Owner")


def test_check_num_samples():
    assert check_num_samples(np.int32(3)) == 3
    with pytest.raises(ValueError, match="num_samples"):
        check_num_samples(0)
    with pytest.raises(TypeError, match="num_samples"):
        check_num_samples(2.0)


def test_checks_imports_only_the_standard_library():
    """Every layer imports ``checks``, so it must not pull in anything of ours or a third party."""
    path = Path(checks.__file__)
    tree = ast.parse(path.read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module.split(".")[0])
    assert imported - {"__future__"} <= set(sys.stdlib_module_names), imported
