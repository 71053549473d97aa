"""The compiled kernels against the plain numpy / filterpy formulations they replace."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from heli_sim.model import HeliPlant, heli_rhs
from mmtla_control.core import EstimatorBank, SecondLevelWeights
from mmtla_control.core.ekf import ContinuousDiscreteEKF
from mmtla_control.core.kernels import simplex_projection_1d
from mmtla_control.core.placement import enclosing_simplex
from mmtla_control.core.projection import project_simplex
from mmtla_control.plants import heli, trms
from trms_sim.model import TRMSParams, TRMSPlant, trms_rhs

A_OBS = np.diag([-3.0, -8.0, -3.0, -3.0, -8.0, -3.0])
RNG = np.random.default_rng(7)


def _bank_reference(bank: EstimatorBank, x, u, dt):
    """The one-step map of EstimatorBank.transition, then the box clip."""
    f0, W = bank.model.regressor(x, u)
    Phi, psi = bank.transition(x, f0, W, dt)
    Z = np.concatenate([bank.xhat, bank.theta], axis=1) @ Phi.T + psi
    th = np.clip(Z[:, bank.n:], bank.lower, bank.upper)
    return Z[:, : bank.n], th, int((th != Z[:, bank.n:]).any(axis=1).sum())


@pytest.mark.parametrize("models", ["thesis", "simplex"])
def test_bank_kernel_equals_the_affine_transition(models):
    th0 = trms.THESIS_MODELS if models == "thesis" else enclosing_simplex(trms.BOX_LOWER,
                                                                           trms.BOX_UPPER)
    lo, hi = np.minimum(th0.min(0), trms.BOX_LOWER), np.maximum(th0.max(0), trms.BOX_UPPER)
    bank = EstimatorBank(trms.TRMSModel(), A_OBS, 100.0, lo, hi, th0)
    bank.reset(np.zeros(6))
    moved_total = 0
    for _ in range(200):
        x = RNG.normal(size=6)
        u = RNG.uniform(-2.5, 2.5, size=2)
        ref_x, ref_t, ref_moved = _bank_reference(bank, x, u, 1e-2)
        before = bank.projection_count
        bank.step(x, u, 1e-2)
        np.testing.assert_allclose(bank.xhat, ref_x, rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(bank.theta, ref_t, rtol=1e-11, atol=1e-12)
        assert bank.projection_count - before == ref_moved
        moved_total += ref_moved
        assert np.all(bank.theta >= lo) and np.all(bank.theta <= hi)
    assert moved_total > 0  # the box was hit, so the clip was exercised


def test_bank_kernel_rejects_a_non_finite_result():
    bank = EstimatorBank(trms.TRMSModel(), A_OBS, 100.0, trms.BOX_LOWER, trms.BOX_UPPER,
                         trms.THESIS_MODELS)
    bank.reset(np.zeros(6))
    before = bank.theta.copy()
    with pytest.raises(FloatingPointError):
        bank.step(np.array([0, 0, 0, 0, np.inf, 0.0]), np.zeros(2), 1e-3)
    np.testing.assert_array_equal(bank.theta, before)  # nothing half-written


def _weights_reference(w, E, gamma, eps, dt):
    """The gradient law in plain numpy (RK4, or the exact solution when stiff)."""
    N = w.size
    scale = gamma / (eps + float(np.sum(E * E)))
    C = (E[:-1] - E[-1]) @ E.T
    L = np.vstack([-scale * C, scale * C.sum(axis=0)])
    if dt * np.abs(L).sum(axis=1).max() > 2.5:
        Eb = E[:-1] - E[-1]
        lam, V = np.linalg.eigh(Eb @ Eb.T)
        lam = np.maximum(lam, 0.0)
        p0, gt = V.T @ w[:-1], V.T @ (Eb @ E[-1])
        d = np.exp(-scale * lam * dt)
        p1 = np.where(lam * scale * dt < 1e-12, p0 - scale * dt * gt,
                      d * p0 + (d - 1.0) / np.where(lam * scale * dt < 1e-12, 1.0, lam) * gt)
        psi = V @ p1
        return project_simplex(np.append(psi, 1.0 - psi.sum())), True
    v = w + dt / 4 * (L @ w)
    v = w + dt / 3 * (L @ v)
    v = w + dt / 2 * (L @ v)
    v = w + dt * (L @ v)
    assert N == v.size
    return (project_simplex(v) if v.min() < 0 else v / v.sum()), False


@pytest.mark.parametrize("gamma", [1.0, 1000.0])
def test_weights_kernel_equals_the_numpy_law(gamma):
    sw = SecondLevelWeights(4, gamma)
    paths = set()
    for _ in range(300):
        E = RNG.normal(size=(4, 6)) * 10.0 ** RNG.uniform(-4, 1)
        ref, exact = _weights_reference(sw.w.copy(), E, gamma, sw.eps, 1e-3)
        sw.step(E, 1e-3)
        paths.add(exact)
        np.testing.assert_allclose(sw.w, ref, rtol=1e-9, atol=1e-12)
        assert np.all(sw.w >= 0.0) and abs(sw.w.sum() - 1.0) < 1e-12
    assert paths == ({False, True} if gamma > 1 else {False})
    assert sw.exact_steps > 0 or gamma == 1.0


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, st.integers(1, 12), elements=st.floats(-1e6, 1e6)))
def test_simplex_kernel_equals_the_sort_projection(v):
    # entries up to 1e6 carry an ulp of 1.2e-10 into the shift by the maximum: 1e-9 is a
    # few ulps of the largest input
    np.testing.assert_allclose(simplex_projection_1d(v), project_simplex(v), atol=1e-9)


@pytest.mark.parametrize("plant", ["trms", "heli"])
def test_ekf_update_equals_filterpy_and_predict_equals_the_formula(plant):
    if plant == "trms":
        model, th, idx = trms.TRMSModel(), trms.NOMINAL_THETA, [0, 2]
    else:
        model, th, idx = heli.HeliModel(), heli.NOMINAL_THETA, [0, 2, 4]
    a = ContinuousDiscreteEKF(model, idx)
    b = ContinuousDiscreteEKF(model, idx)
    for _ in range(50):
        u = RNG.uniform(-1, 1, size=2)
        x0, P0 = a.x, a.P
        a.predict(u, th, 1e-2)
        Fh = model.jacobian(x0, u, th) * 1e-2
        Fd = np.eye(6) + Fh + 0.5 * Fh @ Fh
        P = Fd @ P0 @ Fd.T + a.Qc * 1e-2
        np.testing.assert_allclose(a.P, 0.5 * (P + P.T), rtol=1e-12, atol=1e-14)
        b.kf.x, b.kf.P, b._h, b._Qd, b._Rd = a.kf.x.copy(), a.P, a._h, a._Qd, a._Rd
        y = RNG.normal(size=len(idx))
        a.update(y)
        b.update_filterpy(y)
        np.testing.assert_allclose(a.x, b.x, rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(a.P, b.P, rtol=1e-11, atol=1e-13)


@pytest.mark.parametrize("kind", ["trms", "heli"])
def test_model_rk4_is_rk4_of_the_model(kind):
    model, th = ((trms.TRMSModel(), trms.NOMINAL_THETA) if kind == "trms"
                 else (heli.HeliModel(), heli.NOMINAL_THETA))
    for _ in range(20):
        x, u, h = RNG.normal(size=6), RNG.normal(size=2), 1e-2
        k1 = model.f(x, u, th)
        k2 = model.f(x + h / 2 * k1, u, th)
        k3 = model.f(x + h / 2 * k2, u, th)
        k4 = model.f(x + h * k3, u, th)
        np.testing.assert_allclose(model.rk4(x, u, th, h), x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4),
                                   rtol=1e-13, atol=1e-15)


def test_simulators_step_is_rk4_of_their_right_hand_side():
    h = 1e-2
    for fidelity in ("thesis", "lab"):
        p = TRMSPlant(fidelity=fidelity, x0=[0.1, 0.2, 0.3, -0.1, 1.0, 0.5])
        x = p.x.copy()
        u = np.array([1.0, -0.5])
        p.step(u, h)
        applied = np.zeros(2) if fidelity == "lab" else u  # lab: one-sample delay
        par, ll = TRMSParams(), fidelity == "lab"
        k1 = trms_rhs(x, applied, par, ll)
        k2 = trms_rhs(x + h / 2 * k1, applied, par, ll)
        k3 = trms_rhs(x + h / 2 * k2, applied, par, ll)
        k4 = trms_rhs(x + h * k3, applied, par, ll)
        np.testing.assert_allclose(p.x, x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-13)
    hp = HeliPlant(x0=[0.1, 0.0, 0.2, 0.0, 0.3, 0.1])
    x = hp.x.copy()
    hp.step(np.array([3.0, 0.5]), h)
    vf, vb = 1.75, 1.25
    k1 = heli_rhs(x, vf, vb, hp.params)
    k2 = heli_rhs(x + h / 2 * k1, vf, vb, hp.params)
    k3 = heli_rhs(x + h / 2 * k2, vf, vb, hp.params)
    k4 = heli_rhs(x + h * k3, vf, vb, hp.params)
    np.testing.assert_allclose(hp.x, x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-13)


def test_ekf_generic_prediction_equals_the_fused_model_kernel():
    """A model with only f and its Jacobian predicts exactly as the compiled fused step."""
    m = trms.TRMSModel()

    class Plain:
        n = m.n
        f = staticmethod(m.f)
        jacobian = staticmethod(m.jacobian)

    a, b = ContinuousDiscreteEKF(m, [0, 2]), ContinuousDiscreteEKF(Plain(), [0, 2])
    for _ in range(20):
        u = RNG.uniform(-1, 1, size=2)
        a.predict(u, trms.NOMINAL_THETA, 1e-2)
        b.predict(u, trms.NOMINAL_THETA, 1e-2)
        y = RNG.normal(size=2) * 0.1
        a.update(y)
        b.update(y)
    np.testing.assert_allclose(b.x, a.x, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b.P, a.P, rtol=1e-12, atol=1e-14)


def _signatures() -> dict[str, int]:
    """Every numba dispatcher of the package's modules: how many signatures it holds."""
    import sys

    from numba.core.registry import CPUDispatcher

    seen: dict[str, int] = {}
    for name, mod in list(sys.modules.items()):
        if not name.startswith(("mmtla_control", "trms_sim", "heli_sim")) or mod is None:
            continue
        for attr, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher):
                seen[f"{name}.{attr}"] = len(obj.signatures)
    return seen


