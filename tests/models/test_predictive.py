import dataclasses
import math
import re

import pytest
import torch

from models import PredictiveDistribution


def make(n=4, a=3, s=5, dtype=torch.float64):
    mean = torch.randn(n, a, dtype=dtype)
    std = torch.rand(n, a, dtype=dtype) + 0.1
    return PredictiveDistribution(
        mean=mean, std=std, samples=torch.randn(s, n, a, dtype=dtype), epistemic_std=std / 2
    )


def test_uncertainty_is_mean_of_std_over_action_dims():
    pd = make()
    torch.testing.assert_close(pd.uncertainty(), pd.std.mean(-1), rtol=0, atol=0)
    assert pd.uncertainty().shape == (4,)
    torch.testing.assert_close(pd.epistemic_uncertainty(), pd.std.mean(-1) / 2)


def test_log_prob_matches_torch_normal():
    pd = make()
    actions = torch.randn(4, 3, dtype=torch.float64)
    expected = torch.distributions.Normal(pd.mean, pd.std).log_prob(actions).sum(-1)
    torch.testing.assert_close(pd.log_prob(actions), expected, rtol=1e-12, atol=1e-12)


def test_log_prob_of_standard_normal_at_zero():
    pd = PredictiveDistribution(mean=torch.zeros(1, 2), std=torch.ones(1, 2))
    assert pd.log_prob(torch.zeros(1, 2)).item() == pytest.approx(-math.log(2 * math.pi), 1e-6)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mean": torch.zeros(3), "std": torch.ones(3)}, "mean must be N x A"),
        ({"mean": torch.zeros(3, 2), "std": torch.ones(3, 1)}, r"std must have the shape"),
        (
            {"mean": torch.zeros(3, 2), "std": torch.ones(3, 2), "samples": torch.zeros(4, 3, 1)},
            r"samples must be S x N x A with N x A = \(3, 2\), got \(4, 3, 1\)",
        ),
        (
            {"mean": torch.zeros(3, 2), "std": torch.ones(3, 2), "epistemic_std": torch.ones(2)},
            "epistemic_std must have the shape",
        ),
        (
            {"mean": torch.zeros(3, 2), "std": torch.ones(3, 2, dtype=torch.float64)},
            "dtype",
        ),
    ],
)
def test_shapes_are_checked_on_construction(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PredictiveDistribution(**kwargs)


def test_log_prob_rejects_wrong_action_width():
    with pytest.raises(ValueError, match="actions must be N x A"):
        make().log_prob(torch.zeros(4, 2))


@pytest.mark.parametrize("shape", [(5, 3), (1, 3), (4, 3, 1), (2, 4, 3), (), (4,), (3, 4)], ids=str)
def test_log_prob_accepts_only_n_by_a_or_a_and_names_the_shapes(shape):
    """Any other shape is a ValueError naming both shapes (not a broadcasting RuntimeError for
    a wrong N, nor an IndexError for a 0-d input)."""
    expected = rf"actions must be N x A = \(4, 3\) or A = \(3,\), got {re.escape(str(shape))}"
    with pytest.raises(ValueError, match=expected):
        make().log_prob(torch.zeros(shape, dtype=torch.float64))


def test_log_prob_of_one_row_broadcasts_over_n():
    pd = make()
    action = torch.randn(3, dtype=torch.float64)
    torch.testing.assert_close(pd.log_prob(action), pd.log_prob(action.expand(4, 3)))
    assert pd.log_prob(action.numpy()).shape == (4,)
    with pytest.raises(ValueError, match="actions must be numeric"):
        pd.log_prob("left")


MEAN = torch.zeros(2, 3)
STD = torch.ones(2, 3)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"mean": MEAN.numpy(), "std": STD}, TypeError, "mean must be a torch tensor, got ndarray"),
        ({"mean": MEAN, "std": [[1.0] * 3] * 2}, TypeError, "std must be a torch tensor, got list"),
        (
            {"mean": MEAN, "std": STD, "samples": MEAN.unsqueeze(0).numpy()},
            TypeError,
            "samples must be a torch tensor, got ndarray",
        ),
        (
            {"mean": MEAN, "std": STD, "epistemic_std": 0.5},
            TypeError,
            "epistemic_std must be a torch tensor, got float",
        ),
        (
            {"mean": MEAN.long(), "std": STD.long()},
            ValueError,
            "mean must be a floating-point tensor, got torch.int64",
        ),
        (
            {"mean": MEAN, "std": STD, "samples": MEAN.unsqueeze(0).double()},
            ValueError,
            "samples dtype torch.float64 differs from mean dtype torch.float32",
        ),
        (
            {"mean": MEAN, "std": STD, "epistemic_std": STD.double()},
            ValueError,
            "epistemic_std dtype torch.float64 differs",
        ),
        (
            {"mean": MEAN, "std": STD.index_fill(0, torch.tensor([1]), -0.5)},
            ValueError,
            r"std must be >= 0, got -0.5 \(first bad rows: \[1\]\)",
        ),
        (
            {"mean": MEAN, "std": STD.index_fill(0, torch.tensor([1]), float("nan"))},
            ValueError,
            r"std contains NaN or inf \(first bad rows: \[1\]\)",
        ),
        (
            {"mean": MEAN, "std": STD.index_fill(0, torch.tensor([0]), float("inf"))},
            ValueError,
            r"std contains NaN or inf \(first bad rows: \[0\]\)",
        ),
        (
            {"mean": MEAN, "std": STD, "epistemic_std": -STD},
            ValueError,
            r"epistemic_std must be >= 0, got -1 \(first bad rows: \[0, 1\]\)",
        ),
        (
            {"mean": MEAN, "std": STD, "epistemic_std": STD * float("nan")},
            ValueError,
            "epistemic_std contains NaN or inf",
        ),
    ],
)
def test_every_field_is_validated_on_construction(kwargs, error, message):
    """Every field is checked: that it is a tensor, its dtype, and for the stds that they are
    non-negative and finite."""
    with pytest.raises(error, match=message):
        PredictiveDistribution(**kwargs)


