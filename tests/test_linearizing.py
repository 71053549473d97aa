import numpy as np
import pytest

from mmtla_control.core import EstimatorBank, LinearizingController, Scheme, ThetaSchedule, simulate
from mmtla_control.core.linearizing import NonlinearLinearizingController, virtual_input
from mmtla_control.core.reference import ExpRiseSine, Sine
from mmtla_control.plants.siso import CartPendulum, RobotArm
from mmtla_control.simulators.siso import robot_arm


def test_virtual_input_formula():
    c = np.array([2.0, 3.0])
    yd = np.array([1.0, 0.5, -0.25])
    y = np.array([0.8, 0.1])
    assert virtual_input(c, yd, y) == pytest.approx(-0.25 + 2.0 * 0.2 + 3.0 * 0.4)


def test_true_parameters_give_exact_linearization_and_vanishing_error():
    """With the true theta and no adaptation the closed loop is e''' + c3 e'' + c2 e' + c1 e = 0."""
    m = RobotArm()
    th = [10.0, -33.0]
    bank = EstimatorBank(m, -10 * np.eye(3), 0.0, [7, -37], [16, -32], [th], adapt=False)
    ctl = LinearizingController(m, [125, 75, 15])
    res = simulate(robot_arm, np.zeros(3), Scheme("true", bank), ctl,
                   ExpRiseSine(2.0, 0.6, 1.8 * np.pi), 3, 8.0, 1e-3, ThetaSchedule(th),
                   record_every=10, continuous_control=True)
    e = res.yd[:, 0] - res.y
    # The reference starts with y_d''(0) = 2.4 omega != 0 while the arm is at rest, so
    # the error starts nonzero and decays with the triple pole at -5 (e ~ t^2 e^{-5t}).
    assert np.max(np.abs(e)) > 1e-2
    # at 5 s, t^2 e^{-5t} = 3.5e-10 times the initial error's scale: 1e-5 leaves room
    # for the integration error of the 1 ms RK4 loop
    assert np.max(np.abs(e[res.t >= 5.0])) < 1e-5


def test_non_hurwitz_gains_rejected():
    with pytest.raises(ValueError, match="not Hurwitz"):
        LinearizingController(RobotArm(), [125.0, -75.0, 15.0])
    with pytest.raises(ValueError, match="need 3"):
        LinearizingController(RobotArm(), [1.0, 2.0])


def test_nonlinear_controller_stays_bounded_where_g_vanishes_and_never_emits_nan():
    ctl = NonlinearLinearizingController(CartPendulum(), [8.0, 10.0], u_limit=50.0)
    theta = np.array([1.2, -0.1, 0.8])
    yd = np.array([0.5, 0.0, 0.0])
    grid = np.concatenate([np.linspace(-np.pi / 2 - 0.01, np.pi / 2 + 0.01, 101),
                           np.pi / 2 + np.array([-1e-5, 0.0, 1e-5])])
    for x1 in grid:
        u = ctl(np.array([x1, 0.0]), theta, yd)
        assert np.isfinite(u) and abs(u) <= 50.0
    assert ctl.info.denominator_guarded > 0
    # d(theta) <= 0 (unphysical estimate) is floored, not inverted
    u = ctl(np.array([0.1, 0.0]), np.array([1.2, 0.0, -3.0]), yd)
    assert np.isfinite(u)
    # a NaN state holds the last good value instead of reaching the actuator
    last = ctl.last_u
    assert ctl(np.array([np.nan, 0.0]), theta, yd) == last
    assert ctl.info.non_finite == 1


def test_sine_reference_derivatives_are_exact():
    r = Sine(2.0, 3.0, 0.1)
    t = np.linspace(0, 2, 5)
    d = r.derivatives(t, 3)
    np.testing.assert_allclose(d[1], 6.0 * np.cos(3 * t + 0.1))
    np.testing.assert_allclose(d[3], -54.0 * np.cos(3 * t + 0.1))


def test_exp_rise_sine_derivatives_match_finite_differences():
    r = ExpRiseSine(2.0, 0.6, 1.8 * np.pi)
    t = np.linspace(0.1, 3.0, 7)
    h = 1e-5
    d = r.derivatives(t, 3)
    for k in range(3):
        num = (r.derivatives(t + h, 3)[k] - r.derivatives(t - h, 3)[k]) / (2 * h)
        # h = 1e-5: truncation h^2 / 6 |y^(k+3)| <= 2e-7 (|y^(5)| ~ 2 (1.8 pi)^5 = 1.2e4) and
        # round-off eps |y^(k)| / h ~ 2e-8; 1e-5 bounds both with margin
        np.testing.assert_allclose(d[k + 1], num, rtol=1e-6, atol=1e-5)
