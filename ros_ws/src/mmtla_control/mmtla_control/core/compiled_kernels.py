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
from numba import njit

__all__ = ["bank_work", "compressed_rows", "sparse_bank_step_into"]


@njit(cache=True)
def compressed_rows(M):  # pragma: no cover - compiled
    """Compressed rows of ``M``: ``(start (rows + 1,), column, value)`` of its non-zeros."""
    r, c = M.shape
    start = np.empty(r + 1, dtype=np.int64)
    col = np.empty(r * c, dtype=np.int64)
    val = np.empty(r * c)
    q = 0
    for i in range(r):
        start[i] = q
        for k in range(c):
            v = M[i, k]
            if v != 0.0:
                col[q] = k
                val[q] = v
                q += 1
    start[r] = q
    return start, col, val


def bank_work(N: int, n: int, p: int) -> tuple[np.ndarray, np.ndarray]:
    """Work arrays ``(floats, ints)`` of :func:`sparse_bank_step_into` for N models."""
    return (np.empty(2 * p * n + 2 * n * p + n + 5 * N * (n + p)),
            np.empty(2 * n * p + n + p + 2, dtype=np.int64))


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
    # compressed rows of W, and of GWP = Gamma @ (W^T @ P) (each sum in index order)
    q = 0
    for i in range(n):
        sw[i] = q
        for k in range(p):
            v = W[i, k]
            if v != 0.0:
                cw[q] = k
                vw[q] = v
                q += 1
    sw[n] = q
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
    q = 0
    for i in range(p):
        sg[i] = q
        for k in range(n):
            v = GWP[i, k]
            if v != 0.0:
                cg[q] = k
                vg[q] = v
                q += 1
    sg[p] = q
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
            for i in range(n):
                e[i] = Xin[j, i] - x[i]
            for i in range(n):
                acc = f0[i]
                for qq in range(sa[i], sa[i + 1]):
                    acc += va[qq] * e[ca[qq]]
                for qq in range(sw[i], sw[i + 1]):
                    acc += vw[qq] * Tin[j, cw[qq]]
                kx[st, j, i] = acc
            for i in range(p):
                acc = 0.0
                for qq in range(sg[i], sg[i + 1]):
                    acc -= vg[qq] * e[cg[qq]]
                kt[st, j, i] = acc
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
    moved = 0
    if project:
        for j in range(N):
            hit = False
            for i in range(p):
                v = T[j, i]
                if v < lower[i]:
                    T[j, i] = lower[i]
                    hit = True
                elif v > upper[i]:
                    T[j, i] = upper[i]
                    hit = True
            if hit:
                moved += 1
    return moved, True