def test_zero_std_and_empty_batches_are_valid():
    pd = PredictiveDistribution(mean=MEAN, std=torch.zeros(2, 3), epistemic_std=-torch.zeros(2, 3))
    assert pd.uncertainty().tolist() == [0.0, 0.0]
    empty = PredictiveDistribution(
        mean=torch.zeros(0, 3), std=torch.zeros(0, 3), samples=torch.zeros(4, 0, 3)
    )
    assert empty.num_rows == 0


def test_epistemic_uncertainty_requires_epistemic_std():
    pd = PredictiveDistribution(mean=torch.zeros(1, 1), std=torch.ones(1, 1))
    with pytest.raises(ValueError, match="no epistemic_std"):
        pd.epistemic_uncertainty()


def test_to_changes_dtype_of_every_tensor():
    pd = make().to(dtype=torch.float32)
    assert {t.dtype for t in (pd.mean, pd.std, pd.samples, pd.epistemic_std)} == {torch.float32}


def test_a_std_that_is_also_the_epistemic_std_is_checked():
    """A family without a noise term passes one tensor as both stds; it is still checked."""
    bad = STD.index_fill(0, torch.tensor([1]), float("nan"))
    with pytest.raises(ValueError, match=r"std contains NaN or inf \(first bad rows: \[1\]\)"):
        PredictiveDistribution(mean=MEAN, std=bad, epistemic_std=bad)
    pd = PredictiveDistribution(mean=MEAN, std=STD, epistemic_std=STD)
    assert pd.epistemic_std is pd.std


def test_check_values_false_skips_only_the_value_checks():
    """A producer that establishes finite, non-negative stds itself may skip their checks; the
    structural checks still run, and the flag is not a field of the distribution."""
    bad = STD.index_fill(0, torch.tensor([1]), float("nan"))
    pd = PredictiveDistribution(mean=MEAN, std=bad, epistemic_std=-STD, check_values=False)
    assert torch.isnan(pd.std[1]).all()
    with pytest.raises(ValueError, match="std must have the shape"):
        PredictiveDistribution(mean=MEAN, std=torch.ones(2, 2), check_values=False)
    with pytest.raises(TypeError, match="std must be a torch tensor"):
        PredictiveDistribution(mean=MEAN, std=[1.0], check_values=False)
    assert [f.name for f in dataclasses.fields(PredictiveDistribution)] == [
        "mean",
        "std",
        "samples",
        "epistemic_std",
    ]
