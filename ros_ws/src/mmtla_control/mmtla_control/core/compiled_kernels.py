"""Step kernels of the compiled loop that exploit the structure of the bank's matrices.

:func:`sparse_bank_step_into` is one step of
:func:`~mmtla_control.core.kernels.affine_bank_step` (eq. 3.40-3.42 / 5.20-5.22:
RK4 of every model with ``x``, ``u`` held, then the box projection) for few
models, in place, without allocating, and with the sums over the zero entries of ``A``,
``W(x, u)`` and ``Gamma W^T P`` left out: the regressors of the TRMS and the
helicopter have 16 and 10 non-zeros of 96 and 60, and the thesis's ``A`` and
``Gamma`` are diagonal. The remaining terms are added in the order of the dense
kernel and every skipped product is an exact zero, so the result is the dense
kernel's to the last bit (tested) at a fraction of its cost.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.extending import intrinsic

from .kernels import box_project_rows, held_law_modes_into

__all__ = [
    "bank_work",
    "compressed_rows",
    "compressed_rows_into",
    "ekf_predict_covariance_into",
    "ekf_update_selected_into",
    "fma",
    "gemm_fma_into",
    "gemm_fma_sparse_into",
    "nonzero_rows_into",
    "simplex_projection_into",
    "sparse_bank_step_into",
    "weights_gradient_step_into",
]


@njit(cache=True)
def compressed_rows(M):  # pragma: no cover - compiled
    """Compressed rows of ``M``: ``(start (rows + 1,), column, value)`` of its non-zeros."""
    r, c = M.shape
    start = np.empty(r + 1, dtype=np.int64)
    col = np.empty(r * c, dtype=np.int64)
    val = np.empty(r * c)
    compressed_rows_into(M, start, col, val, np.empty(r * c, dtype=np.int64))
    return start, col, val


@njit(cache=True)
def compressed_rows_into(M, start, col, val, row):  # pragma: no cover - compiled
    """:func:`compressed_rows` of ``M`` into ``start``, ``col``, ``val``, and each
    non-zero's row into ``row`` (rows in order, each row's columns in order)."""
    r, c = M.shape
    q = 0
    for i in range(r):
        start[i] = q
        for k in range(c):
            v = M[i, k]
            if v != 0.0:
                col[q] = k
                val[q] = v
                row[q] = i
                q += 1
    start[r] = q


def bank_work(N: int, n: int, p: int) -> tuple[np.ndarray, np.ndarray]:
    """Work arrays ``(floats, ints)`` of :func:`sparse_bank_step_into` for N models."""
    return (np.empty(2 * p * n + 2 * n * p + n + 5 * N * (n + p)),
            np.empty(4 * n * p + n * n + n + p + 2, dtype=np.int64))


@njit(cache=True)
def sparse_bank_step_into(X, T, x, f0, W, sa, ca, va, P, sG, cG, vG, adapt, h, lower, upper,
                          project, fw, iw):  # pragma: no cover - compiled
    """One period of ``affine_bank_step`` (``substeps = 1``), in place, non-zeros only.

    ``X`` (N, n) and ``T`` (N, p) are advanced in place; ``(sa, ca, va)`` and
    ``(sG, cG, vG)`` are the compressed rows of ``A`` and ``Gamma``
    (:func:`compressed_rows`); ``fw``, ``iw`` are :func:`bank_work`'s arrays.
    Returns ``(n_projected, finite)``, bit for bit the dense kernel's result when
    every column of ``W`` has at most one non-zero and ``Gamma`` is diagonal (the
    TRMS and helicopter regressors, the scenarios' gains); to rounding otherwise.
    """
    N, n = X.shape
    p = T.shape[1]
    np_ = n * p
    o = 0
    GWP = fw[o:o + np_].reshape(p, n)
    o += np_
    WtP = fw[o:o + np_].reshape(p, n)
    o += np_
    vw = fw[o:o + np_]
    o += np_
    vg = fw[o:o + np_]
    o += np_
    e = fw[o:o + n]
    o += n
    kx = fw[o:o + 5 * N * n].reshape(5, N, n)  # k1..k4 and the stage input
    o += 5 * N * n
    kt = fw[o:o + 5 * N * p].reshape(5, N, p)
    sw = iw[0:n + 1]
    cw = iw[n + 1:n + 1 + np_]
    sg = iw[n + 1 + np_:n + p + 2 + np_]
    cg = iw[n + p + 2 + np_:n + p + 2 + 2 * np_]
    o = n + p + 2 + 2 * np_
    rw = iw[o:o + np_]  # the row of each non-zero, for the flat sums below
    rg = iw[o + np_:o + 2 * np_]
    ra = iw[o + 2 * np_:o + 2 * np_ + n * n]
    for i in range(n):
        for qq in range(sa[i], sa[i + 1]):
            ra[qq] = i
    # compressed rows of W, and of GWP = Gamma @ (W^T @ P) (each sum in index order)
    compressed_rows_into(W, sw, cw, vw, rw)
    GWP[:] = 0.0
    if adapt:
        WtP[:] = 0.0
        for i in range(n):
            for qq in range(sw[i], sw[i + 1]):
                w, k = vw[qq], cw[qq]
                for jj in range(n):
                    WtP[k, jj] += w * P[i, jj]
        for i in range(p):
            for qq in range(sG[i], sG[i + 1]):
                gk, k = vG[qq], cG[qq]
                for jj in range(n):
                    GWP[i, jj] += gk * WtP[k, jj]
    compressed_rows_into(GWP, sg, cg, vg, rg)
    na, nw, ng = sa[n], sw[n], sg[p]
    for st in range(4):  # classical RK4 stages, then the combination
        if st == 0:
            Xin, Tin = X, T
        else:
            c = h if st == 3 else 0.5 * h
            for j in range(N):
                for i in range(n):
                    kx[4, j, i] = X[j, i] + c * kx[st - 1, j, i]
                for i in range(p):
                    kt[4, j, i] = T[j, i] + c * kt[st - 1, j, i]
            Xin, Tin = kx[4], kt[4]
        for j in range(N):
            # each row: f0, then its A terms, then its W terms, in index order (the
            # dense kernel's sums), accumulated over all non-zeros in one pass each
            dx, dth, tj = kx[st, j], kt[st, j], Tin[j]
            for i in range(n):
                e[i] = Xin[j, i] - x[i]
                dx[i] = f0[i]
            for qq in range(na):
                dx[ra[qq]] += va[qq] * e[ca[qq]]
            for qq in range(nw):
                dx[rw[qq]] += vw[qq] * tj[cw[qq]]
            for i in range(p):
                dth[i] = 0.0
            for qq in range(ng):
                dth[rg[qq]] -= vg[qq] * e[cg[qq]]
    c6 = h / 6.0
    fin = 0.0
    for j in range(N):
        for i in range(n):
            X[j, i] = X[j, i] + c6 * (kx[0, j, i] + 2.0 * kx[1, j, i] + 2.0 * kx[2, j, i]
                                      + kx[3, j, i])
            fin += X[j, i]
        for i in range(p):
            T[j, i] = T[j, i] + c6 * (kt[0, j, i] + 2.0 * kt[1, j, i] + 2.0 * kt[2, j, i]
                                      + kt[3, j, i])
            fin += T[j, i]
    if not np.isfinite(fin):
        return 0, False
    moved = box_project_rows(T, lower, upper) if project else 0
    return moved, True


@intrinsic
def fma(typingctx, a, b, c):  # pragma: no cover - compiled
    """``a * b + c`` rounded once (LLVM's ``llvm.fma.f64``), for compiled code."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        f = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(f, [context.cast(builder, v, t, types.float64)
                                for v, t in zip(args, signature.args)])

    return sig, codegen


