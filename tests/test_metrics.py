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


def test_ts_edge_per_edge_settling_by_hand():
    from mmtla_control.core.metrics import edge_settling, square_edges, ts_edge

    t = np.round(np.arange(0.0, 20.0, 0.01), 10)
    edges = square_edges(10.0, 20.0)
    assert edges == [0.0, 5.0, 10.0, 15.0]
    # the error leaves the band at each edge and is back s_k seconds later
    s = [1.0, 2.0, 0.5, 3.0]
    err = np.zeros_like(t)
    for tk, sk in zip(edges, s):
        err[(t >= tk) & (t < tk + sk - 1e-9)] = 0.5
    per = edge_settling(t, err, edges, 0.02)
    np.testing.assert_allclose(per, s, atol=1e-9, err_msg="per-edge settling time")
    te = ts_edge(t, err, edges, 0.02)
    assert te["mean"] == pytest.approx(np.mean(s)) and te["max"] == pytest.approx(3.0)
    assert te["edges"] == 4 and te["settled"] == 4
    # ts (whole run) is set by the last edge alone: 15 + 3
    assert settling_time(t, err, 0.02) == pytest.approx(18.0)
    # an edge that never settles within its window: max undefined, mean over the rest
    err[t >= 15.0] = 0.5
    te = ts_edge(t, err, edges, 0.02)
    assert te["max"] is None and te["settled"] == 3
    assert te["mean"] == pytest.approx(np.mean(s[:3]))
    # a run that never leaves the band settles at 0 after every edge
    assert edge_settling(t, np.zeros_like(t), edges, 0.02) == [0.0] * 4
    with pytest.raises(ValueError, match="period"):
        square_edges(0.0, 10.0)


def test_tracking_metrics_ts_edge_beside_ts():
    t = np.round(np.arange(0.0, 20.0, 0.01), 10)
    yd = np.where(np.mod(t, 10.0) < 5.0, 1.0, -1.0)
    # first-order lag behind each edge: |e| = 2 exp(-(t - t_k)/tau) after the switch
    tau = 0.5
    tk = np.floor(t / 5.0) * 5.0
    y = yd - np.where(t < 5.0, 1.0, 2.0) * yd * np.exp(-(t - tk) / tau)
    m = tracking_metrics(t, y, yd, np.zeros_like(t), edges=[0.0, 5.0, 10.0, 15.0])
    # by hand: 2 exp(-s/tau) <= 0.02 from s = tau ln 100 (1 exp(-s/tau) for the first)
    s1, s2 = tau * np.log(50.0), tau * np.log(100.0)
    te = m["ts_edge"]
    assert te["max"] == pytest.approx(s2, abs=0.011)  # one sample of 0.01 s
    assert te["mean"] == pytest.approx((s1 + 3 * s2) / 4, abs=0.011)
    assert m["ts"] == pytest.approx(15.0 + s2, abs=0.011)  # the whole-run reading
    assert tracking_metrics(t, y, yd, np.zeros_like(t))["ts_edge"] is None
