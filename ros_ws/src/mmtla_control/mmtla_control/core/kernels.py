"""Compiled per-step kernels of the hot loop (numba, cached on disk).

Each function here is the arithmetic of one control-period step of a core
class, written once over plain arrays so that numba compiles it to machine
code: the estimator bank's affine RK4 transition and box projection
(eq. 3.40-3.42, :meth:`EstimatorBank.step`), the second-level weight law with
its simplex projection (eq. 3.57, :meth:`SecondLevelWeights.step`), and the
EKF's covariance prediction and Joseph-form measurement update (A.4.2,
:class:`ContinuousDiscreteEKF`). The classes keep validation, options and
counters in Python and call these for the numbers; the tests check each
kernel against the plain numpy (and filterpy) formulation it replaces.

Compilation happens on first use and is cached next to this file (or in
numba's user cache when that is not writable); ``python -m
mmtla_control.compile`` compiles everything ahead of a run (``make`` does).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "affine_bank_step",
    "box_project_rows",
    "ekf_predict_covariance",
    "ekf_update_selected",
    "finite_sum",
    "held_law_modes_into",
    "simplex_projection_1d",
    "weights_gradient_step",
]


@njit(cache=True)
def simplex_projection_1d(v):  # pragma: no cover - compiled
    """Euclidean projection of a finite 1-D ``v`` onto the probability simplex.

    The sort-based algorithm of :func:`~mmtla_control.core.projection.project_simplex`,
    after shifting the largest entry to zero.
    """
    n = v.size
    vm = np.maximum(v - v.max(), -2.0)  # entries below -1 project to 0 (tau >= -1)
    u = np.sort(vm)[::-1]
    css = 0.0
    tau = 0.0
    for i in range(n):
        css += u[i]
        t = (css - 1.0) / (i + 1.0)
        if u[i] - t > 0.0:
            tau = t
    out = np.empty(n)
    for i in range(n):
        out[i] = max(vm[i] - tau, 0.0)
    return out


@njit(cache=True)
def finite_sum(a):  # pragma: no cover - compiled
    """Whether the sum of the entries of ``a`` (in index order) is finite.

    False when ``a`` holds a NaN or an infinity, or when the sum overflows.
    """
    s = 0.0
    for v in a.ravel():
        s += v
    return np.isfinite(s)


@njit(cache=True)
def held_law_modes_into(lam, p0, gt, scale, dt, p1):  # pragma: no cover - compiled
    """The modes of the held weight law (3.57) after ``dt``, into ``p1``.

    ``psi' = -s (G psi + g)`` in the eigenbasis of ``G`` (eigenvalues ``lam``,
    clipped at 0): ``p1 = e^(-s lam dt) p0 + (e^(-s lam dt) - 1) / lam gt``, and
    ``p0 - s dt gt`` where ``s lam dt < 1e-12`` (the limit ``lam -> 0``).
    """
    for i in range(p1.size):
        li = max(lam[i], 0.0)
        if li * scale * dt < 1e-12:
            p1[i] = p0[i] - scale * dt * gt[i]
        else:
            d = np.exp(-scale * li * dt)
            p1[i] = d * p0[i] + (d - 1.0) / li * gt[i]


@njit(cache=True)
def weights_gradient_step(w, E, gamma, normalized, eps, dt, substeps):  # pragma: no cover
    """One period of the gradient weight law (3.57) with ``E`` held, then the simplex.

    ``w' = L w`` with ``L[:-1] = -s Ebar^T E``, ``L[-1] = s 1^T Ebar^T E`` and
    ``s = gamma / (eps + ||E||^2)`` (normalized) or ``gamma``. RK4 in ``substeps``
    steps while ``h max_i sum_j |L_ij| <= 2.5``; beyond that the held linear law
    ``psi' = -s (G psi + g)``, ``G = Ebar Ebar^T``, ``psi = w[:-1]``, is solved
    exactly through the eigen-decomposition of ``G``. Returns ``(w, exact)``.
    """
    N = w.size
    scale = gamma
    if normalized:
        scale = scale / (eps + np.sum(E * E))
    Eb = E[:-1] - E[-1]
    C = Eb @ E.T
    L = np.empty((N, N))
    L[:-1] = -scale * C
    for j in range(N):
        L[N - 1, j] = scale * np.sum(C[:, j])
    h = dt / substeps
    norm = 0.0
    for i in range(N):
        norm = max(norm, np.sum(np.abs(L[i])))
    if h * norm > 2.5:
        G = Eb @ Eb.T
        g = Eb @ E[-1]
        lam, V = np.linalg.eigh(G)
        p0 = V.T @ w[:-1]
        gt = V.T @ g
        p1 = np.empty(N - 1)
        held_law_modes_into(lam, p0, gt, scale, dt, p1)
        psi = V @ p1
        wn = np.empty(N)
        wn[:-1] = psi
        wn[-1] = 1.0 - np.sum(psi)
        return simplex_projection_1d(wn), True
    wk = w.copy()
    for _ in range(substeps):
        v = wk + (h / 4.0) * (L @ wk)
        v = wk + (h / 3.0) * (L @ v)
        v = wk + (h / 2.0) * (L @ v)
        wk = wk + h * (L @ v)
    # The law preserves sum(w); only negative entries need the projection.
    if wk.min() < 0.0:
        return simplex_projection_1d(wk), False
    return wk / np.sum(wk), False


@njit(cache=True)
def _bank_rhs(X, T, x, f0, W, A, GWP, dX, dT):  # pragma: no cover - compiled
    """``dX = (X - x) A^T + f0 + T W^T``, ``dT = -(X - x) GWP^T`` for all models."""
    N, n = X.shape
    p = T.shape[1]
    e = np.empty(n)
    for j in range(N):
        for i in range(n):
            e[i] = X[j, i] - x[i]
        for i in range(n):
            acc = f0[i]
            for k in range(n):
                acc += A[i, k] * e[k]
            for k in range(p):
                acc += W[i, k] * T[j, k]
            dX[j, i] = acc
        for i in range(p):
            acc = 0.0
            for k in range(n):
                acc -= GWP[i, k] * e[k]
            dT[j, i] = acc


@njit(cache=True)
def affine_bank_step(xhat, theta, x, f0, W, A, P, Gamma, adapt, h, substeps,
                     lower, upper, project):  # pragma: no cover - compiled
    """Advance a linearly parameterized bank with ``x``, ``u`` held (see EstimatorBank).

    Classical RK4 of ``xhat_j' = A (xhat_j - x) + f0 + W theta_j``,
    ``theta_j' = -Gamma W^T P (xhat_j - x)`` (eq. 3.40, 3.42) for every model, in
    ``substeps`` steps of ``h``: the affine system whose one-step map is
    :meth:`EstimatorBank.transition`. Then every theta_j is clipped to the box (if
    ``project``). Returns ``(xhat, theta, n_projected, finite)``; nothing is clipped
    when the result is not finite.
    """
    N, n = xhat.shape
    p = W.shape[1]
    if adapt:
        GWP = Gamma @ (W.T @ P)
    else:
        GWP = np.zeros((p, n))
    if N > 8:  # many models: one shared one-step map beats N right-hand sides
        X, T = _bank_transition(xhat, theta, x, f0, W, A, GWP, h, substeps)
    else:
        X, T = _bank_rk4(xhat, theta, x, f0, W, A, GWP, h, substeps)
    if not (finite_sum(X) and finite_sum(T)):
        return X, T, 0, False
    moved = box_project_rows(T, lower, upper) if project else 0
    return X, T, moved, True


@njit(cache=True)
def box_project_rows(T, lower, upper):  # pragma: no cover - compiled
    """Clip every row of ``T`` into ``[lower, upper]`` in place (the box projection).

    Returns the number of rows that were moved.
    """
    moved = 0
    for j in range(T.shape[0]):
        hit = False
        for i in range(T.shape[1]):
            v = T[j, i]
            if v < lower[i]:
                T[j, i] = lower[i]
                hit = True
            elif v > upper[i]:
                T[j, i] = upper[i]
                hit = True
        if hit:
            moved += 1
    return moved


@njit(cache=True)
def _bank_transition(xhat, theta, x, f0, W, A, GWP, h, substeps):  # pragma: no cover
    """RK4 through the one-step map ``z -> (I + h M S) z + h S b`` of the affine bank.

    ``M = [[A, W], [-GWP, 0]]``, ``b = [f0 - A x; GWP x]``,
    ``S = I + hM/2 + (hM)^2/6 + (hM)^3/24``: exactly one classical RK4 step.
    """
    N, n = xhat.shape
    q = n + W.shape[1]
    M = np.zeros((q, q))
    M[:n, :n] = A
    M[:n, n:] = W
    M[n:, :n] = -GWP
    b = np.empty(q)
    b[:n] = f0 - A @ x
    b[n:] = GWP @ x
    hM = h * M
    eye = np.eye(q)
    S = eye + hM @ (eye + hM @ (eye + hM / 4.0) / 3.0) / 2.0
    PhiT = (eye + hM @ S).T.copy()
    psi = h * (S @ b)
    Z = np.empty((N, q))
    Z[:, :n] = xhat
    Z[:, n:] = theta
    for _ in range(substeps):
        Z = Z @ PhiT + psi
    return Z[:, :n].copy(), Z[:, n:].copy()


@njit(cache=True)
def _bank_rk4(xhat, theta, x, f0, W, A, GWP, h, substeps):  # pragma: no cover - compiled
    """RK4 stage by stage for each model (cheaper than the one-step map for few models)."""
    N, n = xhat.shape
    p = W.shape[1]
    X = xhat.copy()
    T = theta.copy()
    k1x, k2x, k3x, k4x = np.empty((N, n)), np.empty((N, n)), np.empty((N, n)), np.empty((N, n))
    k1t, k2t, k3t, k4t = np.empty((N, p)), np.empty((N, p)), np.empty((N, p)), np.empty((N, p))
    for _ in range(substeps):
        _bank_rhs(X, T, x, f0, W, A, GWP, k1x, k1t)
        _bank_rhs(X + 0.5 * h * k1x, T + 0.5 * h * k1t, x, f0, W, A, GWP, k2x, k2t)
        _bank_rhs(X + 0.5 * h * k2x, T + 0.5 * h * k2t, x, f0, W, A, GWP, k3x, k3t)
        _bank_rhs(X + h * k3x, T + h * k3t, x, f0, W, A, GWP, k4x, k4t)
        X = X + (h / 6.0) * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
        T = T + (h / 6.0) * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
    return X, T


@njit(cache=True)
def ekf_predict_covariance(P, J, dt, Qd):  # pragma: no cover - compiled
    """``F_d P F_d^T + Q_d`` with ``F_d = I + J h + (J h)^2 / 2`` (A.4.2), symmetrized."""
    n = P.shape[0]
    Fh = J * dt
    Fd = np.eye(n) + Fh + 0.5 * (Fh @ Fh)
    Pn = Fd @ P @ Fd.T + Qd
    return 0.5 * (Pn + Pn.T)


@njit(cache=True)
def ekf_update_selected(x, P, idx, z, R):  # pragma: no cover - compiled
    """Measurement update for ``y = H x`` with ``H`` selecting the states ``idx``.

    The formulas of filterpy's ``ExtendedKalmanFilter.update``:
    ``K = P H^T (H P H^T + R)^-1``, ``x + K (z - H x)`` and the Joseph form
    ``(I - K H) P (I - K H)^T + K R K^T``, with ``P H^T`` and ``H P H^T`` read off
    as columns and entries of ``P``. Returns ``(x, P)``.
    """
    n = x.size
    m = idx.size
    PHT = np.empty((n, m))
    for k in range(m):
        PHT[:, k] = P[:, idx[k]]
    S = np.empty((m, m))
    for i in range(m):
        for k in range(m):
            S[i, k] = PHT[idx[i], k] + R[i, k]
    K = PHT @ np.linalg.inv(S)
    y = np.empty(m)
    for i in range(m):
        y[i] = z[i] - x[idx[i]]
    xn = x + K @ y
    IKH = np.eye(n)
    for k in range(m):
        IKH[:, idx[k]] -= K[:, k]
    Pn = IKH @ P @ IKH.T + K @ R @ K.T
    return xn, Pn


def compile_all() -> None:
    """Compile (or load from the cache) every kernel with the types the core uses."""
    f = np.float64
    w = np.full(4, 0.25)
    E = np.arange(24, dtype=f).reshape(4, 6) * 1e-3
    weights_gradient_step(w, E, 1000.0, True, 1e-6, 1e-3, 1)
    n, p = 6, 16
    A = -np.eye(n)
    affine_bank_step(np.zeros((4, n)), np.zeros((4, p)), np.zeros(n), np.zeros(n),
                     np.zeros((n, p)), A, np.eye(n), np.eye(p), True, 1e-3, 1,
                     -np.ones(p), np.ones(p), True)
    P = np.eye(n)
    ekf_predict_covariance(P, A, 1e-3, P)
    ekf_update_selected(np.zeros(n), P, np.array([0, 2], dtype=np.int64), np.zeros(2),
                        np.eye(2))
    simplex_projection_1d(w)

