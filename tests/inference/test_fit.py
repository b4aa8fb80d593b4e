"""The fitting entry point (``inference.fit``): dispatch and the loss monitor."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from inference.fit import LossMonitor, NonFiniteLossError, fit, late_improvement, loss_curve


def test_fit_refuses_a_policy_without_a_fitting_routine():
    with pytest.raises(TypeError, match="no fitting routine is registered for object"):
        fit(object(), torch.zeros(1, 1), torch.zeros(1, 1))


def test_loss_monitor_stops_at_a_non_finite_loss_and_builds_the_result():
    monitor = LossMonitor(3, "t", progress=False)
    monitor.update(1.0)
    with pytest.raises(NonFiniteLossError, match="nan at step 1"):
        monitor.update(float("nan"))
    result = LossMonitor(1, "t", progress=False)
    result.update(2.0)
    out = result.result("m", solver="x")
    assert out.num_steps == 1 and out.final_loss == 2.0 and out.details == {"solver": "x"}
    assert out.losses == (2.0,) and out.method == "m"


def test_loss_curve_bins_the_steps_and_keeps_short_fits_whole():
    steps, values = loss_curve(np.arange(10.0), num_points=4)
    # Bins of 3, 3, 2, 2 steps, each point at its bin's last step with its mean loss.
    assert steps == [3, 6, 8, 10]
    assert values == pytest.approx([1.0, 4.0, 6.5, 8.5])
    assert loss_curve([2.0, 1.0], num_points=50) == ([1, 2], [2.0, 1.0])
    assert loss_curve([]) == ([], [])


def test_late_improvement_tells_a_converged_fit_from_one_still_falling():
    steps = np.arange(1, 1001)
    converged = 1.0 + np.exp(-steps / 50.0)
    still_falling = 10.0 - steps / 100.0
    assert late_improvement(converged) == pytest.approx(0.0, abs=1e-3)
    # A straight line gains a quarter of its first-to-last-fifth drop in each later fifth.
    assert late_improvement(still_falling) == pytest.approx(0.25)
    assert late_improvement(still_falling[::-1]) is None  # the loss rose: no share to give
    assert late_improvement([1.0, 0.5, 0.2]) is None
    assert late_improvement([1.0, np.nan, 0.5, 0.4, 0.3, 0.2]) is None
