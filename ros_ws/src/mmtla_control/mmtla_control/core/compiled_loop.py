"""The in-process MIMO closed loop as one compiled call (numba).

:func:`simulate_mimo_compiled` takes the arguments of
:func:`~mmtla_control.core.loop.simulate_mimo` and returns the same
:class:`~mmtla_control.core.loop.MIMOResult`, but runs every control period of
the horizon (encoders, EKF update, errors, second-level estimate eq. 3.61,
controller eq. 5.10 / 6.18, plant, bank eq. 5.20-5.22, weights eq. 3.57, EKF
prediction A.4.2) inside one compiled function instead of one Python call per
component and period, without allocating in a period. The arithmetic is the
Python loop's, operation for operation: the same compiled kernels (:mod:`.kernels`,
the plant models' regressor, RK4, Jacobian and control terms, the simulators'
integrators) in the same order, the helicopter's written into work arrays
(``plants.heli._*_into``, ``heli_sim.model._rk4_into``: the same expressions
element by element) and the TRMS's copied out, the bank step over the non-zeros
of its matrices and the EKF update, EKF prediction and weight step (both its
branches) in place, their small matrix products as the FMA chains OpenBLAS's
small-matrix ``dgemm`` computes, over the non-zeros of the sparse factors
(:mod:`.compiled_kernels`, bit for bit the Python kernels; BLAS is called instead
on a machine where a start-up check finds the sums differ), and the
few lines the Python classes do in numpy (the box projection of the combined
estimate, the virtual inputs, the controllers' guards, the lab effects) written
out with the same operations; the lab fidelity's measurement noise is drawn
before the run from the plant's generator with the calls ``measure()`` would
make, so the random stream is the same. The result is the Python loop's to the
last bit on every shipped MIMO scenario (both fidelities, every scheme, full
horizons); ``tests/test_compiled_loop.py`` holds it to 1e-9. Bit-exactness is
the point: versions of the EKF and weight products in plain loops (equal to
rounding at each step) let the closed loop carry the last bits into other
saturation periods, volts apart within the horizon on trms_sine and trms_square.

The simulator is not imported here (the core never imports a simulator): the
module that defines the plant's class provides ``compiled_plant(plant, steps)``
returning a :class:`CompiledPlant` (its step and measurement kernels, of the
signatures :data:`PLANT_STEP` and :data:`PLANT_MEASURE`, and its data), and the
loop calls those kernels through numba first-class function types, so the loop
is compiled once and cached for every plant.

What is not covered raises :class:`CompiledLoopUnsupported` (a
``NotImplementedError``) naming the reason, before anything runs: callers fall
back to :func:`~mmtla_control.core.loop.simulate_mimo`
(:func:`simulate_mimo_fast` does exactly that). Covered: a plant whose module
has ``compiled_plant`` (the TRMS and helicopter simulators, either fidelity,
with or without stuck-encoder faults), an :class:`~.bank.EstimatorBank` of the
TRMS or helicopter model with gradient second-level weights or a single model
(no switching selector), the static decoupling controller of the TRMS or the
dynamic-extension controller of the helicopter, with or without the EKF.
The per-component timing of the Python loop is not measured inside the compiled
call: ``timing`` holds the single entry ``compiled``.
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numba import njit, types
from numpy.typing import ArrayLike, NDArray

from ..plants import heli as _heli
from ..plants import trms as _trms
from .bank import EstimatorBank
from .compiled_kernels import (
    compressed_rows,
    ekf_predict_covariance_into,
    ekf_update_selected_into,
    gemm_matches_blas,
    sparse_bank_step_into,
    weights_gradient_step_into,
)
from .kernels import affine_bank_step, finite_sum
from .linearizing import DynamicExtensionController, MIMOLinearizingController
from .loop import MIMOResult, Scheme, _mimo_counters, _start_mimo, simulate_mimo
from .weights import SecondLevelWeights

__all__ = [
    "PLANT_MEASURE",
    "PLANT_STEP",
    "CompiledLoopUnsupported",
    "CompiledPlant",
    "RigSegments",
    "rig_segments",
    "simulate_mimo_compiled",
    "simulate_mimo_fast",
]

FloatArray = NDArray[np.float64]

_f1 = types.float64[::1]
_f2 = types.float64[:, ::1]
_f3 = types.float64[:, :, ::1]
_i1 = types.int64[::1]

#: ``step(state, u, constants, options, dt, work) -> ok``: hold ``u`` for ``dt``
#: (the simulator's own ``step``: delays, saturation, stops), updating ``state``
#: in place; ``False`` when the new state is not finite (``state`` then
#: unchanged); ``work`` is (8, state size) scratch the step may use.
PLANT_STEP = types.boolean(_f1, _f1, _f1, _f1, types.float64, _f2)
#: ``measure(state, noise, options, y)``: the encoder readings into ``y``, with
#: ``noise`` the pre-drawn standard normals of this sample (lab fidelity).
PLANT_MEASURE = types.void(_f1, _f1, _f1, _f1)
# The controller-side model's kernels, writing into their last arguments (no
# allocation per period): regressor(x, u, f0, W), rk4(x, u, theta, h, out, work
# (5, n)), jacobian(x, u, theta, J), terms(x, z, theta, B, A, yh).
_REGRESSOR = types.void(_f1, _f1, _f1, _f2)
_RK4 = types.void(_f1, _f1, _f1, types.float64, _f1, _f2)
_JACOBIAN = types.void(_f1, _f1, _f1, _f2)
_TERMS = types.void(_f1, _f1, _f1, _f1, _f2, _f2)


class CompiledLoopUnsupported(NotImplementedError):
    """A configuration the compiled loop does not cover (use ``simulate_mimo``)."""


class CompiledPlant(NamedTuple):
    """What the compiled loop needs of a simulated rig (built by its module).

    ``state`` starts at the rig's state after ``reset()`` and is advanced in
    place; its first ``n`` entries are the plant state the loop records and (with
    no observer) feeds back. ``constants[i]`` are the packed physical constants
    and ``thetas[i]`` the true parameter vector in force after the ``i``-th change
    (``change_times[i - 1]``); ``noise`` holds one row of standard normals per
    control period. ``finish(state, segment, t)`` writes the final state back
    into the rig object; ``error(t, dt)`` is the exception the rig raises when its
    state becomes non-finite in the step from ``t``.
    """

    step: Any
    measure: Any
    state: FloatArray
    n: int
    m: int
    options: FloatArray
    constants: FloatArray
    thetas: FloatArray
    change_times: FloatArray
    noise: FloatArray
    finish: Callable[[FloatArray, int, float], None]
    error: Callable[[float, float], Exception]


class RigSegments(NamedTuple):
    """What every rig's ``compiled_plant`` derives alike from the rig (:func:`rig_segments`)."""

    segments: list[Any]
    constants: FloatArray
    thetas: FloatArray
    change_times: FloatArray
    noise: FloatArray