@njit(cache=True)
def gemm_fma_into(A, B, C, bt):  # pragma: no cover - compiled
    """``C = A @ B`` (``bt`` False) or ``A @ B.T`` (True), each entry one FMA chain.

    ``acc = 0; acc = fma(A[i, k], B[k, j], acc)`` for ``k`` in order: the
    arithmetic of OpenBLAS's small-matrix ``dgemm`` kernel that numba's ``@``
    calls for these shapes, so the result is the same to the last bit
    (:func:`gemm_matches_blas` checks it on the running machine) without the
    call into BLAS.
    """
    r, k = A.shape
    c = C.shape[1]
    for i in range(r):
        for j in range(c):
            acc = 0.0
            if bt:
                for q in range(k):
                    acc = fma(A[i, q], B[j, q], acc)
            else:
                for q in range(k):
                    acc = fma(A[i, q], B[q, j], acc)
            C[i, j] = acc


@njit(cache=True)
def nonzero_rows_into(M, start, col):  # pragma: no cover - compiled
    """The columns of the non-zeros of each row of ``M``: ``col[start[i]:start[i + 1]]``."""
    r, c = M.shape
    q = 0
    for i in range(r):
        start[i] = q
        for k in range(c):
            if M[i, k] != 0.0:
                col[q] = k
                q += 1
    start[r] = q


