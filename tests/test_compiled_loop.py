"""The compiled MIMO loop against the Python loop it replaces (core.compiled_loop).

Every shipped TRMS and helicopter scenario, both fidelities and both schemes over
a short horizon (trms_faults with its events moved into it), one scenario over its
full horizon, the configurations it refuses, and its bank kernel bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from mmtla_control.core import EstimatorBank, Scheme, SecondLevelWeights
from mmtla_control.core.compiled_kernels import (
    bank_work,
    compressed_rows,
    ekf_predict_covariance_into,
    ekf_update_selected_into,
    gemm_matches_blas,
    sparse_bank_step_into,
    weights_gradient_step_into,
)
from mmtla_control.core.compiled_loop import (
    CompiledLoopUnsupported,
    simulate_mimo_compiled,
    simulate_mimo_fast,
)
from mmtla_control.core.kernels import (
    affine_bank_step,
    ekf_predict_covariance,
    ekf_update_selected,
    weights_gradient_step,
)
from mmtla_control.core.loop import simulate_mimo
from mmtla_control.plants import heli, trms
from mmtla_control.runner import build_parts
from mmtla_control.scenario import builtin_scenarios, load_scenario

SHIPPED = builtin_scenarios()
MIMO = ("trms_step", "trms_sine", "trms_square", "trms_faults", "heli_square")
FIELDS = ("t", "x", "xhat", "y", "yd", "u", "theta_c", "theta_true", "theta_bank", "w",
          "sigma")
TOL = 1e-9


def _scenario(name: str, horizon: float | None):
    scn = load_scenario(SHIPPED[name])
    if name == "trms_faults" and horizon is not None:
        # the tail-rotor loss and the stuck pitch encoder within the short horizon
        scn.changes = [(1.0, scn.changes[0][1])]
        scn.encoder_faults = [(1.5, 0.5, i, n) for _, _, i, n in scn.encoder_faults]
    return scn


def _run(scn, fidelity: str, scheme: int, horizon: float, loop, observer: bool = True):
    if scn.plant == "heli":
        from heli_sim import make_plant
    else:
        from trms_sim import make_plant
    parts = build_parts(scn, scn.schemes[scheme])
    every = int(round(1.0 / (scn.rate_hz * scn.control_period)))
    res = loop(make_plant(scn, fidelity), parts.scheme, parts.controller, scn.make_reference(),
               parts.order, horizon, scn.control_period, parts.observer if observer else None,
               scn.ekf.get("theta", "nominal"), parts.nominal, every,
               scn.freeze_when_saturated, parts.outputs)
    return res, parts


def _assert_same(a, b, what: str) -> None:
    assert a.scheme == b.scheme
    for f in FIELDS:
        va, vb = getattr(a, f), getattr(b, f)
        if va is None:
            assert vb is None, f"{what}: {f}"
            continue
        assert va.shape == vb.shape, f"{what}: {f} shape"
        np.testing.assert_allclose(vb, va, rtol=0, atol=TOL, err_msg=f"{what}: {f}")
    assert set(a.counters) == set(b.counters)
    for k, v in a.counters.items():
        assert b.counters[k] == pytest.approx(v, abs=TOL), f"{what}: counter {k}"


@pytest.mark.parametrize("name", MIMO)
@pytest.mark.parametrize("fidelity", ["thesis", "lab"])
@pytest.mark.parametrize("scheme", [0, 1], ids=["mmtla", "single"])
def test_compiled_loop_equals_the_python_loop(name, fidelity, scheme):
    horizon = 2.5
    py, pp = _run(_scenario(name, horizon), fidelity, scheme, horizon, simulate_mimo)
    cc, pc = _run(_scenario(name, horizon), fidelity, scheme, horizon, simulate_mimo_compiled)
    what = f"{name} {fidelity} {pp.scheme.name}"
    _assert_same(py, cc, what)
    # the objects end where the Python loop leaves them
    np.testing.assert_allclose(pc.scheme.bank.theta, pp.scheme.bank.theta, rtol=0, atol=TOL)
    np.testing.assert_allclose(pc.observer.x, pp.observer.x, rtol=0, atol=TOL)
    np.testing.assert_allclose(pc.observer.P, pp.observer.P, rtol=0, atol=TOL)
    if pp.scheme.weights is not None:
        np.testing.assert_allclose(pc.scheme.weights.w, pp.scheme.weights.w, rtol=0, atol=TOL)
    assert cc.timing.keys() == {"compiled"} and cc.wall_time > 0


def test_faults_are_exercised_in_the_short_horizon():
    """The moved trms_faults events act: the stuck encoder holds, the gain changes."""
    res, _ = _run(_scenario("trms_faults", 2.5), "lab", 0, 2.5, simulate_mimo_compiled)
    i0, i1 = np.searchsorted(res.t, [1.55, 1.95])
    assert np.all(res.y[i0:i1, 0] == res.y[i0, 0])
    assert np.ptp(res.x[i0:i1, 0]) > 1e-4  # the joint moves while its reading holds
    assert res.theta_true[0, 15] != res.theta_true[-1, 15]  # th16 = kt / T21 dropped


def test_full_horizon_trms_step():
    scn = _scenario("trms_step", None)
    py, _ = _run(scn, "thesis", 0, scn.horizon, simulate_mimo)
    cc, _ = _run(scn, "thesis", 0, scn.horizon, simulate_mimo_compiled)
    _assert_same(py, cc, "trms_step full horizon")


def test_without_observer():
    scn = _scenario("heli_square", 1.0)
    py, _ = _run(scn, "lab", 0, 1.0, simulate_mimo, observer=False)
    cc, _ = _run(scn, "lab", 0, 1.0, simulate_mimo_compiled, observer=False)
    _assert_same(py, cc, "heli_square without EKF")


def _trms_parts(weights):
    from mmtla_control.core.ekf import ContinuousDiscreteEKF
    from mmtla_control.core.linearizing import MIMOLinearizingController
    from mmtla_control.core.reference import MultiReference, Step
    from trms_sim.model import TRMSPlant

    model = trms.TRMSModel()
    bank = EstimatorBank(model, np.diag([-3.0, -8.0, -3.0] * 2), 100.0, trms.BOX_LOWER,
                         trms.BOX_UPPER, trms.THESIS_MODELS)
    return (TRMSPlant(), Scheme("s", bank, weights),
            MIMOLinearizingController(model, [[60, 45, 30], [15, 30, 15]], 2.5),
            MultiReference((Step(0.5), Step(1.0))), 3, 0.2, 1e-3,
            ContinuousDiscreteEKF(model, [0, 2]))


def test_unsupported_configurations_are_refused_and_the_fast_call_falls_back():
    args = _trms_parts(SecondLevelWeights(4, 1000.0, method="algebraic"))
    with pytest.raises(CompiledLoopUnsupported, match="weight law"):
        simulate_mimo_compiled(*args)
    fast = simulate_mimo_fast(*args)
    ref = simulate_mimo(*_trms_parts(SecondLevelWeights(4, 1000.0, method="algebraic")))
    _assert_same(ref, fast, "fallback")
    args = _trms_parts(SecondLevelWeights(4, 1000.0))

    class Other:
        def reset(self):
            pass

    with pytest.raises(CompiledLoopUnsupported, match="compiled_plant"):
        simulate_mimo_compiled(Other(), *args[1:])
    with pytest.raises(CompiledLoopUnsupported, match="observer"):
        simulate_mimo_compiled(*args[:7], observer=object())


@pytest.mark.parametrize("plant,frozen", [("trms", False), ("trms", True), ("heli", False)])
def test_sparse_bank_step_is_the_dense_kernel_bit_for_bit(plant, frozen):
    rng = np.random.default_rng(3)
    mod = trms if plant == "trms" else heli
    th = mod.THESIS_MODELS
    A = np.diag(-rng.uniform(1.0, 8.0, 6))
    bank = EstimatorBank(mod.TRMSModel() if plant == "trms" else mod.HeliModel(), A, 100.0,
                         mod.BOX_LOWER, mod.BOX_UPPER, th)
    N, n, p = th.shape[0], 6, th.shape[1]
    fw, iw = bank_work(N, n, p)
    sa, ca, va = compressed_rows(bank.A)
    sG, cG, vG = compressed_rows(bank.Gamma)
    X, T = rng.normal(size=(N, n)), th + rng.normal(scale=0.5, size=th.shape)
    moved_total = 0
    for _ in range(50):
        x, u = rng.normal(size=n), rng.normal(size=2) * 2.0
        f0, W = bank.model.regressor(x, u)
        Xd, Td, md, okd = affine_bank_step(X, T, x, f0, W, bank.A, bank.P, bank.Gamma,
                                           not frozen, 1e-2, 1, bank.lower, bank.upper, True)
        m, ok = sparse_bank_step_into(X, T, x, f0, W, sa, ca, va, bank.P, sG, cG, vG,
                                      not frozen, 1e-2, bank.lower, bank.upper, True, fw, iw)
        assert ok and okd and m == md
        assert np.array_equal(X, Xd) and np.array_equal(T, Td)
        moved_total += m
    assert moved_total > 0  # the projection was exercised


@pytest.mark.parametrize("fma_ok", [False, True], ids=["blas", "fma"])
def test_in_place_ekf_and_weight_kernels_are_the_python_kernels_bit_for_bit(fma_ok):
    """The compiled loop's in-place EKF and weight steps against the kernels the
    Python loop calls, on random covariances, Jacobians (dense and sparse), errors and weights (the
    TRMS's and the helicopter's sizes; errors small and large, so the weight law
    takes both its RK4 and its exact branch)."""
    if fma_ok and not gemm_matches_blas():
        pytest.skip("this machine's BLAS does not sum as the FMA chains (BLAS is used)")
    rng = np.random.default_rng(16)
    exact = 0
    for n, idx in ((6, [0, 2, 4]), (6, [0, 2]), (4, [0, 2])):
        idx = np.array(idx, dtype=np.int64)
        w = np.empty((4, n, n))
        wm, wv = np.empty((4, n, idx.size)), np.empty((2, n))
        iz = np.empty(n + 1 + n * n, dtype=np.int64)
        for k in range(200):
            L = rng.standard_normal((n, n))
            P = L @ L.T + np.eye(n)
            J = rng.standard_normal((n, n))
            if k % 2:  # sparse, as the plants' Jacobians (the products skip its zeros)
                J *= rng.random((n, n)) < 0.3
            Qd = np.diag(rng.random(n))
            R = np.diag(rng.random(idx.size))
            x, z = rng.standard_normal(n), rng.standard_normal(idx.size)
            P1 = P.copy()
            ekf_predict_covariance_into(P1, J, 1e-3, Qd, w, iz, fma_ok)
            np.testing.assert_array_equal(P1, ekf_predict_covariance(P, J, 1e-3, Qd))
            x2, P2 = x.copy(), P.copy()
            ekf_update_selected_into(x2, P2, idx, z, R, w, wm, wv, iz, fma_ok)
            xr, Pr = ekf_update_selected(x, P, idx, z, R)
            np.testing.assert_array_equal(x2, xr)
            np.testing.assert_array_equal(P2, Pr)
    for N in (3, 4, 6):
        ww, Eb = np.empty((3 * N + 8, N)), np.empty((N - 1, 6))
        for scale in (1e-3, 30.0):
            for _ in range(100):
                E = rng.standard_normal((N, 6)) * scale
                w0 = rng.dirichlet(np.ones(N))
                for normalized in (True, False):
                    wr, er = weights_gradient_step(w0, E, 1000.0, normalized, 1e-6, 1e-3, 1)
                    w2 = w0.copy()
                    e2 = weights_gradient_step_into(w2, E, 1000.0, normalized, 1e-6, 1e-3, ww,
                                                    Eb, fma_ok)
                    np.testing.assert_array_equal(w2, wr)
                    assert e2 == er
                    exact += int(er)
    assert 0 < exact < 2 * 3 * 2 * 100, "both branches of the weight law are exercised"
