"""Offset-free tracking (core/offset_free): offset removal, anti-windup, settings.

The plant is two decoupled triple integrators ``y_i''' = u_i + d_i`` with a constant
input disturbance ``d`` the controller's model does not know: the thesis's law (5.14)
then rests at ``e = d / c1`` (closed form: at rest ``v = c1 e`` must cancel ``d``), the
integral action must remove it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mmtla_control.core.linearizing import MIMOLinearizingController
from mmtla_control.core.offset_free import (
    DisturbanceModel,
    IntegralSettings,
    OffsetFreeController,
    OffsetFreeError,
)

GAINS = [[6.0, 11.0, 6.0], [6.0, 11.0, 6.0]]  # (s + 1)(s + 2)(s + 3)
DT = 1e-3


class TripleIntegrators:
    """Controller-side model of ``y_i''' = u_i``: state [y1, y1', y1'', y2, y2', y2'']."""

    n, p, m = 6, 1, 2

    def control_terms(self, x, th):
        A = np.eye(2)
        A[0, 1] = 0.0
        return np.zeros(2), A, np.array([x[0:3], x[3:6]])

    def f(self, x, u, th):
        return np.array([x[1], x[2], u[0], x[4], x[5], u[1]])

    def jacobian(self, x, u, th):
        J = np.zeros((6, 6))
        J[0, 1] = J[1, 2] = J[3, 4] = J[4, 5] = 1.0
        return J


class StableTriples(TripleIntegrators):
    """Plant ``y_i^(3) = -(y + 3 dy + 3 ddy) + u_i`` (poles at -1): at rest ``y = u``."""

    def control_terms(self, x, th):
        _, A, yh = super().control_terms(x, th)
        B = -np.array([x[0] + 3 * x[1] + 3 * x[2], x[3] + 3 * x[4] + 3 * x[5]])
        return B, A, yh

    def f(self, x, u, th):
        B, _, _ = self.control_terms(x, th)
        return np.array([x[1], x[2], B[0] + u[0], x[4], x[5], B[1] + u[1]])


def run(ctrl, d, horizon, ref=(1.0, -0.5), ref_after=None, plant=None):
    """Euler loop of ``plant`` (the controller's model) with input disturbance ``d``; the
    controller sees the true state and the encoder angles. Returns t, outputs, integrators."""
    plant = plant or ctrl.model
    x = np.zeros(6)
    yd = np.zeros((2, 4))
    yd[:, 0] = ref
    if hasattr(ctrl, "prepare"):
        ctrl.prepare(np.zeros(1), x)
    K = int(round(horizon / DT))
    ys, xis = np.empty((K, 2)), np.empty((K, 2))
    for k in range(K):
        if ref_after is not None and k * DT >= ref_after[0]:
            yd[:, 0] = ref_after[1]
        if hasattr(ctrl, "set_measurement"):
            ctrl.set_measurement(x[[0, 3]])
        u = ctrl(x, np.zeros(1), yd)
        ys[k] = x[[0, 3]]
        xis[k] = getattr(ctrl, "xi", np.zeros(2))
        x = x + DT * plant.f(x, np.asarray(u) + np.asarray(d), None)
    return np.arange(K) * DT, ys, xis


def settings(ki=(2.0, 2.0), sep=(math.inf, math.inf), lim=(math.inf, math.inf)):
    return IntegralSettings(("a", "b"), tuple(ki), tuple(sep), tuple(lim))


def test_constant_input_disturbance_offset_is_removed():
    d = np.array([0.6, -0.3])
    ref = np.array([1.0, -0.5])
    base = MIMOLinearizingController(TripleIntegrators(), GAINS, u_limit=None)
    _, y0, _ = run(base, d, 30.0, plant=TripleIntegrators())
    # without integral action: the closed-form offset d / c1 (the test can fail)
    np.testing.assert_allclose(ref - y0[-1], -d / 6.0, rtol=1e-3,
                               err_msg="baseline offset is not d / c1")
    ctrl = OffsetFreeController(MIMOLinearizingController(TripleIntegrators(), GAINS, None),
                                settings(), DT)
    _, y1, xi = run(ctrl, d, 50.0, plant=TripleIntegrators())
    # augmented poles of s^4 + 6 s^3 + 11 s^2 + 6 s + 2: slowest real part -0.306 1/s, so
    # the initial offset 0.1 has decayed to about 0.1 exp(-0.306 * 50) ~ 2e-8
    np.testing.assert_allclose(y1[-1], ref, atol=1e-4, err_msg="offset not removed")
    # at rest the integral term cancels the disturbance: k xi = -d
    np.testing.assert_allclose(2.0 * xi[-1], -d, rtol=1e-3)


def test_integrator_held_while_saturated_and_unwinds_after():
    # the stable plant rests at y = u: y = 2 needs u = 2, beyond the limit 1, so the loop
    # sits at the limit with e = 1 > 0 for 30 s; then a reachable set point 0.5
    inner = MIMOLinearizingController(StableTriples(), GAINS, u_limit=1.0)
    ctrl = OffsetFreeController(inner, settings(), DT, u_limit=1.0)
    d = np.array([0.1, 0.0])  # an unknown offset, so the integral is needed afterwards
    t, y, xi = run(ctrl, d, 80.0, ref=(2.0, 0.0), ref_after=(30.0, (0.5, 0.0)))
    sat = (t > 10.0) & (t < 30.0)
    # while saturated the integrator does not grow (plain integration would reach ~20)
    assert np.ptp(xi[sat, 0]) < 1e-12, "integrator moved while its input was saturated"
    assert abs(xi[sat, 0]).max() < 1.0
    assert ctrl.counters.held_saturated[0] > 0.9 * 20.0 / DT
    # once the limit is no longer needed the offset-free loop returns to the set point
    assert abs(y[-1, 0] - 0.5) < 1e-3, "did not recover after the saturation ended"
    assert ctrl.xi[0] == pytest.approx(-0.1 / 2.0, rel=1e-2)  # k xi = -d


def test_integral_separation_and_clamp():
    # offset without integral d / c1 = 0.04, inside the band 0.05; k xi = -d needs
    # |xi| = 0.12, beyond the clamp 0.1
    d = np.array([0.24, 0.0])
    ctrl = OffsetFreeController(MIMOLinearizingController(TripleIntegrators(), GAINS, None),
                                settings(sep=(0.05, math.inf), lim=(0.1, math.inf)), DT)
    _, y, xi = run(ctrl, d, 30.0, plant=TripleIntegrators())
    far = np.abs(1.0 - y[:, 0]) > 0.05
    # outside the separation band the integrator holds (xi[k] is the value after the
    # step that read y[k])
    moved = np.abs(np.diff(xi[:, 0])) > 0
    assert not np.any(moved & far[1:]), "integrated outside the separation band"
    assert moved.any()
    assert np.all(np.abs(xi[:, 0]) <= 0.1 + 1e-15)
    assert ctrl.counters.clamped[0] > 0
    # clamped: k xi = -0.2 leaves e = -(d + k xi) / c1 = -0.04 / 6
    assert y[-1, 0] - 1.0 == pytest.approx(0.04 / 6.0, rel=1e-3)
    assert ctrl.counters.separated[0] > 0


def test_settings_validation_names_the_setting():
    with pytest.raises(OffsetFreeError, match=r"ki\.b"):
        OffsetFreeController(MIMOLinearizingController(TripleIntegrators(), GAINS, None),
                             settings(ki=(1.0, 100.0)), DT)  # Routh: need k < 10
    with pytest.raises(OffsetFreeError, match="unknown key 'gain'"):
        IntegralSettings.from_mapping({"gain": 1.0}, ("a", "b"))
    with pytest.raises(OffsetFreeError, match=r"separation\.a"):
        IntegralSettings.from_mapping({"ki": 1.0, "separation": {"a": -1, "b": 1}}, ("a", "b"))
    with pytest.raises(OffsetFreeError, match="unknown output 'c'"):
        IntegralSettings.from_mapping({"ki": {"a": 1, "b": 1, "c": 1}}, ("a", "b"))
    with pytest.raises(OffsetFreeError, match="set_measurement"):
        c = OffsetFreeController(MIMOLinearizingController(TripleIntegrators(), GAINS, None),
                                 settings(), DT)
        c(np.zeros(6), np.zeros(1), np.zeros((2, 4)))
    st = IntegralSettings.from_mapping({"ki": {"a": 1, "b": 0}, "limit": 2}, ("a", "b"))
    assert st.ki == (1.0, 0.0) and st.limit == (2.0, 2.0) and st.separation[0] == math.inf


def test_disturbance_model_jacobian_matches_finite_differences():
    dm = DisturbanceModel(TripleIntegrators(), (2, 5))
    rng = np.random.default_rng(3)
    x, u = rng.standard_normal(8), rng.standard_normal(2)
    J = dm.jacobian(x, u, None)
    h = 1e-6
    fd = np.column_stack([(dm.f(x + h * e, u, None) - dm.f(x - h * e, u, None)) / (2 * h)
                          for e in np.eye(8)])
    np.testing.assert_allclose(J, fd, atol=1e-8)
    with pytest.raises(OffsetFreeError, match="channels"):
        DisturbanceModel(TripleIntegrators(), (2, 2))


def test_scheme_option_mapping():
    from mmtla_control.core.offset_free import OffsetFreeSettings

    st = OffsetFreeSettings.from_mapping(
        {"disturbance": {"q": 100.0}, "integral": {"ki": {"pitch": 20, "yaw": 0}}},
        ("pitch", "yaw"), (1, 3))
    assert st.disturbance is not None and st.disturbance.q == (100.0, 100.0)
    assert st.disturbance.p0 == (1.0, 1.0) and st.disturbance.channels == (1, 3)
    assert st.integral is not None and st.integral.ki == (20.0, 0.0)
    with pytest.raises(OffsetFreeError, match=r"integral\.ki\.yaw"):
        OffsetFreeSettings.from_mapping({"integral": {"ki": {"pitch": 1, "yaw": "x"}}},
                                        ("pitch", "yaw"), (1, 3))
    with pytest.raises(OffsetFreeError, match=r"disturbance\.q\[1\]"):
        OffsetFreeSettings.from_mapping({"disturbance": {"q": [1.0, -1.0]}},
                                        ("pitch", "yaw"), (1, 3))
    with pytest.raises(OffsetFreeError, match="unknown key 'integrl'"):
        OffsetFreeSettings.from_mapping({"integrl": {}}, ("pitch", "yaw"), (1, 3))


def _trms_step_variant(tmp_path, edit):
    import yaml

    from mmtla_control.scenario import load_scenario, resolve_scenario

    raw = yaml.safe_load(resolve_scenario("trms_step").read_text())
    edit(raw)
    path = tmp_path / "trms_step_variant.yaml"
    path.write_text(yaml.safe_dump(raw))
    return load_scenario(path)


def test_scenario_option_loads_and_errors_name_the_key(tmp_path):
    from mmtla_control.scenario import ScenarioError, load_scenario, resolve_scenario

    scn = load_scenario(resolve_scenario("trms_step"))
    spec = {s.name: s for s in scn.schemes}["mmtla_offset_free"]
    assert spec.offset_free.disturbance.channels == (1, 3)
    assert spec.offset_free.integral is None
    assert {s.name: s for s in scn.schemes}["mmtla"].offset_free is None

    def bad(raw):
        raw["schemes"][2]["offset_free"] = {"integral": {"ki": {"pitch": 100.0, "yaw": 1.0}}}

    from mmtla_control.runner import build_parts

    scn_bad = _trms_step_variant(tmp_path, bad)  # the gain is checked against the loop's
    with pytest.raises(ScenarioError, match=r"offset_free: ki\.pitch: 100 .* non-Hurwitz"):
        build_parts(scn_bad, scn_bad.schemes[2])

    def typo(raw):
        raw["schemes"][2]["offset_free"] = {"disturbance": {"qq": 1.0}}

    with pytest.raises(ScenarioError, match="unknown key 'qq'"):
        _trms_step_variant(tmp_path, typo)


def test_trms_lab_yaw_offset_removed_by_the_disturbance_states(tmp_path):
    """Lab fidelity, 20 s of the step: the thesis-exact MMTLA rests 0.40 rad off in yaw
    (the EKF's phantom rate, docs/control.md); the offset-free row is inside 0.005 rad."""
    from mmtla_control.runner import run_scheme

    def short(raw):
        raw["horizon"] = 20.0

    scn = _trms_step_variant(tmp_path, short)
    by = {s.name: s for s in scn.schemes}
    base = run_scheme(scn, by["mmtla"], "lab")
    new = run_scheme(scn, by["mmtla_offset_free"], "lab")
    yaw = scn.outputs.index("yaw")
    off_base = abs(1.0 - base.result.x[-1000:, 2].mean())
    off_new = abs(1.0 - new.result.x[-1000:, 2].mean())
    assert off_base > 0.3, f"the baseline offset {off_base} vanished: the test lost its point"
    assert off_new < 0.005, f"yaw offset {off_new} with the disturbance states"
    assert new.metrics["yaw"]["ts"] is not None and new.metrics["yaw"]["ts"] < 15.0
    assert new.metrics["pitch"]["ts"] is not None and new.metrics["pitch"]["ts"] < 15.0
    assert yaw == 1


def _lockstep_commands(domain_offset, scenario="trms_step", plant="trms-plant"):
    """The commands of the five loop nodes running ``mmtla_offset_free`` on ``scenario``
    for the node suite's STEPS periods, and those of the in-process run; every node
    must exit 0 (the tail of its output in the message otherwise)."""
    from test_nodes_lockstep import STEPS, Loop, _domain, _in_process

    loop = Loop("mmtla_offset_free", STEPS, _domain(9) + domain_offset, scenario=scenario,
                plant=plant)
    try:
        loop.start()
        loop.spin_until(STEPS)
    finally:
        codes = loop.close()
    assert all(c == 0 for c in codes.values()), (
        codes, {n: loop.procs.output(n)[-3000:] for n, c in codes.items() if c != 0})
    return loop.u(), _in_process("mmtla_offset_free", STEPS, scenario)


def test_lockstep_nodes_run_the_offset_free_scheme_equal_to_in_process():
    """The five loop nodes build the scheme's parts with runner.build_parts, so the EKF node
    runs the disturbance states: the commands equal the in-process run to 1e-9."""
    pytest.importorskip("rclpy")
    u, u_in_process = _lockstep_commands(64)
    np.testing.assert_allclose(u, u_in_process, rtol=0, atol=1e-9)


def test_start_and_adaptation_gain_settings():
    """``start: nominal`` hands the nominal theta to the extension's ``prepare`` (z1(0) is
    the nominal hover thrust, 3.82 V at rest level); ``adaptation_gain`` is the bank's
    Gamma; errors name the key."""
    from mmtla_control.core.offset_free import OffsetFreeSettings
    from mmtla_control.plants.heli import NOMINAL_THETA, HeliModel
    from mmtla_control.runner import build_parts
    from mmtla_control.scenario import load_scenario, resolve_scenario

    scn = load_scenario(resolve_scenario("heli_square"))
    by = {s.name: s for s in scn.schemes}
    new, base = build_parts(scn, by["mmtla_offset_free"]), build_parts(scn, by["mmtla"])
    x0 = np.zeros(6)
    th0 = new.scheme.theta_control()
    new.controller.prepare(th0, x0)
    base.controller.prepare(base.scheme.theta_control(), x0)
    hover_nom = HeliModel.hover_thrust(x0, NOMINAL_THETA)
    assert new.controller.z[0] == pytest.approx(hover_nom, abs=1e-12)
    assert hover_nom == pytest.approx(3.82, abs=0.01)
    # the thesis-exact row starts at the initial estimate's hover thrust, 1 V above
    assert base.controller.z[0] == pytest.approx(HeliModel.hover_thrust(x0, th0), abs=1e-12)
    assert base.controller.z[0] - hover_nom > 0.9
    assert new.scheme.bank.Gamma[0, 0] == 10.0 and base.scheme.bank.Gamma[0, 0] == 1.0
    for bad, key in (({"start": "rig"}, "start"), ({"adaptation_gain": -1.0}, "adaptation_gain"),
                     ({"adaptation_gain": True}, "adaptation_gain"),
                     ({"sigma_min": 0.0}, "sigma_min"), ({"sigma_min": "x"}, "sigma_min")):
        with pytest.raises(OffsetFreeError, match=key):
            OffsetFreeSettings.from_mapping(bad, ("elevation", "travel"), (1, 3, 5))


@pytest.mark.parametrize("fidelity", ["thesis", "lab"])
def test_heli_elevation_overshoot_within_target(fidelity):
    """Issue 14's helicopter target: elevation M_p <= 10 % of the 0.3 rad amplitude at both
    fidelities (the thesis-exact MMTLA: 29 % / 19 %, the start-up thrust 1 V above the
    rig's hover, docs/control.md), and no regression where the row has a thesis figure:
    RMSE of both outputs within 10 % of the thesis-exact MMTLA's or better."""
    from mmtla_control.runner import run_scheme
    from mmtla_control.scenario import load_scenario, resolve_scenario

    scn = load_scenario(resolve_scenario("heli_square"))
    by = {s.name: s for s in scn.schemes}
    base = run_scheme(scn, by["mmtla"], fidelity)
    new = run_scheme(scn, by["mmtla_offset_free"], fidelity)
    assert base.metrics["elevation"]["mp"] > 15.0, "the baseline's overshoot vanished"
    assert new.metrics["elevation"]["mp"] <= 10.0
    for out in scn.outputs:
        assert new.metrics[out]["rmse"] <= 1.1 * base.metrics[out]["rmse"], out
        te = new.metrics[out]["ts_edge"]
        assert te["settled"] == te["edges"] == 4, (out, te)


def test_damped_pivot_is_continuous_through_the_thrust_vertex():
    """The TRMS pitch pivot A11 = th14 (2 th1 x5 + th2 - ...) changes sign at the main
    rotor's thrust vertex. With the thesis's sigma_min = 1e-3 the law's u_v jumps between
    the voltage limits across it (the chatter of the square's negative half); with the
    new row's 0.3 it is continuous, of the exact law's sign,
    and the exact law (5.14) wherever |A11| >= sigma."""
    from mmtla_control.plants.trms import NOMINAL_THETA, TRMSModel, decoupling_matrix
    from mmtla_control.runner import build_parts
    from mmtla_control.scenario import load_scenario, resolve_scenario

    scn = load_scenario(resolve_scenario("trms_square"))
    by = {s.name: s for s in scn.schemes}
    new = build_parts(scn, by["mmtla_offset_free"]).controller
    base = build_parts(scn, by["mmtla"]).controller
    assert new.sigma_min == 0.3 and base.sigma_min == 1e-3
    th = NOMINAL_THETA
    vertex = -th[1] / (2 * th[0])  # x5 where A11 = 0 at x4 = 0
    yd = np.zeros((2, 4))
    yd[0, 0], yd[1, 0] = -0.3, 0.0  # the square's unreachable pitch half
    x5s = vertex + np.linspace(-0.05, 0.05, 201)
    us = {}
    for name, ctl in (("base", base), ("new", new)):
        out = []
        for x5 in x5s:
            x = np.array([-0.06, 0.0, 0.0, 0.0, x5, 0.0])
            out.append(ctl(x, th, yd)[0])
        us[name] = np.array(out)
    a11 = np.array([decoupling_matrix(np.array([0, 0, 0, 0, x5, 0.0]), th)[0, 0]
                    for x5 in x5s])
    assert a11.min() < 0 < a11.max()
    # thesis setting: both limits are reached next to the vertex
    assert us["base"].max() == pytest.approx(2.5) and us["base"].min() == pytest.approx(-2.5)
    assert np.max(np.abs(np.diff(us["base"]))) > 2.0
    # the damped pivot: no jump between neighbouring momenta (step 5e-4, a11 moves by
    # 2 th14 th1 5e-4 = 2e-4 per step), one sign change, the exact law's sign
    B, _, _ = TRMSModel().control_terms(np.array([-0.06, 0, 0, 0, vertex, 0.0]), th)
    assert np.max(np.abs(np.diff(us["new"]))) < 0.05
    assert np.sum(np.diff(np.sign(us["new"])) != 0) == 1
    assert np.all(np.sign(us["new"]) == np.sign(a11) * np.sign(us["new"][0] * a11[0]))
    # and exact where the pivot is large: the two settings agree there
    x = np.array([0.3, 0.0, 0.0, 0.0, 1.8, 0.2])
    assert abs(decoupling_matrix(x, th)[0, 0]) > 0.3
    yd[0, 0] = 0.3
    np.testing.assert_allclose(new(x, th, yd), base(x, th, yd), rtol=0, atol=1e-12)
    assert abs(B[0]) > 0  # the vertex state has a restoring term to cancel


def test_trms_square_targets():
    """Issue 14's square-wave targets (the full scenario, in process): lab yaw RMSE of the
    new row <= the single model's and <= 1.25 x its own thesis-fidelity RMSE; thesis pitch
    RMSE within 10 % of the thesis-exact MMTLA's or better. The mechanism: no chatter of
    u_v in the unreachable negative half (30-50 s), where MMTLA flips it at most samples."""
    from mmtla_control.runner import run_scheme
    from mmtla_control.scenario import load_scenario, resolve_scenario

    scn = load_scenario(resolve_scenario("trms_square"))
    by = {s.name: s for s in scn.schemes}
    new_lab = run_scheme(scn, by["mmtla_offset_free"], "lab")
    new_th = run_scheme(scn, by["mmtla_offset_free"], "thesis")
    single_lab = run_scheme(scn, by["single"], "lab")
    base_th = run_scheme(scn, by["mmtla"], "thesis")
    yaw_lab = new_lab.metrics["yaw"]["rmse"]
    assert yaw_lab <= single_lab.metrics["yaw"]["rmse"]
    assert yaw_lab <= 1.25 * new_th.metrics["yaw"]["rmse"]
    assert new_th.metrics["pitch"]["rmse"] <= 1.1 * base_th.metrics["pitch"]["rmse"]
    assert new_th.metrics["yaw"]["rmse"] <= 1.1 * base_th.metrics["yaw"]["rmse"]

    def flips(run):
        t, u = run.result.t, run.result.u[:, 0]
        w = (t >= 30.0) & (t < 50.0)
        return float(np.mean(np.diff(np.sign(u[w])) != 0))

    assert flips(base_th) > 0.1, "the baseline's chatter vanished: the test lost its point"
    assert flips(new_th) < 0.01 and flips(new_lab) < 0.01


def test_lockstep_nodes_run_the_heli_row_equal_to_in_process():
    """The helicopter's new row in the node suite: the controller node's ``prepare`` starts
    the extension at the nominal hover thrust and the bank node adapts with Gamma = 10 I
    (both from runner.build_parts), so its commands equal the in-process run to 1e-9; the
    first thrust is the nominal hover thrust, not the initial estimate's."""
    pytest.importorskip("rclpy")
    from mmtla_control.plants.heli import NOMINAL_THETA, HeliModel

    u, u_in_process = _lockstep_commands(66, scenario="heli_square", plant="heli-plant")
    np.testing.assert_allclose(u, u_in_process, rtol=0, atol=1e-9)
    assert u[0, 0] == pytest.approx(HeliModel.hover_thrust(np.zeros(6), NOMINAL_THETA),
                                    abs=1e-12)