@njit(cache=True)
def gemm_fma_sparse_into(A, B, C, bt, start, col):  # pragma: no cover - compiled
    """:func:`gemm_fma_into` without the terms of the zero entries of one factor.

    ``C = A @ B`` (``bt`` False; ``(start, col)`` the non-zero rows of ``A``) or
    ``A @ B.T`` (True; those of ``B``), see :func:`nonzero_rows_into`. Each left-out
    term is ``fma(0, b, acc) = acc`` for a finite ``b``, so with finite factors
    the result is :func:`gemm_fma_into`'s (up to the sign of an exact zero).
    """
    r = A.shape[0]
    c = C.shape[1]
    for i in range(r):
        for j in range(c):
            acc = 0.0
            if bt:
                for qq in range(start[j], start[j + 1]):
                    q = col[qq]
                    acc = fma(A[i, q], B[j, q], acc)
            else:
                for qq in range(start[i], start[i + 1]):
                    q = col[qq]
                    acc = fma(A[i, q], B[q, j], acc)
            C[i, j] = acc


@njit(cache=True)
def _gemm_check(A, B, C):  # pragma: no cover - compiled
    AB, ABt = A @ B, A @ C.T
    X, Y = np.empty_like(AB), np.empty_like(ABt)
    gemm_fma_into(A, B, X, False)
    gemm_fma_into(A, C, Y, True)
    return np.array_equal(AB, X) and np.array_equal(ABt, Y)


@njit(cache=True)
def gemv4_into(A, v, y):  # pragma: no cover - compiled
    """``y = A @ v`` for ``A`` with 4 columns, as OpenBLAS's ``dgemv_t`` kernel sums.

    ``(a0 v0 + a2 v2) + (a1 v1 + a3 v3)`` per row (products rounded, then its
    pairwise horizontal sum): bit for bit numba's ``@`` on the running machine
    when :func:`gemm_matches_blas` says so.
    """
    for i in range(A.shape[0]):
        y[i] = (A[i, 0] * v[0] + A[i, 2] * v[2]) + (A[i, 1] * v[1] + A[i, 3] * v[3])


@njit(cache=True)
def _gemv4_check(A, v):  # pragma: no cover - compiled
    y = np.empty(A.shape[0])
    gemv4_into(A, v, y)
    return np.array_equal(A @ v, y)


def gemm_matches_blas(seed: int = 0, trials: int = 50) -> bool:
    """Whether :func:`gemm_fma_into` equals numba's ``@`` bit for bit on this machine.

    Tried on random matrices of the shapes of the compiled loop's products
    (n x n by n x n for n = 4, 6; n x m by m x m and n x m by n x m for m = 2, 3;
    (N - 1) x n by n x N and n x (N - 1) for N = 4), and :func:`gemv4_into` on 4 x 4 by 4: the
    BLAS kernel is chosen at run time by CPU, and the compiled loop uses these
    loops only where they agree.
    """
    rng = np.random.default_rng(seed)
    for _ in range(trials):
        for r, k, c in ((4, 4, 4), (6, 6, 6), (4, 2, 2), (6, 3, 3), (3, 6, 4), (3, 6, 3),
                        (5, 8, 7)):
            A = rng.standard_normal((r, k))
            if not _gemm_check(A, rng.standard_normal((k, c)), rng.standard_normal((c, k))):
                return False
        if not _gemv4_check(rng.standard_normal((4, 4)), rng.standard_normal(4)):
            return False
    return True


