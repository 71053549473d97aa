"""TRMS: simulator vs controller model, decoupling matrix, EKF, guarded controller."""

import math

import numpy as np
import pytest

from mmtla_control.core import EstimatorBank, Scheme
from mmtla_control.core.ekf import ContinuousDiscreteEKF
from mmtla_control.core.linearizing import MIMOLinearizingController
from mmtla_control.core.loop import simulate_mimo
from mmtla_control.core.reference import FilteredSquare, MultiReference, Step
from mmtla_control.plants.trms import (
    BOX_LOWER,
    BOX_UPPER,
    NOMINAL_THETA,
    THESIS_MODELS,
    TRMSModel,
    decoupling_matrix,
)
from mmtla_control.registry import PLANTS
from trms_sim.model import TRMSParams, TRMSPlant, trms_rhs

RNG = np.random.default_rng(5)
MODEL = TRMSModel()
TRMS = PLANTS["trms"]
A_OBS = np.diag([-3.0, -8.0, -3.0, -3.0, -8.0, -3.0])
GAINS = [[60.0, 45.0, 30.0], [15.0, 30.0, 15.0]]


def eq_5_51(x, u, th):
    """(5.51) typed in again from the thesis, with the sin(2 x1) correction."""
    x1, x2, _, x4, x5, x6 = x
    return np.array([
        x2,
        th[0] * x5**2 + th[1] * x5 - th[2] * math.sin(x1) - th[3] * x2
        + th[4] * x4**2 * math.sin(2 * x1) - th[5] * x4 * x5**2 * math.cos(x1)
        - th[6] * x4 * x5 * math.cos(x1),
        x4,
        th[7] * x6**2 + th[8] * x6 - th[9] * x4 - th[10] * x5**2 - th[11] * x5,
        -th[12] * x5 + th[13] * u[0],
        -th[14] * x6 + th[15] * u[1],
    ])


def test_theta_from_table_5_1_matches_the_notes():
    # NOMINAL_THETA is printed to 4-6 significant figures: half a unit in the last digit is
    # at most 1.6e-4 of an entry (0.003077), hence rtol 2e-4; atol 1e-5 is twice the half
    # unit of the five-decimal entries (measured: at most 4.7e-6 absolute)
    np.testing.assert_allclose(TRMSParams().theta, NOMINAL_THETA, rtol=2e-4, atol=1e-5)


