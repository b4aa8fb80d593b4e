"""The tensor checks and the mode and RNG guards of ``models.validation``."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from models.validation import as_tensor_2d, check_layer_sizes, preserved_modes, seeded


def test_as_tensor_2d_reads_a_vector_as_one_row_and_names_what_is_wrong():
    assert as_tensor_2d(np.ones(3), width=3, name="x", dtype=torch.float32).shape == (1, 3)
    with pytest.raises(ValueError, match="x must have 3 columns, got 2"):
        as_tensor_2d(torch.ones(4, 2), width=3, name="x", dtype=torch.float32)
    with pytest.raises(ValueError, match=r"x contain NaN or inf \(first bad rows: \[1\]\)"):
        as_tensor_2d([[0.0], [float("nan")]], width=1, name="x", dtype=torch.float32)
    with pytest.raises(ValueError, match="numeric"):
        as_tensor_2d([["a"]], width=1, name="x", dtype=torch.float32)


def test_as_tensor_2d_reports_float32_overflow_apart_from_nan_and_inf():
    """Finite float64 values beyond float32's range are reported as exceeding the range, not as
    NaN or inf: finiteness is checked on the values as given, before the cast."""
    big = [[0.0, 0.0], [1e39, 1.0]]
    for values in (big, np.array(big), torch.tensor(big, dtype=torch.float64)):
        with pytest.raises(
            ValueError, match=r"x: values exceed the range of float32 .*first bad rows: \[1\]"
        ):
            as_tensor_2d(values, width=2, name="x", dtype=torch.float32)
        assert as_tensor_2d(values, width=2, name="x", dtype=torch.float64)[1, 0] == 1e39
    with pytest.raises(ValueError, match=r"x contain NaN or inf \(first bad rows: \[0\]\)"):
        as_tensor_2d(torch.tensor([[float("inf"), 0.0]]), width=2, name="x", dtype=torch.float32)
    largest = torch.finfo(torch.float32).max
    ok = as_tensor_2d(np.array([[largest, -largest]]), width=2, name="x", dtype=torch.float32)
    assert torch.isfinite(ok).all()


def test_as_tensor_2d_finite_values_whose_sum_overflows_pass_and_opposite_infs_fail():
    """The check sums first and looks elementwise only when the sum is not finite: finite values
    that overflow the sum are accepted, and +inf beside -inf (a NaN sum) is refused."""
    largest = torch.finfo(torch.float32).max
    ok = as_tensor_2d(torch.full((2, 3), largest), width=3, name="x", dtype=torch.float32)
    assert torch.isfinite(ok).all() and not torch.isfinite(ok.sum())
    with pytest.raises(ValueError, match=r"x contain NaN or inf \(first bad rows: \[1\]\)"):
        as_tensor_2d([[1.0, 2.0], [math.inf, -math.inf]], width=2, name="x", dtype=torch.float32)


@pytest.mark.parametrize(
    ("seed", "error", "message"),
    [
        (-1, ValueError, r"owner: seed must be an integer in \[0, 2\*\*63 - 1\], got -1"),
        (2**63, ValueError, "got 9223372036854775808"),
        (1.5, TypeError, r"owner: seed must be a non-negative integer, got 1.5 \(float\)"),
        (True, TypeError, r"got True \(bool\)"),
        (np.bool_(True), TypeError, "got np.True_"),
        ("0", TypeError, r"got '0' \(str\)"),
        (np.float64(2.0), TypeError, "float64"),
    ],
)
def test_seeded_refuses_what_is_not_a_non_negative_integer(seed, error, message):
    """``seeded`` (every seeded predict and fit) refuses a bad seed naming its owner."""
    with pytest.raises(error, match=message), seeded(seed, "owner"):
        pass


def test_seeded_accepts_numpy_integers_and_leaves_the_global_rng_alone_without_a_seed():
    with seeded(np.int64(3)):
        a = torch.rand(2)
    with seeded(3):
        b = torch.rand(2)
    assert torch.equal(a, b)
    torch.manual_seed(0)
    with seeded(None):
        c = torch.rand(2)
    torch.manual_seed(0)
    assert torch.equal(c, torch.rand(2)), "seed=None draws from the global RNG as usual"
    with pytest.raises(ValueError, match=r"seeded: seed .*-1"), seeded(-1):
        pass


def test_preserved_modes_restores_flags_and_grad():
    net = nn.Sequential(nn.Linear(2, 2), nn.Dropout(0.5))
    net.train()
    net[1].eval()
    with preserved_modes(net):
        net.train()
        torch.set_grad_enabled(False)
    assert net.training and net[0].training and not net[1].training
    assert torch.is_grad_enabled()


def test_seeded_is_deterministic_and_restores_global_rng():
    torch.manual_seed(0)
    state = torch.random.get_rng_state()
    with seeded(3):
        a = torch.rand(3)
    assert torch.equal(torch.random.get_rng_state(), state)
    with seeded(3):
        b = torch.rand(3)
    assert torch.equal(a, b)


@pytest.mark.parametrize(
    ("value", "error", "message"),
    [
        ([8], TypeError, r"hidden_sizes must be a tuple of integers >= 1, got \[8\] \(list\)"),
        ((8, True), TypeError, r"hidden_sizes\[1\] must be an integer"),
        ((8, 0), ValueError, r"hidden_sizes\[1\] must be an integer >= 1, got 0"),
    ],
)
def test_check_layer_sizes_refuses_wrong_types_and_widths(value, error, message):
    with pytest.raises(error, match=message):
        check_layer_sizes("Owner", "hidden_sizes", value)


def test_check_layer_sizes_accepts_tuples_of_positive_integers_and_none_at_all():
    assert check_layer_sizes("Owner", "hidden_sizes", (90, np.int64(30), 10)) == (90, 30, 10)
    assert check_layer_sizes("Owner", "hidden_sizes", ()) == ()