@njit(cache=True)
def ekf_predict_covariance_into(P, J, dt, Qd, w, iz, fma_ok):  # pragma: no cover - compiled
    """:func:`~.kernels.ekf_predict_covariance` (A.4.2) into ``P``, in place.

    ``w`` is (4, n, n) and ``iz`` (n + 1 + n n) integer work; the products are
    :func:`gemm_fma_sparse_into` over the non-zeros of ``J h`` and ``F_d`` when
    ``fma_ok`` (bit for bit the BLAS products: the Jacobians are sparse), else
    ``@``. The same operations in the same order as the kernel:
    ``F_d = (I + J h) + (J h)^2 / 2``, ``F_d P F_d^T + Q_d``, symmetrized.
    """
    n = P.shape[0]
    Fh, FF, Fd, T = w[0], w[1], w[2], w[3]
    zs, zc = iz[:n + 1], iz[n + 1:]
    for i in range(n):
        for j in range(n):
            Fh[i, j] = J[i, j] * dt
    if fma_ok:
        nonzero_rows_into(Fh, zs, zc)
        gemm_fma_sparse_into(Fh, Fh, FF, False, zs, zc)
    else:
        FF[:] = Fh @ Fh
    for i in range(n):
        for j in range(n):
            Fd[i, j] = ((1.0 if i == j else 0.0) + Fh[i, j]) + 0.5 * FF[i, j]
    if fma_ok:
        nonzero_rows_into(Fd, zs, zc)
        gemm_fma_sparse_into(Fd, P, T, False, zs, zc)
        gemm_fma_sparse_into(T, Fd, FF, True, zs, zc)
    else:
        T[:] = Fd @ P
        FF[:] = T @ Fd.T
    for i in range(n):
        for j in range(n):
            FF[i, j] = FF[i, j] + Qd[i, j]
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.5 * (FF[i, j] + FF[j, i])


@njit(cache=True)
def ekf_update_selected_into(x, P, idx, z, R, w, wm, wv, iz, fma_ok
                             ):  # pragma: no cover - compiled
    """:func:`~.kernels.ekf_update_selected` into ``x`` and ``P``, in place.

    The same formulas in the same order (filterpy's update with the Joseph
    form); ``w`` (4, n, n), ``wm`` (4, n, m), ``wv`` (2, n) and ``iz``
    (n + 1 + n n, integers) are work. The m x m inverse of ``S`` and the product
    ``K (z - H x)`` stay numpy's (LAPACK and BLAS ``dgemv``); the matrix products
    are :func:`gemm_fma_into` when ``fma_ok`` (those with ``I - K H``, which is
    zero off the diagonal outside the measured columns, over its non-zeros).
    """
    n = x.size
    m = idx.size
    PHT, K, KR = wm[0], wm[1], wm[2]
    S = wm[3][:m]
    for k in range(m):
        for i in range(n):
            PHT[i, k] = P[i, idx[k]]
    for i in range(m):
        for k in range(m):
            S[i, k] = PHT[idx[i], k] + R[i, k]
    Si = np.linalg.inv(S)
    if fma_ok:
        gemm_fma_into(PHT, Si, K, False)
    else:
        K[:] = PHT @ Si
    y = wv[0][:m]
    Ky = wv[1]
    for i in range(m):
        y[i] = z[i] - x[idx[i]]
    np.dot(K, y, Ky)
    for i in range(n):
        x[i] = x[i] + Ky[i]
    IKH, T, A = w[0], w[1], w[2]
    for i in range(n):
        for j in range(n):
            IKH[i, j] = 1.0 if i == j else 0.0
    for k in range(m):
        for i in range(n):
            IKH[i, idx[k]] -= K[i, k]
    if fma_ok:
        zs, zc = iz[:n + 1], iz[n + 1:]
        nonzero_rows_into(IKH, zs, zc)
        gemm_fma_sparse_into(IKH, P, T, False, zs, zc)
        gemm_fma_sparse_into(T, IKH, A, True, zs, zc)
        gemm_fma_into(K, R, KR, False)
        gemm_fma_into(KR, K, T, True)
    else:
        T[:] = IKH @ P
        A[:] = T @ IKH.T
        KR[:] = K @ R
        T[:] = KR @ K.T
    for i in range(n):
        for j in range(n):
            P[i, j] = A[i, j] + T[i, j]


