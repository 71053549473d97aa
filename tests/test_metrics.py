"""Metrics against hand-computed signals."""

import numpy as np
import pytest

from mmtla_control.core.metrics import settling_time, tracking_metrics


def test_step_response_metrics_by_hand():
    t = np.arange(0.0, 10.0, 0.01)
    yd = np.ones_like(t)
    # second-order-like response: overshoot 20 % at t = 1, initial dip of -0.1
    y = np.where(t < 0.5, -0.2 * t, 1.0 + 0.2 * np.exp(-(t - 1.0)) * np.cos(np.pi * (t - 1.0)))
    y[(t >= 0.5) & (t < 1.0)] = 1.2 * (t[(t >= 0.5) & (t < 1.0)] - 0.5) / 0.5
    u = np.zeros_like(t)
    m = tracking_metrics(t, y, yd, u, step=True)
    assert m["mp"] == pytest.approx(100 * (y.max() - 1.0), rel=1e-12)
    assert m["mu"] == pytest.approx(100 * 0.2 * 0.49, rel=1e-9)
    # |e| <= 0.02 from the first sample after the last exceedance of the 2 % band
    e = np.abs(yd - y)
    last = np.nonzero(e > 0.02)[0][-1]
    assert m["ts"] == pytest.approx(t[last + 1])


def test_sums_and_rms_by_hand():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    yd = np.array([1.0, 1.0, 1.0, 1.0])
    y = np.array([0.0, 0.5, 1.5, 1.0])
    u = np.array([1.0, -1.0, 2.0, 2.0])
    m = tracking_metrics(t, y, yd, u)
    assert m["tv"] == pytest.approx(2.0 + 3.0 + 0.0)
    assert m["ce"] == pytest.approx(np.sqrt(1 + 1 + 4 + 4))
    assert m["ise"] == pytest.approx(1.0 + 0.25 + 0.25)
    assert m["iae"] == pytest.approx(1.0 + 0.5 + 0.5)
    assert m["rmse"] == pytest.approx(np.sqrt(1.5 / 4))
    assert m["ise_time"] == pytest.approx(0.5 * (1 + 0.25) + 0.5 * (0.25 + 0.25) + 0.5 * 0.25)
    assert m["ess"] == pytest.approx(0.0)  # last 10 % holds only the last sample


def test_sine_overshoot_and_undershoot_relative_to_amplitude():
    t = np.linspace(0, 4 * np.pi, 4001)
    yd = 2.0 * np.sin(t)
    y = 2.2 * np.sin(t)  # 10 % larger: overshoot 0.2 on amplitude 2 -> 10 %
    m = tracking_metrics(t, y, yd, np.zeros_like(t))
    # sampled at 3.1e-3 rad the peaks are found to 1 - cos(1.6e-3) = 1.2e-6 relative;
    # 1e-3 is that with margin, a wrong normalization is off by a factor
    assert m["mp"] == pytest.approx(10.0, rel=1e-3)
    assert m["mu"] == pytest.approx(0.0, abs=1e-9)
    m2 = tracking_metrics(t, 0.9 * yd, yd, np.zeros_like(t))
    assert m2["mu"] == pytest.approx(10.0, rel=1e-3)


def test_parameter_convergence_time_per_parameter():
    t = np.linspace(0, 10, 1001)
    ths = np.stack([np.where(t < 3.0, 0.0, 1.0), np.where(t < 7.0, 0.0, 2.0)], axis=1)
    tht = np.tile([1.0, 2.0], (t.size, 1))
    m = tracking_metrics(t, np.sin(t), np.sin(t) + 1.0, np.zeros_like(t), ths, tht, [1.0, 1.0])
    assert m["tc"] == [pytest.approx(3.0), pytest.approx(7.0)]


def test_never_settling_signal_gives_none():
    t = np.linspace(0, 1, 11)
    assert settling_time(t, np.ones(11), 0.5) is None
    assert settling_time(t, np.zeros(11), 0.5) == 0.0


def test_bad_metric_input_rejected():
    with pytest.raises(ValueError, match="same length"):
        tracking_metrics([0, 1], [0, 1, 2], [0, 1], [0, 1])
    with pytest.raises(ValueError, match="identically zero"):
        tracking_metrics([0, 1], [0, 1], [0, 0], [0, 1])
