import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mmtla_control.core import (
    EstimatorBank,
    LinearizingController,
    Scheme,
    SecondLevelWeights,
    ThetaSchedule,
    simulate,
)
from mmtla_control.core.reference import Sine
from mmtla_control.core.weights import simplex_qp
from mmtla_control.plants.siso import Numerical384
from mmtla_control.simulators.siso import numerical_3_84

errs = arrays(float, (5, 3), elements=st.floats(-1e3, 1e3, allow_nan=False))


@settings(max_examples=150, deadline=None)
@given(errs, st.sampled_from(["gradient", "algebraic"]), st.booleans())
def test_weights_stay_on_the_simplex_for_random_errors(E, method, normalized):
    w = SecondLevelWeights(5, gamma=500.0, normalized=normalized, method=method)
    for k in range(5):
        w.step(E * (k + 1), 1e-3)
        assert np.all(w.w >= 0.0)
        assert abs(w.w.sum() - 1.0) < 1e-9


def test_identical_models_leave_the_weights_where_they_are():
    w = SecondLevelWeights(3, gamma=1000.0, w0=[0.2, 0.3, 0.5])
    E = np.tile([0.1, -0.2, 0.3], (3, 1))
    for _ in range(100):
        w.step(E, 1e-3)
    np.testing.assert_allclose(w.w, [0.2, 0.3, 0.5], atol=1e-12)


def test_gradient_law_drives_E_w_to_zero_for_a_static_consistent_E():
    rng = np.random.default_rng(0)
    w_true = np.array([0.1, 0.6, 0.3])
    B = rng.normal(size=(3, 4))
    E = B - (w_true @ B)  # rows e_j with sum_j w_true_j e_j = 0
    w = SecondLevelWeights(3, gamma=5.0, normalized=False)
    for _ in range(20000):
        w.step(E, 1e-3)
    # the law converges exponentially (measured 4e-15 after 20 s); 1e-6 asks only that it
    # has converged, not how fast
    np.testing.assert_allclose(w.w, w_true, atol=1e-6)


def test_simplex_qp_matches_brute_force():
    from scipy.optimize import minimize

    rng = np.random.default_rng(5)
    for _ in range(20):
        M = rng.normal(size=(5, 5))
        R = M @ M.T + 1e-3 * np.eye(5)
        ref = minimize(lambda v: v @ R @ v, np.full(5, 0.2), method="SLSQP",
                       bounds=[(0, 1)] * 5,
                       constraints=[{"type": "eq", "fun": lambda v: v.sum() - 1}],
                       options={"ftol": 1e-15, "maxiter": 500})
        w = simplex_qp(R, np.full(5, 0.2))
        assert w @ R @ w <= ref.fun + 1e-9
        assert abs(w.sum() - 1) < 1e-12 and np.all(w >= 0)


@pytest.mark.parametrize("method", ["gradient", "algebraic"])
def test_theta_s_converges_inside_the_hull_with_persistent_excitation(method):
    """Constant theta = 5 inside conv{-7, 8}, PE sine: theta_s -> theta and sum w_j e_j -> 0."""
    m = Numerical384()
    bank = EstimatorBank(m, -5 * np.eye(3), 10.0, [-7.0], [8.0], [[-7.0], [8.0]])
    weights = SecondLevelWeights(2, gamma=1000.0, method=method)
    scheme = Scheme("mmtla", bank, weights=weights)
    res = simulate(numerical_3_84, np.zeros(3), scheme, LinearizingController(m, [4.0, 4.0]),
                   Sine(2.0, 1.0), 2, 10.0, 1e-3, ThetaSchedule([5.0]), record_every=10,
                   continuous_control=True)
    late = res.t >= 2.0
    # theta_s equals theta from t = 2 s although the first-level models themselves
    # are still far from it (the point of the second level; measured 1e-13).
    assert np.max(np.abs(res.theta_c[late, 0] - 5.0)) < 1e-6
    assert np.min(np.abs(res.theta_bank[-1, :, 0] - 5.0)) > 0.5
    E = bank.errors(res.x_final)
    assert np.linalg.norm(weights.w @ E) < 1e-6 * np.linalg.norm(E)


def test_bad_weight_parameters_are_rejected():
    with pytest.raises(ValueError, match="gamma_w"):
        SecondLevelWeights(3, gamma=-1.0)
    with pytest.raises(ValueError, match="w0 has 2 entries"):
        SecondLevelWeights(3, w0=[0.5, 0.5])
    with pytest.raises(ValueError, match="unknown weight method"):
        SecondLevelWeights(3, method="magic")