@njit(cache=True)
def simplex_projection_into(v, out, vm, us):  # pragma: no cover - compiled
    """:func:`~.kernels.simplex_projection_1d` of ``v`` into ``out`` (``vm``, ``us``: work).

    The same operations (an insertion sort of the few entries gives the same
    sorted values as ``np.sort``), without allocating.
    """
    n = v.size
    vmax = v.max()
    for i in range(n):
        x = v[i] - vmax
        vm[i] = -2.0 if x < -2.0 else x  # np.maximum(v - v.max(), -2.0)
    for i in range(n):  # ascending insertion sort into us
        x = vm[i]
        j = i - 1
        while j >= 0 and us[j] > x:
            us[j + 1] = us[j]
            j -= 1
        us[j + 1] = x
    css = 0.0
    tau = 0.0
    for i in range(n):  # descending order, as np.sort(vm)[::-1]
        ui = us[n - 1 - i]
        css += ui
        t = (css - 1.0) / (i + 1.0)
        if ui - t > 0.0:
            tau = t
    for i in range(n):
        out[i] = max(vm[i] - tau, 0.0)


@njit(cache=True)
def weights_gradient_step_into(w, E, gamma, normalized, eps, dt, ww, Eb, fma_ok
                               ):  # pragma: no cover - compiled
    """:func:`~.kernels.weights_gradient_step` (3.57) with ``substeps = 1``, into ``w``.

    Both branches with the kernel's operations in its order: RK4, its
    products as :func:`gemm_fma_into` / :func:`gemv4_into` (N = 4 and
    ``fma_ok``) or ``@``; and (a large step) the exact solution through the
    eigen-decomposition of ``Ebar Ebar^T`` (LAPACK's, as the kernel's), its
    matrix-vector products numpy's. ``ww`` (3 N + 8, N) and ``Eb`` (N - 1, n)
    are work. Returns ``exact``.
    """
    N = w.size
    n = E.shape[1]
    scale = gamma
    if normalized:  # np.sum(E * E): the products summed in index order
        ee = 0.0
        for j in range(N):
            for i in range(n):
                ee += E[j, i] * E[j, i]
        scale = scale / (eps + ee)
    C, L, v, Lv, wk = ww[:N - 1], ww[N - 1:2 * N - 1], ww[2 * N - 1], ww[2 * N], ww[2 * N + 1]
    for i in range(N - 1):
        for j in range(n):
            Eb[i, j] = E[i, j] - E[N - 1, j]
    if fma_ok:
        gemm_fma_into(Eb, E, C, True)
    else:
        C[:] = Eb @ E.T
    for i in range(N - 1):
        for j in range(N):
            L[i, j] = -scale * C[i, j]
    for j in range(N):
        L[N - 1, j] = scale * np.sum(C[:, j])
    norm = 0.0
    for i in range(N):
        ra = 0.0
        for j in range(N):
            ra += abs(L[i, j])
        norm = max(norm, ra)
    vm, us = ww[2 * N + 7], ww[2 * N + 8]  # simplex projection work
    if dt * norm > 2.5:  # the held linear law solved exactly
        g, p0 = ww[2 * N + 2][:N - 1], ww[2 * N + 3][:N - 1]
        gt, p1, psi = ww[2 * N + 4][:N - 1], ww[2 * N + 5][:N - 1], ww[2 * N + 6][:N - 1]
        G = ww[2 * N + 9:].ravel()[:(N - 1) * (N - 1)].reshape(N - 1, N - 1)
        if fma_ok:
            gemm_fma_into(Eb, Eb, G, True)
        else:
            G[:] = Eb @ Eb.T
        np.dot(Eb, E[N - 1], g)
        lam, V = np.linalg.eigh(G)
        np.dot(V.T, w[:N - 1], p0)
        np.dot(V.T, g, gt)
        held_law_modes_into(lam, p0, gt, scale, dt, p1)
        np.dot(V, p1, psi)
        sp = 0.0
        for i in range(N - 1):
            wk[i] = psi[i]
            sp += psi[i]
        wk[N - 1] = 1.0 - sp
        simplex_projection_into(wk, w, vm, us)
        return True
    fast = fma_ok and N == 4
    for i in range(N):
        wk[i] = w[i]
    for st, c in enumerate((dt / 4.0, dt / 3.0, dt / 2.0, dt)):
        src = wk if st == 0 else v
        if fast:
            gemv4_into(L, src, Lv)
        else:
            Lv[:] = L @ src
        if st < 3:
            for i in range(N):
                v[i] = wk[i] + c * Lv[i]
        else:
            for i in range(N):
                wk[i] = wk[i] + c * Lv[i]
    if wk.min() < 0.0:
        simplex_projection_into(wk, w, vm, us)
    else:
        sw = 0.0
        for i in range(N):
            sw += wk[i]
        for i in range(N):
            w[i] = wk[i] / sw
    return False