@pytest.mark.parametrize("scenario", ["trms_step", "heli_square"])
def test_compile_all_loads_every_kernel_the_ekf_node_steps_with(scenario):
    """After the start-up of a node (its parts built, ``compile.compile_all`` for its
    plant), the EKF's steps as the node takes them (correct, then predict with a
    command, over a few periods) compile nothing more: a kernel first compiled or loaded
    at a step stalls that real-time period (the fused prediction took 34 ms once, two
    missed periods and a watchdog trip at the start under load)."""
    from mmtla_control.compile import compile_all
    from mmtla_control.runner import build_parts
    from mmtla_control.scenario import load_scenario, resolve_scenario

    scn = load_scenario(resolve_scenario(scenario))
    parts = build_parts(scn, next(s for s in scn.schemes if s.name == "mmtla"))
    compile_all((scn.plant,))
    before = _signatures()
    assert before, "no numba dispatcher found"
    ekf, nominal = parts.observer, np.asarray(parts.nominal, dtype=float)
    y = np.zeros(len(parts.measured))
    for k in range(3):
        ekf.update(y + 0.01 * k)
        ekf.predict(np.array([1.0, 0.5]), nominal, 0.005)
    after = _signatures()
    grown = {k: (before.get(k, 0), n) for k, n in after.items() if n > before.get(k, 0)}
    assert not grown, grown