def test_simulator_and_controller_model_match_5_51_at_random_states():
    par = TRMSParams()
    th = par.theta
    for _ in range(200):
        x = RNG.normal(scale=1.5, size=6)
        u = RNG.uniform(-2.5, 2.5, size=2)
        ref = eq_5_51(x, u, th)
        np.testing.assert_allclose(trms_rhs(x, u, par), ref, rtol=1e-12, atol=1e-12)
        f0, W = MODEL.regressor(x, u)
        np.testing.assert_allclose(f0 + W @ th, ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(MODEL.f(x, u, th), ref, rtol=1e-12, atol=1e-12)


def test_lead_lag_has_unit_dc_gain_and_the_thesis_high_frequency_gain():
    par = TRMSParams()
    x6 = np.array([0.0, 0.0, 0.0, 0.0, 0.7, 0.0])
    M1 = par.a1 * 0.7**2 + par.b1 * 0.7
    hf = trms_rhs(np.append(x6, 0.0), [0, 0], par, lead_lag=True)[3]  # z = 0: only 1.75 M1
    dc = trms_rhs(np.append(x6, M1), [0, 0], par, lead_lag=True)[3]  # z = M1: DC
    np.testing.assert_allclose(hf, trms_rhs(x6, [0, 0], par)[3], rtol=1e-12)
    np.testing.assert_allclose(dc, par.kc * M1 / par.l2, rtol=1e-12)


def _y3(x, u, th):
    """y''' by differentiating yhat'' = (F2, F4) along the flow numerically."""
    h = 1e-6
    xd = MODEL.f(x, u, th)
    grad = []
    for i in range(2):
        g = np.zeros(6)
        for k in range(6):
            dx = np.zeros(6)
            dx[k] = h
            g[k] = (MODEL.output_derivatives(x + dx, th)[i, 2]
                    - MODEL.output_derivatives(x - dx, th)[i, 2]) / (2 * h)
        grad.append(g @ xd)
    return np.array(grad)


def test_decoupling_matrix_matches_finite_differences_of_y3_in_u():
    th = NOMINAL_THETA
    for _ in range(20):
        x = RNG.normal(scale=0.8, size=6)
        u = RNG.uniform(-2.0, 2.0, size=2)
        B, A = MODEL.lie_terms(x, th)
        np.testing.assert_allclose(A, decoupling_matrix(x, th), rtol=1e-12)
        # _y3 is a central difference with h = 1e-6: round-off about eps |y''| / h = 2e-10 |y''|
        # per gradient entry, so 1e-5 / 1e-6 bound its error with margin
        np.testing.assert_allclose(B + A @ u, _y3(x, u, th), rtol=1e-5, atol=1e-6)
        du = 1e-3
        for j in range(2):
            e = np.zeros(2)
            e[j] = du
            col = (_y3(x, u + e, th) - _y3(x, u - e, th)) / (2 * du)
            # y''' is affine in u, so this difference has no truncation error; what is left is
            # _y3's round-off (about 2e-10 |y''|) divided by 2 du = 2e-3, well inside 1e-4
            np.testing.assert_allclose(col, A[:, j], rtol=1e-4, atol=1e-6)
        Bc, Ac, yh = MODEL.control_terms(x, th)
        np.testing.assert_allclose(Bc, B, rtol=1e-12)
        np.testing.assert_allclose(Ac, A, rtol=1e-12)
        np.testing.assert_allclose(yh, MODEL.output_derivatives(x, th), rtol=1e-12)


def test_decoupling_matrix_is_singular_where_the_notes_say():
    th = NOMINAL_THETA
    x = np.array([0.2, 0.0, 0.0, 0.0, -th[1] / (2 * th[0]), 0.5])
    # the notes print the singular value -1.089 to three decimals
    assert abs(x[4] + 1.089) < 1e-3
    assert abs(np.linalg.det(decoupling_matrix(x, th))) < 1e-12


def test_thesis_placement_does_not_contain_the_nominal_parameters():
    from mmtla_control.core.placement import hull_distance

    d = hull_distance(NOMINAL_THETA, THESIS_MODELS)
    # 1.98 is the distance as the docs quote it (three figures); the claim under test is
    # that the nominal vector is outside the hull, the distance only has to be that one
    assert not d.inside and d.distance == pytest.approx(1.98, abs=0.02)


def test_ekf_recovers_the_unmeasured_rotor_momenta_on_a_noiseless_run():
    plant = TRMSPlant(fidelity="thesis", x0=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    ekf = ContinuousDiscreteEKF(MODEL, TRMS.measured_states, x0=[0.0, 0.0, 0.0, 0.0, 0.8, -0.5])
    dt = 1e-3
    err0 = None
    for k in range(15000):
        t = k * dt
        u = np.array([1.2 + 0.6 * math.sin(0.9 * t), 0.4 * math.sin(1.7 * t)])
        ekf.update(plant.measure())
        if err0 is None:
            err0 = np.abs(ekf.x[4:] - plant.state[4:]).max()
        plant.step(u, dt)
        ekf.predict(u, NOMINAL_THETA, dt)
    assert err0 > 0.4
    # noiseless run: the estimate converges to within the integrators' difference
    # (measured 1.3e-6); 1e-3 is 0.125 % of the initial error of the rotor momenta (0.8)
    assert np.abs(ekf.x[4:] - plant.state[4:]).max() < 1e-3
    assert np.abs(ekf.x - plant.state).max() < 1e-3


def _true_model_scheme():
    bank = EstimatorBank(MODEL, A_OBS, 0.0, BOX_LOWER - 1, BOX_UPPER + 1, [NOMINAL_THETA],
                         adapt=False)
    return Scheme("true", bank)


def test_true_parameters_give_vanishing_tracking_error():
    """Exact linearization: with the true theta the loop is e''' + c e'' + ... = 0."""
    plant = TRMSPlant(fidelity="thesis")
    ctl = MIMOLinearizingController(MODEL, GAINS, u_limit=None)
    ref = MultiReference((FilteredSquare(0.2, 40.0, 1.0), FilteredSquare(0.3, 40.0, 1.0)))
    res = simulate_mimo(plant, _true_model_scheme(), ctl, ref, 3, 15.0, 1e-3, observer=None,
                        record_every=10)
    e = res.yd[:, :, 0] - res.y
    # zero initial error and a smooth reference: only the zero-order hold of u remains
    # measured 5.0e-6 and, after 10 s, 1.2e-6; the bounds are far below the tracking
    # errors of any estimated theta (Tables 5.2-5.7)
    assert np.abs(e).max() < 1e-4
    assert np.abs(e[res.t > 10]).max() < 1e-5


def test_controller_stays_finite_and_within_limits_through_the_singular_set():
    """A pitch-down command drives x5 through -th2/(2 th1) = -1.089, where A11 = 0."""
    for fidelity, scheme in (("lab", _true_model_scheme()), ("lab", None)):
        plant = TRMSPlant(fidelity=fidelity, seed=3)
        ctl = MIMOLinearizingController(MODEL, GAINS, u_limit=2.5)
        ekf = ContinuousDiscreteEKF(MODEL, TRMS.measured_states)
        ref = MultiReference((Step(-1.2), Step(0.5)))  # below the reachable pitch range
        if scheme is None:
            from mmtla_control.core.weights import SecondLevelWeights

            bank = EstimatorBank(MODEL, A_OBS, 100.0, BOX_LOWER, BOX_UPPER, THESIS_MODELS)
            scheme = Scheme("mmtla", bank, weights=SecondLevelWeights(4, 1000.0))
        res = simulate_mimo(plant, scheme, ctl, ref, 3, 20.0, 1e-3, ekf, "nominal",
                            NOMINAL_THETA, record_every=1)
        assert np.all(np.isfinite(res.u))
        assert np.all(np.abs(res.u) <= 2.5)
        assert res.counters["non_finite_u"] == 0
        assert np.all((res.theta_bank >= BOX_LOWER) & (res.theta_bank <= BOX_UPPER))
        if scheme.name == "true":
            # the controller's singular set is the plant's: x5 crosses it and the
            # guard reports how close the decoupling matrix came to singular
            assert res.x[:, 4].min() < -1.089
            assert res.counters["near_singular"] > 0
            assert res.counters["min_sigma"] < 1e-3


def test_lab_fidelity_quantizes_saturates_and_delays():
    plant = TRMSPlant(fidelity="lab", noise_std=0.0, counts_per_rev=4096)
    q = 2 * math.pi / 4096
    plant.step([10.0, -10.0], 1e-3)  # delayed: the first period still applies 0 V
    assert plant.x[4] == 0.0 and plant.x[5] == 0.0
    plant.step([0.0, 0.0], 1e-3)  # now the saturated +-2.5 V of the previous command
    # the Euler estimate of one 1 ms step of the first-order motor; the exact response
    # differs from it by about a dt / 2 = 5e-4 relative (a = 1 / 1.1 s^-1), so 1e-2 holds it
    assert plant.x[4] == pytest.approx(1e-3 * 1.1 / 1.1 * 2.5, rel=1e-2)
    for _ in range(3000):
        plant.step([2.5, 0.0], 1e-3)
    y = plant.measure()
    # angles are whole encoder counts times q: y / q recovers them to round-off
    np.testing.assert_allclose(y / q, np.round(y / q), atol=1e-9)
    assert plant.state[0] <= 1.0


def test_bad_trms_parameters_rejected():
    with pytest.raises(ValueError, match="cross_sign"):
        TRMSParams(cross_sign="sideways")
    with pytest.raises(ValueError, match="unknown TRMS parameter"):
        TRMSParams().scaled({"mass": 2.0})
    with pytest.raises(ValueError, match="fidelity"):
        TRMSPlant(fidelity="perfect")
    with pytest.raises(ValueError, match="output 0"):
        MIMOLinearizingController(MODEL, [[1.0, -2.0, 3.0], [15.0, 30.0, 15.0]])