def rig_segments(plant: Any, steps: int, m: int, packed: Callable[[Any], FloatArray]
                 ) -> RigSegments:
    """The parameter sets of a rig in force after each of its changes, and its noise.

    ``plant.current`` scaled by each factor of ``plant.changes`` in turn (packed by
    ``packed`` and with their true theta), and, at lab fidelity with noise, the
    standard normals of ``steps`` measurements of ``m`` encoders drawn now from
    ``plant.rng`` (as ``steps`` calls of its ``measure`` would draw them; zeros
    otherwise).
    """
    segs = [plant.current]
    for _, factors in plant.changes:
        segs.append(segs[-1].scaled(factors))
    if plant.lab and plant.noise_std > 0:
        noise = plant.rng.standard_normal((steps, m))
    else:
        noise = np.zeros((steps, m))
    return RigSegments(segs, np.array([packed(p) for p in segs]),
                       np.array([p.theta for p in segs]),
                       np.array([t for t, _ in plant.changes], dtype=float), noise)


@njit(cache=True)
def _pymax(a, b):  # pragma: no cover - compiled
    """Python's ``max(a, b)`` (``a`` unless ``b > a``)."""
    return b if b > a else a


@njit(cache=True)
def _sigma_min_2x2(A):  # pragma: no cover - compiled
    """``linearizing._sigma_min`` for a 2 x 2 matrix (0 when not finite)."""
    if not finite_sum(A):
        return 0.0
    a, b, c, d = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    T = a * a + b * b + c * c + d * d
    D = abs(a * d - b * c)
    disc = _pymax(T * T - 4.0 * D * D, 0.0)
    return np.sqrt(_pymax(0.5 * (T - np.sqrt(disc)), 0.0))


