import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmtla_control.core.bank import EstimatorBank, NonlinearEstimatorBank
from mmtla_control.core.integrate import rk4_step2
from mmtla_control.plants.siso import CartPendulum, RobotArm

LO, HI = np.array([7.0, -37.0]), np.array([16.0, -32.0])
VERTS = np.array([[7.0, -37.0], [7.0, -32.0], [16.0, -37.0], [16.0, -32.0]])


def test_bank_models_start_with_zero_state_error():
    bank = EstimatorBank(RobotArm(), -10 * np.eye(3), 100.0, LO, HI, VERTS)
    bank.reset([0.3, -0.1, 0.2])
    np.testing.assert_array_equal(bank.errors([0.3, -0.1, 0.2]), 0.0)


def test_vectorized_derivative_equals_model_by_model_loop():
    rng = np.random.default_rng(1)
    m = RobotArm()
    bank = EstimatorBank(m, -10 * np.eye(3), [100.0, 50.0], LO, HI, VERTS, project=False)
    x = rng.normal(size=3)
    f0, W = m.regressor(x, 0.7)
    xhat = rng.normal(size=(4, 3))
    th = VERTS + rng.normal(size=(4, 2))
    dx, dth = bank.derivative(xhat, th, x, f0, W)
    for j in range(4):
        e = xhat[j] - x
        np.testing.assert_allclose(dx[j], bank.A @ e + f0 + W @ th[j], rtol=1e-13)
        np.testing.assert_allclose(dth[j], -bank.Gamma @ W.T @ bank.P @ e, rtol=1e-12)


def test_affine_transition_equals_generic_rk4_of_the_derivative():
    rng = np.random.default_rng(2)
    m = RobotArm()
    bank = EstimatorBank(m, -10 * np.eye(3), 100.0, LO, HI, VERTS, project=False)
    x = rng.normal(size=3)
    bank.reset(x + 0.01)
    bank.theta = VERTS * 1.0
    f0, W = m.regressor(x, -0.4)
    a, b = rk4_step2(lambda p, q: bank.derivative(p, q, x, f0, W), bank.xhat, bank.theta, 1e-3)
    bank.step(x, -0.4, 1e-3)
    np.testing.assert_allclose(bank.xhat, a, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(bank.theta, b, rtol=1e-12, atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.floats(1.0, 1e4))
def test_estimates_stay_inside_the_box_for_random_inputs(seed, gain):
    rng = np.random.default_rng(seed)
    m = RobotArm()
    bank = EstimatorBank(m, -10 * np.eye(3), gain, LO, HI, VERTS)
    bank.reset(np.zeros(3))
    for _ in range(50):
        x = rng.normal(scale=3.0, size=3)
        bank.step(x, float(rng.normal(scale=20.0)), 1e-3)
        assert np.all(bank.theta >= LO) and np.all(bank.theta <= HI)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_nonlinear_bank_estimates_stay_inside_the_box(seed):
    rng = np.random.default_rng(seed)
    lo, hi = np.array([-3.0, -0.4, -3.0]), np.array([3.0, 0.4, 3.0])
    from mmtla_control.core.placement import box_vertices

    bank = NonlinearEstimatorBank(CartPendulum(), [-5.0, -5.0], 1.0, lo, hi, box_vertices(lo, hi))
    bank.reset(np.zeros(2))
    for _ in range(50):
        x = rng.normal(scale=1.0, size=2)
        bank.step(x, float(rng.normal(scale=10.0)), 1e-3)
        assert np.all(np.isfinite(bank.xhat))
        assert np.all(bank.theta >= lo) and np.all(bank.theta <= hi)


def test_nonlinear_bank_matches_thesis_adaptive_law_4_57():
    m = CartPendulum()
    lo, hi = np.array([-3.0, -0.4, -3.0]), np.array([3.0, 0.4, 3.0])
    bank = NonlinearEstimatorBank(m, [-5.0, -5.0], [1.0, 2.0, 3.0], lo, hi, [[1.0, -0.1, 0.9]],
                                  project=False)
    x = np.array([0.3, 0.7])
    u = 1.5
    th = np.array([[1.1, -0.12, 0.85]])
    xhat = x + np.array([[0.0, 0.02]])
    _, dth = bank.derivative(xhat, th, x, u, m.np_terms(x))
    s, c, g = np.sin(x[0]), np.cos(x[0]), 9.81
    t1, t2, t3 = th[0]
    e2 = 0.02
    den = (t2 * c * c + t3) ** 2
    expected = [
        -1.0 * (t2 * g * s * c * c + t3 * g * s) * e2 / den,
        -2.0 * (t3 * x[1] ** 2 * s * c - t1 * g * s * c * c - u * c**3) * e2 / den,
        -3.0 * (-t1 * g * s - t2 * x[1] ** 2 * s * c - u * c) * e2 / den,
    ]
    np.testing.assert_allclose(dth[0], expected, rtol=1e-12)


def test_bad_construction_is_rejected_with_a_reason():
    m = RobotArm()
    with pytest.raises(ValueError, match="not Hurwitz"):
        EstimatorBank(m, np.eye(3), 1.0, LO, HI, VERTS)
    with pytest.raises(ValueError, match="outside the projection box"):
        EstimatorBank(m, -np.eye(3), 1.0, LO, HI, [[6.0, -35.0]])
    with pytest.raises(ValueError, match="shape"):
        EstimatorBank(m, -np.eye(3), 1.0, LO, HI, [[7.0, -35.0, 1.0]])
    with pytest.raises(ValueError, match="inverted"):
        EstimatorBank(m, -np.eye(3), 1.0, HI, LO, VERTS)


def test_non_finite_measurement_raises_instead_of_propagating():
    bank = EstimatorBank(RobotArm(), -10 * np.eye(3), 1.0, LO, HI, VERTS)
    bank.reset(np.zeros(3))
    with pytest.raises(FloatingPointError):
        bank.step([np.nan, 0.0, 0.0], 0.0, 1e-3)
