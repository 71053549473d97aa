"""3-DOF helicopter: simulator vs (6.19), the extended decoupling, model following."""

import math

import numpy as np
import pytest

from heli_sim.model import HeliParams, HeliPlant, heli_rhs
from mmtla_control.core import EstimatorBank, Scheme
from mmtla_control.core.ekf import ContinuousDiscreteEKF
from mmtla_control.core.linearizing import DynamicExtensionController
from mmtla_control.core.loop import simulate_mimo
from mmtla_control.core.reference import FilteredSquare, MultiReference
from mmtla_control.plants.heli import BOX_LOWER, BOX_UPPER, NOMINAL_THETA, HeliModel
from mmtla_control.registry import PLANTS

RNG = np.random.default_rng(9)
MODEL = HeliModel()
HELI = PLANTS["heli"]
A_OBS = np.diag([-1.0, -2.0, -1.0, -2.0, -1.0, -2.0])
GAINS = [[16.0, 32.0, 24.0, 8.0], [16.0, 32.0, 24.0, 8.0]]


def eq_6_19(x, u, th):
    x1, x2, x3, x4, _, x6 = x
    return np.array([
        x2, th[0] * math.cos(x1) + th[1] * math.sin(x1) + th[2] * x2 + th[3] * math.cos(x3) * u[0],
        x4, th[4] * math.cos(x3) + th[5] * math.sin(x3) + th[6] * x4 + th[7] * u[1],
        x6, th[8] * x6 + th[9] * math.sin(x3) * u[0]])


def test_theta_from_table_6_1_with_the_corrections():
    # NOMINAL_THETA is printed to 3-4 significant figures: half a unit in the last digit is
    # at most 1.3e-3 of an entry above 0.1 (-0.378), hence rtol 2e-3; the entries below 0.05
    # (-0.00116, -0.0227, -0.0061) are printed to 1e-5 / 1e-4, hence atol 1e-4 (measured:
    # at most 5.5e-4 absolute, on th6 = -6.153)
    np.testing.assert_allclose(HeliParams().theta, NOMINAL_THETA, rtol=2e-3, atol=1e-4)
    # the typo'd J_elevation = 0.086 would put theta_1 far outside every model
    assert HeliParams(J_e=0.086).theta[0] < 2 * BOX_LOWER[0]