_LOOP_SIG = types.UniTuple(types.int64, 2)(
    types.FunctionType(PLANT_STEP), types.FunctionType(PLANT_MEASURE),
    types.FunctionType(_REGRESSOR), types.FunctionType(_RK4), types.FunctionType(_JACOBIAN),
    types.FunctionType(_TERMS),
    _f1, _f2, _f1, _f1, _f2, _f2, _i1,  # plant: state, constants, change times, options,
    #    noise, faults (t0, duration, held reading, stuck flag), their encoder indices
    _f3,  # reference (K, m, order + 1)
    _f1, _f2, _f2, _f2, _f2, _i1,  # EKF: x, P, Qd, R (first update), Rd, measured states
    _f2, _f2, _f2, _f2, _f2, _f1, _f1,  # bank: xhat, theta, A, P, Gamma, lower, upper
    _f1, _f1, _f2, _f1, _f1,  # weights w, nominal theta, gains, extension z, last u
    _i1, _f1, _i1,  # integer options, float options, recorded outputs
    _f2, _f2, _f2, _f2, _f2, _f2, _f3, _f1, _f2, _f2,  # records, true theta per segment
    _i1, _f1,  # counters out, floats out
)


@njit(_LOOP_SIG, cache=True)
def _mimo_loop(plant_step, plant_measure, regressor, ekf_rk4, ekf_jacobian, terms,
               s, consts, change_t, popt, noise, faults, fault_idx,
               ref,
               ex0, eP0, Qd, Rc, Rd, midx,
               xhat0, theta0, Aobs, Plyap, Gamma, lower, upper,
               w0, th_nom, gains, z0, last_u0,
               iopt, fopt, out_idx,
               rec_x, rec_xh, rec_y, rec_u, rec_tc, rec_tt, rec_tb, rec_sig, rec_w, thetas,
               cnt, fout):  # pragma: no cover - compiled
    """Every period of ``simulate_mimo`` (see its docstring for the order).

    Returns ``(status, k)``: 0 when the horizon was run, else the period ``k`` in
    which 1 the plant, 2 the bank, 3 the identification errors or 4 the EKF
    prediction became non-finite. States are copied back into ``ex0``, ``eP0``,
    ``xhat0``, ``theta0``, ``w0``, ``z0``, ``last_u0``; counters into ``cnt`` =
    [projection, frozen, exact weight steps, saturated, near singular, non-finite
    u, low thrust, observer rejected, stuck samples, parameter segment, saturated
    now], and ``fout`` = [min sigma, plant time, sigma now]; ``faults`` keeps each
    fault's held reading and whether it is active.
    """
    K, every = iopt[0], iopt[1]
    has_obs, obs_est, has_w = iopt[2] != 0, iopt[3] != 0, iopt[4] != 0
    normalized, dynamic, fws = iopt[5] != 0, iopt[6] != 0, iopt[7] != 0
    adapt, project, fma_ok = iopt[8] != 0, iopt[9] != 0, iopt[10] != 0
    dt, gamma_w, eps, u_lim, sm = fopt[0], fopt[1], fopt[2], fopt[3], fopt[4]
    v_max, z1_min, cdt = fopt[5], fopt[6], fopt[7]
    min_sigma = fopt[8]
    N, n = xhat0.shape
    p = theta0.shape[1]
    m, g = gains.shape
    nf = fault_idx.size
    nch = change_t.size
    y = np.empty(noise.shape[1])
    pw = np.empty((8, s.size))  # plant step work
    mo = midx.size
    ewm, ewv = np.empty((4, n, max(mo, 1))), np.empty((2, n))  # EKF update work
    rw = np.empty((5, n))  # EKF RK4 work
    ez = np.empty(n + 1 + n * n, dtype=np.int64)  # EKF sparse products work
    J = np.empty((n, n))
    f0, Wr = np.empty(n), np.empty((n, p))
    xh, thc, tw = np.empty(n), np.empty(p), np.empty(p)
    B, Am, yh, rhs = np.empty(m), np.empty((m, m)), np.empty((m, g)), np.empty(m)
    X, T, W = xhat0.copy(), theta0.copy(), w0.copy()
    xe, P = ex0.copy(), eP0.copy()
    zz, lu = z0.copy(), last_u0.copy()
    sa, ca, va = compressed_rows(Aobs)  # the bank's constant matrices, compressed once
    sG, cG, vG = compressed_rows(Gamma)
    fw = np.empty(4 * p * n + n + 5 * N * (n + p))  # compiled_kernels.bank_work
    iw = np.empty(4 * n * p + n * n + n + p + 2, dtype=np.int64)
    E = np.empty((N, n))
    ew = np.empty((4, n, n))  # EKF work
    ww, Eb = np.empty((3 * N + 8, N)), np.empty((max(N - 1, 1), n))  # weights work
    v = np.empty(m)
    d = np.empty(g)
    u = np.empty(m)
    h_set = False
    t = 0.0
    seg = 0
    n_proj = n_frozen = n_exact = n_sat = n_sing = n_nonfin = n_low = n_rej = n_stuck = 0
    sat = False
    smin = np.nan
    status = 0
    kk = 0
    r = 0
    for k in range(K):
        kk = k
        # encoders (EncoderFaults.measure: the reading of a stuck encoder holds)
        plant_measure(s, noise[k], popt, y)
        for i in range(nf):
            t0 = faults[i, 0]
            if t0 - 1e-12 <= t < t0 + faults[i, 1] - 1e-12:
                if faults[i, 3] == 0.0:
                    faults[i, 2] = y[fault_idx[i]]
                    faults[i, 3] = 1.0
                y[fault_idx[i]] = faults[i, 2]
                n_stuck += 1
            else:
                faults[i, 3] = 0.0
        if has_obs:
            if y.size != midx.size or not finite_sum(y):
                n_rej += 1
            else:
                ekf_update_selected_into(xe, P, midx, y, Rd if h_set else Rc, ew, ewm, ewv,
                                         ez, fma_ok)
            for i in range(n):
                xh[i] = xe[i]
        else:
            for i in range(n):
                xh[i] = s[i]
        for j in range(N):
            for i in range(n):
                E[j, i] = X[j, i] - xh[i]
        if has_w:  # np.minimum(np.maximum(W @ T, lower), upper)
            np.dot(W, T, tw)
            for i in range(p):
                vi = tw[i]
                if vi < lower[i]:
                    vi = lower[i]
                if vi > upper[i]:
                    vi = upper[i]
                thc[i] = vi
        else:
            for i in range(p):
                thc[i] = T[0, i]
        # controller
        terms(xh, zz, thc, B, Am, yh)
        for i in range(m):
            for j in range(g):
                d[j] = ref[k, i, j] - yh[i, j]
            v[i] = ref[k, i, g] + np.dot(gains[i], d)
        for i in range(m):
            rhs[i] = v[i] - B[i]
        smin = _sigma_min_2x2(Am)
        if smin < min_sigma:
            min_sigma = smin
        sat = False
        if not dynamic:  # MIMOLinearizingController, lower-triangular A (the TRMS)
            if smin < sm:
                n_sing += 1
            for i in range(2):
                a = Am[i, i]
                rr = rhs[i]
                if i == 1:
                    rr -= Am[1, 0] * u[0]
                ui = a * rr / (a * a + sm * sm) if abs(a) < sm else rr / a
                if not np.isfinite(ui):
                    n_nonfin += 1
                    ui = lu[i]
                if abs(ui) > u_lim:
                    ui = np.copysign(u_lim, ui)
                    sat = True
                u[i] = ui
        else:  # DynamicExtensionController (the helicopter)
            z1, z2 = zz[0], zz[1]
            low = abs(z1) < z1_min
            if low:
                n_low += 1
            if low or smin < sm:
                n_sing += 1
                lam = _pymax(sm, np.max(np.abs(Am)) * z1_min)
                sol = np.linalg.solve(np.dot(Am, Am.T) + lam * lam * np.eye(2), rhs)
                wv = np.dot(Am.T, sol)
                ubar1, u2 = wv[0], wv[1]
            else:
                a, b, c, dd = Am[0, 0], Am[0, 1], Am[1, 0], Am[1, 1]
                r0, r1 = rhs[0], rhs[1]
                det = a * dd - b * c
                ubar1 = (dd * r0 - b * r1) / det
                u2 = (a * r1 - c * r0) / det
            if not (np.isfinite(ubar1) and np.isfinite(u2)):
                n_nonfin += 1
                ubar1 = u2 = 0.0
            lim = 2.0 * v_max
            room = _pymax(lim - abs(z1), 0.0)
            if abs(u2) > room:
                u2 = np.copysign(room, u2)
                sat = True
            u[0], u[1] = z1, u2
            z1n = z1 + cdt * z2 + 0.5 * cdt * cdt * ubar1
            z2n = z2 + cdt * ubar1
            if abs(z1n) > lim:
                z1n = np.copysign(lim, z1n)
                z2n = 0.0
                sat = True
            zz[0], zz[1] = z1n, z2n
        if sat:
            n_sat += 1
        lu[:] = u
        if k % every == 0:
            rec_x[r] = s[:n]
            rec_xh[r] = xh
            for i in range(out_idx.size):
                rec_y[r, i] = y[out_idx[i]]
            rec_u[r] = u
            rec_tc[r] = thc
            rec_tt[r] = thetas[seg]
            rec_tb[r] = T
            rec_sig[r] = smin
            if has_w:
                rec_w[r] = W
            r += 1
        # plant (its parameter changes are applied at the start of its step)
        while seg < nch and t + 1e-12 >= change_t[seg]:
            seg += 1
        if not plant_step(s, u, consts[seg], popt, dt, pw):
            status = 1
            break
        t += dt
        # bank, parameters frozen while the controller saturates (anti-windup)
        freeze = fws and sat
        if freeze and adapt:
            n_frozen += 1
        regressor(xh, u, f0, Wr)
        if N > 8:  # many models: the dense kernel's one-step map
            X, T, moved, ok = affine_bank_step(X, T, xh, f0, Wr, Aobs, Plyap, Gamma,
                                               adapt and not freeze, dt, 1, lower, upper,
                                               project)
        else:
            moved, ok = sparse_bank_step_into(X, T, xh, f0, Wr, sa, ca, va, Plyap, sG, cG, vG,
                                              adapt and not freeze, dt, lower, upper, project,
                                              fw, iw)
        if not ok:
            status = 2
            break
        n_proj += moved
        if has_w and N > 1:
            if not finite_sum(E):
                status = 3
                break
            exact = weights_gradient_step_into(W, E, gamma_w, normalized, eps, dt, ww, Eb,
                                               fma_ok)
            n_exact += int(exact)
        if has_obs:
            th_o = thc if obs_est else th_nom
            ekf_jacobian(xe, u, th_o, J)
            ekf_rk4(xe, u, th_o, dt, xe, rw)
            ekf_predict_covariance_into(P, J, dt, Qd, ew, ez, fma_ok)
            if not np.isfinite(np.sum(xe) + np.sum(P)):
                status = 4
                break
            h_set = True
    ex0[:] = xe
    eP0[:] = P
    xhat0[:] = X
    theta0[:] = T
    w0[:] = W
    z0[:] = zz
    last_u0[:] = lu
    cnt[0], cnt[1], cnt[2], cnt[3], cnt[4] = n_proj, n_frozen, n_exact, n_sat, n_sing
    cnt[5], cnt[6], cnt[7], cnt[8], cnt[9] = n_nonfin, n_low, n_rej, n_stuck, seg
    cnt[10] = int(sat)
    fout[0], fout[1], fout[2] = min_sigma, t, smin
    return status, kk


