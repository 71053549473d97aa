"""The recovery window after a detected jump and at the start (core/recovery_window.py)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from mmtla_control.core.recovery_window import (
    RecoveryWindow,
    RecoveryWindowController,
    scaled_gains,
)
from mmtla_control.runner import build_parts, rows_for, run_scheme
from mmtla_control.scenario import ScenarioError, load_scenario, resolve_scenario


@pytest.mark.parametrize("c", [[4.0, 4.0], [125.0, 75.0, 15.0], [60.0, 45.0, 30.0]])
@pytest.mark.parametrize("k", [1.5, 3.0])
def test_scaled_gains_multiply_the_roots(c, k):
    # c = [c_1 .. c_g] of s^g + c_g s^(g-1) + ... + c_1 (linearizing.py)
    # (compared as coefficients: a triple root is ill-conditioned as roots)
    roots = np.roots([1.0, *c[::-1]])
    np.testing.assert_allclose(np.poly(k * roots).real, [1.0, *scaled_gains(c, k)[::-1]],
                               rtol=1e-9)


@pytest.mark.parametrize("mapping, match", [
    ({"speed": 1.0}, r"recovery_window\.speed: expected a finite number > 1"),
    ({"speed": 0.5}, r"recovery_window\.speed"),
    ({"speed": math.nan}, r"recovery_window\.speed"),
    ({"speed": math.inf}, r"recovery_window\.speed"),
    ({"speed": True}, r"recovery_window\.speed"),
    ({"time": 0.0}, r"recovery_window\.time: expected a finite number > 0"),
    ({"time": -1.0}, r"recovery_window\.time"),
    ({"time": "1"}, r"recovery_window\.time"),
    ({"sped": 3.0}, r"recovery_window: unknown key 'sped'"),
    ({"at_start": "yes"}, r"recovery_window\.at_start: expected true or false, got 'yes'"),
    ({"at_start": 1}, r"recovery_window\.at_start: expected true or false"),
])
def test_window_settings_name_the_bad_key(mapping, match):
    with pytest.raises(ValueError, match=match):
        RecoveryWindow.from_mapping(mapping)


class _Law:
    """A law that returns its first gain: which gains a period ran with."""

    def __init__(self):
        self.c, self.info = np.array([4.0, 4.0]), None

    def __call__(self, x, theta, yd):
        return float(self.c[0])


def test_window_settings_are_floats_and_a_huge_speed_is_refused():
    w = RecoveryWindow.from_mapping({"speed": 3, "time": 1})
    assert w.as_dict() == {"speed": 3.0, "time": 1.0}  # at_start only where it is set
    assert all(type(v) is float for v in w.as_dict().values())
    assert RecoveryWindow.from_mapping({"at_start": True}).as_dict() == {
        "speed": 3.0, "time": 0.5, "at_start": True}

    with pytest.raises(ValueError, match=r"recovery_window\.speed: 1e\+200 overflows"):
        RecoveryWindowController(_Law(), RecoveryWindow(1e200, 0.5), None, 0.002)


@pytest.mark.parametrize("time, dt, periods", [(0.5, 0.002, 250), (0.3, 0.01, 30),
                                               (0.005, 0.002, 3), (0.001, 0.002, 1)])
def test_window_lasts_whole_periods_from_the_alarm(time, dt, periods):
    # a detection late in a long run: the clock has accumulated 2e5 periods of rounding
    class Clock:
        t, detection_times = 0.0, []

    clock, law = Clock(), _Law()
    ctrl = RecoveryWindowController(law, RecoveryWindow(3.0, time), clock, dt)
    fast = []
    for k in range(200_000 + 2 * periods + 5):
        clock.t += dt  # as JumpAwareScheme.decide() advances it
        if k == 200_000:
            clock.detection_times = [round(k * dt, 9)]
        fast.append(ctrl(None, None, None) != 4.0)
    assert ctrl.window_periods == periods == ctrl.periods
    assert np.flatnonzero(fast).tolist() == list(range(200_000, 200_000 + periods))
    np.testing.assert_array_equal(law.c, [4.0, 4.0])


def test_start_window_opens_at_the_first_period_and_again_at_each_detection():
    class Clock:  # a jump-aware scheme's clock and detections
        t, detection_times = 0.0, []

    dt, clock, law = 0.01, Clock(), _Law()
    ctrl = RecoveryWindowController(law, RecoveryWindow(3.0, 0.3, at_start=True), clock, dt)
    fast = []
    for k in range(200):
        clock.t += dt
        if k == 100:
            clock.detection_times = [round(k * dt, 9)]
        fast.append(ctrl(None, None, None) != 4.0)
        ctrl(None, None, None)  # an RK4 stage of the same period: decided already
    assert np.flatnonzero(fast).tolist() == list(range(30)) + list(range(100, 130))
    assert ctrl.periods == 60
    # a new run: the clock starts again, so does the count; a detection within the start
    # window restarts it from the detection (the two windows merge)
    clock.t, clock.detection_times, fast = 0.0, [], []
    for k in range(80):
        clock.t += dt
        if k == 20:
            clock.detection_times = [round(k * dt, 9)]
        fast.append(ctrl(None, None, None) != 4.0)
    assert np.flatnonzero(fast).tolist() == list(range(50))
    assert ctrl.periods == 50


def test_a_scheme_without_detections_needs_the_start_window():
    class Clock:  # a plain scheme (switching, single model): a clock, no detections
        t = 0.0

    with pytest.raises(ValueError, match="opens only the start-up window; set at_start"):
        RecoveryWindowController(_Law(), RecoveryWindow(3.0, 0.5), Clock(), 0.002)
    clock = Clock()
    ctrl = RecoveryWindowController(_Law(), RecoveryWindow(3.0, 0.5, True), clock, 0.002)
    fast = []
    for _ in range(1000):
        clock.t += 0.002
        fast.append(ctrl(None, None, None) != 4.0)
    assert np.flatnonzero(fast).tolist() == list(range(250))


def test_window_settings_need_a_mapping():
    with pytest.raises(ValueError, match="expected a mapping"):
        RecoveryWindow.from_mapping([3.0, 0.5])  # type: ignore[arg-type]


def _scenario(name, changes, horizon, theta0=None):
    scn = load_scenario(resolve_scenario(name))
    rep = {"theta_changes": [(t, np.asarray(v, float)) for t, v in changes],
           "horizon": horizon}
    if theta0 is not None:
        rep["theta0"] = np.asarray(theta0, float)
    return dataclasses.replace(scn, **rep)


def _row(scn, name):
    return next(s for s in scn.schemes if s.name == name)


def _known_theta(scn, values, monkeypatch):
    """The baseline's law handed the true parameter at every period (the probe's
    KnownTheta over fixed models at ``values``): (spec, parts)."""
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "scripts"))
    from probe_jumps import KnownTheta

    spec = dataclasses.replace(_row(scn, "cezayirli"),
                               models={"type": "list", "values": [list(v) for v in values]})
    parts = build_parts(scn, spec)
    parts.scheme.selector = KnownTheta(values, scn)
    return spec, parts


@pytest.mark.parametrize("window", [None, RecoveryWindow(3.0, 0.5), RecoveryWindow(2.0, 1.0)])
def test_kick_of_a_jump_decays_k_times_faster_with_theta_known(window, monkeypatch):
    # Case 3.1 (eq. 3.84): y' = cos x2 + x3 + theta atan x1, so theta 5 -> 2 at 5 s steps
    # e' = y_d' - y' by D = 3 atan x1(5) with the new theta handed to the controller at
    # once (the probe's KnownTheta). With exact linearization e'' + c_2 e' + c_1 e = 0,
    # poles at -2 k during the window: e(t) = D t exp(-2 k t), a peak of D / (2 k e) at
    # 1 / (2 k) s (the window outlasts it).
    scn = _scenario("case_3_1", [(5.0, [2.0])], 7.0, theta0=[5.0])
    spec, parts = _known_theta(scn, [(2.0,), (5.0,)], monkeypatch)
    if window is not None:
        parts.controller = RecoveryWindowController(parts.controller, window,
                                                    parts.scheme.selector, scn.control_period)
    res = run_scheme(scn, spec, parts=parts).result
    t, e = res.t, res.yd[:, 0] - res.x[:, 0]
    i = int(np.searchsorted(t, 5.0))
    k = 1.0 if window is None else window.speed
    D = 3.0 * math.atan(res.x[i, 0])
    after = slice(i, int(np.searchsorted(t, 6.5)))
    j = int(np.argmax(np.abs(e[after])))
    # e(5) (what is left of the start-up) and the 10 ms record bound the deviation
    assert abs(e[after][j] - D / (2.0 * k * math.e)) < abs(e[i]) + 0.01 * D / k
    assert abs(t[after][j] - 5.0 - 1.0 / (2.0 * k)) <= 0.011
    if window is not None:
        assert parts.controller.periods == round(window.time / scn.control_period)


@pytest.mark.parametrize("speed", [1.0, 3.0])
def test_start_up_kick_decays_k_times_faster_with_theta_known(speed, monkeypatch):
    # Case 3.1 starts at rest under y_d = 12 sin(pi t / 2): e(0) = 0 and e'(0) = y_d'(0) -
    # y'(0) = 6 pi - cos 0 = D, whatever theta (atan x1(0) = 0). Theta known, poles at
    # -2 k for the first 0.5 s: e(t) = D t exp(-2 k t), a peak of D / (2 k e) at 1 / (2 k)
    # s (k = 1: the scenario's gains, the peak at the window's end)
    scn = _scenario("case_3_1", [], 1.5, theta0=[5.0])
    spec, parts = _known_theta(scn, [(5.0,)], monkeypatch)
    if speed > 1.0:
        parts.controller = RecoveryWindowController(
            parts.controller, RecoveryWindow(speed, 0.5, at_start=True), parts.scheme,
            scn.control_period)
    res = run_scheme(scn, spec, parts=parts).result
    t, e = res.t, res.yd[:, 0] - res.x[:, 0]
    D = 6.0 * math.pi - 1.0
    w = t <= 0.5
    # continuous control (RK4 with the law at every stage): the analytic curve to 1e-9
    # measured; the peak between two 10 ms samples to a few 1e-4
    np.testing.assert_allclose(e[w], D * t[w] * np.exp(-2.0 * speed * t[w]), atol=1e-7 * D)
    j = int(np.argmax(e))
    assert abs(e[j] - D / (2.0 * speed * math.e)) < 1e-3
    assert abs(t[j] - 1.0 / (2.0 * speed)) <= 0.011
    if speed > 1.0:
        assert parts.controller.periods == 250


def test_start_window_on_the_switching_baseline_runs_its_first_half_second_faster():
    # the baseline with the start-up window (cezayirli_start): the scenario's law but for
    # the first 250 periods, counted by the plain scheme's clock (core/loop.py Scheme.t)
    scn = _scenario("case_3_1", [], 3.0)
    spec = _row(scn, "cezayirli_start")
    parts = build_parts(scn, spec)
    run = run_scheme(scn, spec, parts=parts)
    res = run.result
    ref = run_scheme(scn, _row(scn, "cezayirli")).result
    assert res.counters["recovery_window_periods"] == 250
    assert parts.scheme.t == pytest.approx(3.0)
    np.testing.assert_allclose(parts.controller.c_fast, [36.0, 12.0])  # poles -2 -> -6
    np.testing.assert_array_equal(parts.controller.controller.c, [4.0, 4.0])  # restored
    assert not np.array_equal(res.u[:5], ref.u[:5])
    # the start-up kick's peak cut about 3 times (measured 0.94 against 2.96)
    w = res.t <= 1.5
    e, e_ref = (np.max(np.abs(r.yd[w, 0] - r.x[w, 0])) for r in (res, ref))
    assert e < 0.4 * e_ref
    row = rows_for(scn, [run])[0]
    assert row["extra"]["recovery_window"] == {"speed": 3.0, "time": 0.5, "at_start": True}


@pytest.mark.parametrize("name", ["case_3_1", "case_3_2"])
def test_without_a_detection_the_window_row_is_its_jump_aware_row(name):
    scn = _scenario(name, [], 5.0)
    a = run_scheme(scn, _row(scn, "mmtla_ls_jump_window")).result
    b = run_scheme(scn, _row(scn, "mmtla_ls_jump")).result
    assert a.counters["detections"] == 0 and a.counters["recovery_window_periods"] == 0
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)


def test_window_opens_at_each_detection_and_cuts_the_kick():
    # 5 -> 2 at 5 s near the crest of the sine (x1 ~ 12): the kick of the test above, now
    # with the jump detected (the window opens at the alarm, some ms after the jump)
    scn = _scenario("case_3_1", [(5.0, [2.0])], 7.0, theta0=[5.0])
    spec = _row(scn, "mmtla_ls_jump_window")
    parts = build_parts(scn, spec)
    c0 = parts.controller.controller.c.copy()
    res = run_scheme(scn, spec, parts=parts).result
    ref = run_scheme(scn, _row(scn, "mmtla_ls_jump")).result
    det = res.counters["detection_times"]
    assert det == ref.counters["detection_times"] and len(det) == 1 and det[0] < 5.05
    assert res.counters["recovery_window_periods"] == 250  # 0.5 s of 2 ms periods
    np.testing.assert_array_equal(parts.controller.controller.c, c0)  # gains restored
    t = res.t
    before = t < det[0]
    np.testing.assert_array_equal(res.x[before], ref.x[before])
    after = (t >= 5.0) & (t < 6.5)
    e, e_ref = (r.yd[after, 0] - r.x[after, 0] for r in (res, ref))
    # speed 3 divides the peak by up to 3; the detection delay and the re-identification
    # take some of it
    assert np.max(np.abs(e)) < 0.5 * np.max(np.abs(e_ref))
    row = rows_for(scn, [run_scheme(scn, spec)])[0]
    assert row["extra"]["recovery_window"] == {"speed": 3.0, "time": 0.5}
    assert row["extra"]["counters"]["recovery_window_periods"] == 250


def _with_scheme(tmp_path, name, body):
    src = resolve_scenario(name).read_text()
    p = tmp_path / f"{name}_probe.yaml"
    p.write_text(src.replace("\nthesis:", "\n" + body + "thesis:", 1))
    return p


_PROBE = ("  - name: probe\n    kind: mmtla\n    models: {type: list, values: [[-7.0], [8.0]]}\n")


@pytest.mark.parametrize("extra, match", [
    ("    recovery_window: {speed: 3.0, time: 0.5}\n",
     r"recovery_window: needs jump_aware \(the window opens at a detected jump\) or "
     r"at_start: true"),
    ("    recovery_window: {at_start: 1}\n", r"recovery_window\.at_start: expected true"),
    ("    jump_aware: {}\n    recovery_window: {speed: 1.0}\n",
     r"schemes\[\d+\]\.recovery_window\.speed: expected a finite number > 1"),
    ("    jump_aware: {}\n    recovery_window: {speed: 3.0, span: 1.0}\n",
     "recovery_window: unknown key 'span'"),
    ("    jump_aware: {}\n    recovery_window: 3.0\n", "recovery_window: expected a mapping"),
])
def test_scenario_refuses_bad_recovery_window(tmp_path, extra, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(_with_scheme(tmp_path, "case_3_1", _PROBE + extra))


def test_the_rigs_refuse_the_window(tmp_path):
    # the node suite's controller has no input for the detections: SISO rows only
    d = yaml.safe_load(resolve_scenario("trms_faults").read_text())
    row = dict(next(s for s in d["schemes"] if s["name"] == "mmtla_jump"))
    row.update(name="probe", recovery_window={"speed": 3.0, "time": 0.5})
    d["schemes"].append(row)
    p = tmp_path / "trms_probe.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ScenarioError, match=r"unknown key 'recovery_window'"):
        load_scenario(p)


def test_scenario_accepts_a_start_window_without_a_detector(tmp_path):
    body = ("  - name: probe\n    kind: switching\n    models: {type: list, values: [[-7.0], "
            "[8.0]]}\n    switching: {kappa: 0.001}\n"
            "    recovery_window: {speed: 2.0, time: 0.2, at_start: true}\n")
    scn = load_scenario(_with_scheme(tmp_path, "case_3_1", body))
    assert _row(scn, "probe").recovery_window == RecoveryWindow(2.0, 0.2, True)


def test_shipped_window_rows_are_the_least_squares_rows_with_the_window():
    for name in ("case_3_1", "case_3_2"):
        scn = load_scenario(resolve_scenario(name))
        win, ls = _row(scn, "mmtla_ls_jump_window"), _row(scn, "mmtla_ls_jump")
        start = _row(scn, "mmtla_ls_jump_window_start")
        assert win.recovery_window == RecoveryWindow(3.0, 0.5)
        assert start.recovery_window == RecoveryWindow(3.0, 0.5, at_start=True)
        for row in (win, start):
            assert (row.jump_aware, row.weights, row.models) == (ls.jump_aware, ls.weights,
                                                                 ls.models)
        assert ls.recovery_window is None
        # the baseline with the same start-up window: the baseline's row otherwise
        sw, sw_start = _row(scn, "cezayirli"), _row(scn, "cezayirli_start")
        assert sw_start.recovery_window == start.recovery_window
        assert (sw_start.kind, sw_start.models, sw_start.switching) == (
            sw.kind, sw.models, sw.switching)
        assert sw.recovery_window is None
