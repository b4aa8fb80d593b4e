"""The fitting entry point (``inference.fit``): dispatch and the loss monitor."""

from __future__ import annotations

import pytest
import torch

from inference.fit import LossMonitor, NonFiniteLossError, fit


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