@njit(_TERMS, cache=True)
def _trms_terms(x, z, t, B, A, yh):  # pragma: no cover - compiled
    """The TRMS's static decoupling terms (no extension state ``z``), copied out."""
    b, a, h = _trms._control_terms(x, t)
    B[:] = b
    A[:] = a
    yh[:] = h


@njit(_JACOBIAN, cache=True)
def _trms_jacobian(x, u, t, J):  # pragma: no cover - compiled
    """The TRMS's Jacobian (it does not depend on ``u``), copied out."""
    J[:] = _trms._jacobian(x, t)


@njit(_REGRESSOR, cache=True)
def _trms_regressor(x, u, f0, W):  # pragma: no cover - compiled
    """The TRMS's regressor, copied out."""
    a, b = _trms._regressor(x, u)
    f0[:] = a
    W[:] = b


@njit(_RK4, cache=True)
def _trms_rk4(x, u, t, h, out, w):  # pragma: no cover - compiled
    """The TRMS model's RK4 step, copied out."""
    out[:] = _trms._rk4(x, u, t, h)



def _model_kernels(model: Any, role: str) -> dict[str, Any]:
    """The compiled kernels of a controller-side plant model (TRMS or helicopter)."""
    if type(model) is _trms.TRMSModel:
        return {"regressor": _trms_regressor, "rk4": _trms_rk4, "jacobian": _trms_jacobian,
                "terms": _trms_terms}
    if type(model) is _heli.HeliModel:
        return {"regressor": _heli._regressor_into, "rk4": _heli._rk4_into,
                "jacobian": _heli._jacobian_into, "terms": _heli._extension_terms_into}
    raise CompiledLoopUnsupported(f"{role}: no compiled kernels for the model "
                                  f"{type(model).__name__} (TRMSModel and HeliModel have them)")