def test_simulator_and_model_match_6_19_at_random_states():
    par = HeliParams()
    th = par.theta
    for _ in range(200):
        x = RNG.normal(size=6)
        u = RNG.normal(scale=5.0, size=2)
        ref = eq_6_19(x, u, th)
        sim = heli_rhs(list(x), 0.5 * (u[0] + u[1]), 0.5 * (u[0] - u[1]), par)
        np.testing.assert_allclose(sim, ref, rtol=1e-12, atol=1e-12)
        f0, W = MODEL.regressor(x, u)
        np.testing.assert_allclose(f0 + W @ th, ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(MODEL.f(x, u, th), ref, rtol=1e-12, atol=1e-12)


def _ext_flow(X, ubar, u2, th):
    x, z = X[:6], X[6:]
    return np.concatenate([MODEL.f(x, np.array([z[0], u2]), th), [z[1], ubar]])


def test_extended_decoupling_matches_finite_differences_and_its_determinant():
    th = NOMINAL_THETA
    h = 1e-6
    for _ in range(25):
        X = RNG.normal(size=8)
        X[6] = 3.0 + RNG.normal()
        ubar, u2 = RNG.normal(size=2)
        B, A, yh = MODEL.extension_terms(X[:6], X[6:], th)
        Xd = _ext_flow(X, ubar, u2, th)
        for k in range(4):  # each derivative is the flow derivative of the one before
            def gk(XX, k=k):
                return MODEL.extension_terms(XX[:6], XX[6:], th)[2][:, k]
            num = (gk(X + h * Xd) - gk(X - h * Xd)) / (2 * h)
            expect = yh[:, k + 1] if k < 3 else B + A @ [ubar, u2]
            # central difference with h = 1e-6: truncation O(h^2) and round-off O(eps |g| / h),
            # about 2e-10 |g|; 1e-5 bounds both for these random states, a wrong term is far larger
            np.testing.assert_allclose(num, expect, rtol=1e-5, atol=1e-5)
        assert np.linalg.det(A) == pytest.approx(th[3] * th[7] * th[9] * X[6], rel=1e-9)
        # the static decoupling matrix is singular: u2 is absent from y''
        x = X[:6]
        col_u2 = MODEL.f(x, np.array([X[6], 1.0]), th) - MODEL.f(x, np.array([X[6], 0.0]), th)
        assert col_u2[1] == 0.0 and col_u2[5] == 0.0


def _true_scheme():
    # the exact parameters of the simulated rig (NOMINAL_THETA is rounded to 4 digits)
    bank = EstimatorBank(MODEL, A_OBS, 0.0, BOX_LOWER - 1, BOX_UPPER + 1, [HeliParams().theta],
                         adapt=False)
    return Scheme("true", bank)


def test_true_parameters_follow_the_reference_model():
    plant = HeliPlant(fidelity="thesis")
    ctl = DynamicExtensionController(MODEL, GAINS, 1e-3)
    ref = MultiReference((FilteredSquare(0.2, 40.0, 1.0), FilteredSquare(0.5, 40.0, 1.0)))
    res = simulate_mimo(plant, _true_scheme(), ctl, ref, 4, 20.0, 1e-3, observer=None,
                        record_every=10, outputs=HELI.output_joints)
    e = res.yd[:, :, 0] - res.y
    assert ctl.z[0] > 0  # thrust stayed positive
    # measured 4.5e-5 and, after 15 s, 2.9e-7: the residue of holding u over each 1 ms step;
    # the bounds are far below the tracking errors of any estimated theta (Table 6.2)
    assert np.abs(e).max() < 1e-4  # zero initial error; only the hold of u remains
    assert np.abs(e[res.t > 15]).max() < 1e-5


def test_controller_bounded_when_thrust_passes_near_zero():
    for fidelity in ("thesis", "lab"):
        plant = HeliPlant(fidelity=fidelity, seed=2)
        ctl = DynamicExtensionController(MODEL, GAINS, 1e-3, v_max=24.0, z1_min=0.2)
        ekf = ContinuousDiscreteEKF(MODEL, HELI.measured_states)
        ref = MultiReference((FilteredSquare(0.3, 20.0, 1.0), FilteredSquare(0.8, 20.0, 1.0)))
        bank = EstimatorBank(MODEL, A_OBS, 1.0, BOX_LOWER, BOX_UPPER, [BOX_LOWER])
        scheme = Scheme("single", bank)
        scheme.reset(np.zeros(6))

        class ZeroStart(DynamicExtensionController):
            def prepare(self, theta, x):
                self.reset(0.0)  # start with no thrust at all: det A_e = 0

        ctl.__class__ = ZeroStart
        res = simulate_mimo(plant, scheme, ctl, ref, 4, 10.0, 1e-3, ekf, "nominal",
                            NOMINAL_THETA, record_every=1, outputs=HELI.output_joints)
        vf = 0.5 * (res.u[:, 0] + res.u[:, 1])
        vb = 0.5 * (res.u[:, 0] - res.u[:, 1])
        assert np.all(np.isfinite(res.u))
        assert np.all(np.abs(vf) <= 24.0 + 1e-9) and np.all(np.abs(vb) <= 24.0 + 1e-9)
        assert res.counters["low_thrust"] > 0 and res.counters["non_finite_u"] == 0


def test_lab_helicopter_quantizes_lags_and_stops():
    plant = HeliPlant(fidelity="lab", noise_std=0.0)
    plant.step([10.0, 0.0], 1e-3)  # delayed: nothing yet
    assert np.all(plant.motor == 0.0)
    plant.step([10.0, 0.0], 1e-3)
    assert 0.0 < plant.motor[0] < 5.0  # first-order lag towards Vf = 5 V
    for _ in range(5000):
        plant.step([20.0, 0.0], 1e-3)
    assert plant.state[0] <= 0.6 + 1e-12  # elevation stop
    y = plant.measure()
    q = 2 * math.pi / np.array([4096, 4096, 8192])
    # angles are whole encoder counts times q: y / q recovers them to round-off
    np.testing.assert_allclose(y / q, np.round(y / q), atol=1e-9)


def test_bad_helicopter_settings_rejected():
    with pytest.raises(ValueError, match="4 gains"):
        DynamicExtensionController(MODEL, [[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]], 1e-3)
    with pytest.raises(ValueError, match="not Hurwitz"):
        DynamicExtensionController(MODEL, [[16.0, -32.0, 24.0, 8.0], GAINS[1]], 1e-3)
    with pytest.raises(ValueError, match="unknown helicopter parameter"):
        HeliParams().scaled({"rotor": 2.0})
