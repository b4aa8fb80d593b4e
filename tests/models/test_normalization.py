"""The per-feature standardiser every policy holds (``models.normalization``)."""

from __future__ import annotations

import pytest
import torch

from models.normalization import Standardizer


def test_standardizer_matches_population_statistics_and_inverts():
    x = torch.randn(50, 3, dtype=torch.float64) * torch.tensor([1.0, 10.0, 0.1]) + 4.0
    s = Standardizer(3, dtype=torch.float64).fit(x)
    z = s.transform(x)
    torch.testing.assert_close(z.mean(0), torch.zeros(3, dtype=torch.float64), atol=1e-12, rtol=0)
    torch.testing.assert_close(z.std(0, correction=0), torch.ones(3, dtype=torch.float64))
    torch.testing.assert_close(s.inverse(z), x)
    torch.testing.assert_close(s.inverse_std(torch.ones(3, dtype=torch.float64)), s.scale)


def test_standardizer_constant_features_follow_the_original_rule():
    x = torch.tensor([[0.0, 5.0, -2.0], [0.0, 5.0, -2.0]], dtype=torch.float64)
    s = Standardizer(3, dtype=torch.float64).fit(x)
    torch.testing.assert_close(s.scale, torch.tensor([1.0, 5.0, 2.0], dtype=torch.float64))
    assert torch.equal(s.transform(x), torch.zeros_like(x))


def test_standardizer_rejects_bad_data():
    with pytest.raises(ValueError, match="empty"):
        Standardizer(2).fit(torch.zeros(0, 2))
    with pytest.raises(ValueError, match=r"N x 2"):
        Standardizer(2).fit(torch.zeros(3, 3))