def _compiled_plant(plant: Any, steps: int) -> tuple[CompiledPlant, Any]:
    """The rig's :class:`CompiledPlant` and its stuck-encoder wrapper (or None)."""
    from ..simulators.faults import EncoderFaults

    wrapper = plant if type(plant) is EncoderFaults else None
    rig = plant._plant if wrapper is not None else plant
    build = getattr(sys.modules.get(type(rig).__module__), "compiled_plant", None)
    if build is None:
        raise CompiledLoopUnsupported(
            f"plant: {type(rig).__name__} has no compiled_plant() in its module "
            f"{type(rig).__module__} (the TRMS and helicopter simulators have one)")
    return build(rig, steps), wrapper


def _check_scheme(scheme: Scheme) -> None:
    if type(scheme) is not Scheme:
        raise CompiledLoopUnsupported(f"scheme: {type(scheme).__name__} is not a Scheme")
    if scheme.selector is not None:
        raise CompiledLoopUnsupported("scheme: a switching selector is not compiled")
    if type(scheme.bank) is not EstimatorBank:
        raise CompiledLoopUnsupported(f"scheme: the bank {type(scheme.bank).__name__} is not "
                                      "compiled (EstimatorBank is)")
    wts = scheme.weights
    if wts is not None and (type(wts) is not SecondLevelWeights or wts.method != "gradient"):
        raise CompiledLoopUnsupported("scheme: only the gradient weight law (3.57) is compiled, "
                                      f"not {getattr(wts, 'method', type(wts).__name__)!r}")


