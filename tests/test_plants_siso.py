"""The controller-side models against the independently written simulators."""

import numpy as np
import pytest

from mmtla_control.plants.siso import CartPendulum, Numerical384, Numerical448, RobotArm
from mmtla_control.simulators.siso import cart_pendulum, numerical_3_84, numerical_4_48, robot_arm

RNG = np.random.default_rng(11)


@pytest.mark.parametrize("model,sim,theta", [
    (Numerical384(), numerical_3_84, np.array([-3.2])),
    (RobotArm(), robot_arm, np.array([12.3, -34.1])),
])
def test_regressor_form_equals_simulator(model, sim, theta):
    for _ in range(50):
        x = RNG.normal(scale=2.0, size=model.n)
        u = float(RNG.normal(scale=5.0))
        f0, W = model.regressor(x, u)
        np.testing.assert_allclose(f0 + W @ theta, sim(0.0, x, u, theta), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("model,sim,theta", [
    (Numerical448(), numerical_4_48, np.array([2.0, 0.5])),
    (CartPendulum(), cart_pendulum, np.array([1.2, -0.1, 0.8])),
])
def test_nonlinear_form_equals_simulator(model, sim, theta):
    for _ in range(50):
        x = RNG.normal(scale=0.7, size=2)
        u = float(RNG.normal(scale=3.0))
        f0, wf, wd, g = model.np_terms(x)
        xdot = sim(0.0, x, u, theta)
        assert xdot[0] == pytest.approx(x[1], abs=1e-15)
        assert (f0 + wf @ theta + g * u) / (wd @ theta) == pytest.approx(xdot[1], rel=1e-12)


@pytest.mark.parametrize("model,sim,theta", [
    (Numerical384(), numerical_3_84, np.array([4.0])),
    (RobotArm(), robot_arm, np.array([10.0, -33.0])),
])
def test_lie_derivatives_match_finite_differences(model, sim, theta):
    """P^T (F + G u) equals d/dt of yhat^(gamma-1) along the plant flow."""
    for _ in range(20):
        x = RNG.normal(size=model.n)
        u = float(RNG.normal(scale=3.0))
        P = model.multilinear(theta)
        F, G = model.lie_terms(x)
        analytic = P @ F + (P @ G) * u
        h = 1e-6
        xd = sim(0.0, x, u, theta)
        num = (model.output_derivatives(x + h * xd, theta)[-1]
               - model.output_derivatives(x - h * xd, theta)[-1]) / (2 * h)
        # central difference with h = 1e-6: truncation O(h^2) and round-off about
        # eps |y| / h = 2e-10 |y|; 1e-6 bounds both for these random states
        assert analytic == pytest.approx(num, rel=1e-6, abs=1e-6)
        # and each lower derivative is the flow derivative of the one before
        yd = model.output_derivatives(x, theta)
        for k in range(model.gamma - 1):
            dk = (model.output_derivatives(x + h * xd, theta)[k]
                  - model.output_derivatives(x - h * xd, theta)[k]) / (2 * h)
            assert yd[k + 1] == pytest.approx(dk, rel=1e-6, abs=1e-6)