def _controller_kind(controller: Any) -> bool:
    """True for the dynamic extension (helicopter), False for static decoupling (TRMS)."""
    if type(controller) is MIMOLinearizingController and \
            type(controller.model) is _trms.TRMSModel:
        return False
    if type(controller) is DynamicExtensionController and \
            type(controller.model) is _heli.HeliModel:
        return True
    raise CompiledLoopUnsupported(
        f"controller: {type(controller).__name__} of {type(controller.model).__name__} is not "
        "compiled (the TRMS's static decoupling and the helicopter's dynamic extension are)")


@functools.cache
def _fma_matches() -> bool:
    """Whether the FMA-chain products equal BLAS's here (checked once per process)."""
    return gemm_matches_blas()


def _c64(a: ArrayLike) -> FloatArray:
    return np.ascontiguousarray(a, dtype=np.float64)


def simulate_mimo_compiled(
    plant: Any,
    scheme: Scheme,
    controller: Any,
    reference: Any,
    ref_order: int,
    horizon: float,
    control_period: float,
    observer: Any = None,
    observer_theta: str = "nominal",
    nominal_theta: ArrayLike | None = None,
    record_every: int = 1,
    freeze_when_saturated: bool = True,
    outputs: tuple[int, ...] | None = None,
) -> MIMOResult:
    """:func:`~mmtla_control.core.loop.simulate_mimo`, every period in one compiled call.

    Same arguments, same result (the same arithmetic: equal to the last bit on
    every shipped scenario, tested to 1e-9), same final state of the plant, scheme,
    controller and observer objects. ``timing`` has the one entry ``compiled``
    (the call's seconds); ``wall_time`` is the same figure.

    Raises
    ------
    CompiledLoopUnsupported
        Before running, for a plant, scheme, controller or observer it does not
        cover (see the module docstring); the message names which.
    FloatingPointError
        As the Python loop, when a state becomes non-finite.
    """
    from .ekf import ContinuousDiscreteEKF

    if observer_theta not in ("nominal", "estimate"):
        raise ValueError("observer_theta must be 'nominal' or 'estimate'")
    _check_scheme(scheme)
    dynamic = _controller_kind(controller)
    bank_k = _model_kernels(scheme.bank.model, "scheme.bank")
    terms = _model_kernels(controller.model, "controller")["terms"]
    if observer is not None:
        if type(observer) is not ContinuousDiscreteEKF:
            raise CompiledLoopUnsupported(f"observer: {type(observer).__name__} is not compiled "
                                          "(ContinuousDiscreteEKF is)")
        obs_k = _model_kernels(observer.model, "observer")
    else:
        obs_k = bank_k  # never called
    if len(set(c.size for c in controller.c)) != 1:
        raise CompiledLoopUnsupported("controller: gains of different lengths per output")
    K = int(round(horizon / control_period))
    dt = float(control_period)
    plant.reset()
    cp, wrapper = _compiled_plant(plant, K)
    x0 = cp.state[:cp.n].copy()
    times, ref = _start_mimo(x0, scheme, controller, observer, reference, ref_order, K,
                             control_period)
    bank = scheme.bank
    n, p, N = x0.size, bank.p, bank.N
    m = ref.shape[1]
    gains = _c64(np.array(controller.c))
    if m != 2 or gains.shape[0] != 2 or ref.shape[2] < gains.shape[1] + 1:
        raise CompiledLoopUnsupported(f"reference: {m} outputs of order {ref.shape[2] - 1} for "
                                      f"gains {gains.shape}")
    out_idx = np.arange(cp.m, dtype=np.int64) if outputs is None \
        else np.asarray(list(outputs), dtype=np.int64)
    nrec = (K + record_every - 1) // record_every
    rec = {k: np.empty((nrec,) + shp) for k, shp in (
        ("x", (n,)), ("xhat", (n,)), ("y", (out_idx.size,)), ("u", (m,)), ("tc", (p,)),
        ("tt", (p,)), ("tb", (N, p)), ("sig", ()), ("w", (N,)))}
    wts = scheme.weights
    if observer is not None:
        Qc, Rc = observer.Qc, observer.Rc
        cont = observer.noise_time == "continuous"
        Qd, Rd = (Qc * dt, Rc / dt) if cont else (Qc, Rc)
        ex, eP = _c64(observer.x), _c64(observer.P)
        midx = np.ascontiguousarray(observer._idx, dtype=np.int64)
    else:
        Qd = Rc = Rd = np.eye(1)
        ex, eP = np.zeros(n), np.eye(n)
        midx = np.zeros(0, dtype=np.int64)
    estimate = observer_theta == "estimate" or nominal_theta is None
    th_nom = np.zeros(p) if nominal_theta is None else _c64(nominal_theta).reshape(p)
    faults_src = wrapper.faults if wrapper is not None else []
    faults = np.zeros((len(faults_src), 4))
    for i, (t0, dur, _, _) in enumerate(faults_src):
        faults[i, 0], faults[i, 1] = t0, dur
    fault_idx = np.array([f[2] for f in faults_src], dtype=np.int64)
    info = controller.info
    u_lim = getattr(controller, "u_limit", None)
    iopt = np.array([K, record_every, observer is not None, estimate, wts is not None,
                     wts is not None and wts.normalized, dynamic, freeze_when_saturated,
                     bank.adapt, bank.project, _fma_matches()], dtype=np.int64)
    fopt = np.array([dt, wts.gamma if wts is not None else 0.0,
                     wts.eps if wts is not None else 1.0,
                     np.inf if u_lim is None else float(u_lim), controller.sigma_min,
                     getattr(controller, "v_max", 0.0), getattr(controller, "z1_min", 0.0),
                     getattr(controller, "dt", dt), info.min_sigma])
    xhat, theta = _c64(bank.xhat).copy(), _c64(bank.theta).copy()
    w = _c64(wts.w).copy() if wts is not None else np.ones(N) / N
    z = _c64(controller.z).copy() if dynamic else np.zeros(2)
    last_u = _c64(controller.last_u).copy()
    cnt = np.zeros(11, dtype=np.int64)
    fout = np.zeros(3)
    state = _c64(cp.state)
    start = time.perf_counter()
    status, _ = _mimo_loop(
        cp.step, cp.measure, bank_k["regressor"], obs_k["rk4"], obs_k["jacobian"], terms,
        state, _c64(cp.constants), _c64(cp.change_times), _c64(cp.options), _c64(cp.noise),
        faults, fault_idx, _c64(ref),
        ex, eP, _c64(Qd), _c64(Rc), _c64(Rd), midx,
        xhat, theta, _c64(bank.A), _c64(bank.P), _c64(bank.Gamma), _c64(bank.lower),
        _c64(bank.upper), w, th_nom, gains, z, last_u,
        iopt, fopt, out_idx,
        rec["x"], rec["xhat"], rec["y"], rec["u"], rec["tc"], rec["tt"], rec["tb"],
        rec["sig"], rec["w"], _c64(cp.thetas), cnt, fout)
    wall = time.perf_counter() - start
    t_end = float(fout[1])
    if status == 1:
        raise cp.error(t_end, dt)
    if status:
        raise FloatingPointError({2: "estimator bank state became non-finite",
                                  3: "non-finite identification errors",
                                  4: "EKF prediction became non-finite"}[int(status)])
    # the objects end where the Python loop leaves them
    cp.finish(state, int(cnt[9]), t_end)
    if wrapper is not None:
        wrapper._held = {i: float(faults[i, 2]) for i in range(len(faults_src)) if faults[i, 3]}
        wrapper.stuck_samples += int(cnt[8])
    bank.xhat, bank.theta = xhat, theta
    bank.projection_count += int(cnt[0])
    scheme.frozen_steps += int(cnt[1])
    if wts is not None:
        wts.w = w
        wts.exact_steps += int(cnt[2])
    info.saturated += int(cnt[3])
    info.near_singular += int(cnt[4])
    info.non_finite += int(cnt[5])
    info.min_sigma = float(fout[0])
    if K:
        controller.last_u = last_u
        controller.saturated_now = bool(cnt[10])
        controller.sigma_now = float(fout[2])
    if dynamic:
        controller.z = z
        controller.low_thrust += int(cnt[6])
    if observer is not None:
        observer.kf.x = ex.reshape(-1, 1)
        observer.kf.P = eP
        observer.rejected += int(cnt[7])
        if K:
            observer._h, observer._Qd, observer._Rd = dt, Qd, Rd
    return MIMOResult(scheme.name, times[::record_every], rec["x"], rec["xhat"], rec["y"],
                      ref[::record_every], rec["u"], rec["tc"], rec["tt"], rec["tb"],
                      rec["w"] if wts is not None else None, rec["sig"],
                      _mimo_counters(scheme, controller, observer), {"compiled": wall}, wall)


def simulate_mimo_fast(*args: Any, **kwargs: Any) -> MIMOResult:
    """:func:`simulate_mimo_compiled` where it applies, else :func:`simulate_mimo`.

    The arguments of :func:`~mmtla_control.core.loop.simulate_mimo`; the choice is
    made before anything runs, so the result is one loop's or the other's.
    """
    try:
        return simulate_mimo_compiled(*args, **kwargs)
    except CompiledLoopUnsupported:
        return simulate_mimo(*args, **kwargs)
