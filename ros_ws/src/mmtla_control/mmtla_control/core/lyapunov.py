"""Lyapunov equation and stability checks for observer and gain matrices.

The first-level adaptive law (eq. 3.10, 3.42) needs ``P = P' > 0`` solving
``A' P + P A = -Q`` for a Hurwitz observer matrix ``A`` and ``Q = Q' > 0``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

__all__ = ["check_pd", "companion", "hurwitz_poly_check", "is_hurwitz", "lyapunov_P"]


def is_hurwitz(A: ArrayLike, margin: float = 0.0) -> bool:
    """True if every eigenvalue of square ``A`` has real part < ``-margin``."""
    M = np.atleast_2d(np.asarray(A, dtype=float))
    if M.shape[0] != M.shape[1] or not np.all(np.isfinite(M)):
        return False
    return bool(np.all(np.linalg.eigvals(M).real < -margin))


def companion(c: ArrayLike) -> NDArray[np.float64]:
    """Error-dynamics matrix ``A_m`` of eq. (3.22) for gains ``c = [c1..c_gamma]``.

    The tracking error ``e = y_d - y`` obeys ``e^(gamma) + c_gamma e^(gamma-1) +
    ... + c1 e = 0`` under the virtual input (3.7), so the last row of the
    companion matrix is ``[-c1, ..., -c_gamma]`` (the thesis prints the row
    without the minus signs, which is the characteristic-polynomial convention).
    """
    cc = np.asarray(c, dtype=float).reshape(-1)
    g = cc.size
    Am = np.zeros((g, g))
    Am[:-1, 1:] = np.eye(g - 1)
    Am[-1, :] = -cc
    return Am


def hurwitz_poly_check(c: ArrayLike) -> None:
    """Raise ``ValueError`` unless ``s^g + c_g s^(g-1) + ... + c1`` is Hurwitz (eq. 3.7)."""
    cc = np.asarray(c, dtype=float).reshape(-1)
    if cc.size == 0 or not np.all(np.isfinite(cc)):
        raise ValueError("virtual-input gains must be a non-empty finite list")
    roots = np.roots(np.concatenate([[1.0], cc[::-1]]))
    if not np.all(roots.real < 0.0):
        raise ValueError(
            "virtual-input gains c = %s are not Hurwitz: s^%d + ... has roots %s"
            % (cc.tolist(), cc.size, np.round(roots, 4).tolist())
        )


def check_pd(M: ArrayLike, name: str = "matrix") -> NDArray[np.float64]:
    """Return ``M`` as a float array; raise unless symmetric positive definite."""
    A = np.atleast_2d(np.asarray(M, dtype=float))
    if A.shape[0] != A.shape[1]:
        raise ValueError(f"{name} must be square, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name} has non-finite entries")
    if not np.allclose(A, A.T, rtol=1e-10, atol=1e-12):
        raise ValueError(f"{name} must be symmetric")
    if np.min(np.linalg.eigvalsh(A)) <= 0.0:
        raise ValueError(f"{name} must be positive definite")
    return A


def lyapunov_P(A: ArrayLike, Q: ArrayLike | None = None) -> NDArray[np.float64]:
    """Solve ``A' P + P A = -Q`` (eq. 3.10) for ``P``.

    Parameters
    ----------
    A : (n, n) array_like
        Hurwitz observer matrix.
    Q : (n, n) array_like, optional
        Symmetric positive definite; identity if omitted (as in eq. 3.64).

    Returns
    -------
    P : (n, n) ndarray, symmetric positive definite.
    """
    Am = np.atleast_2d(np.asarray(A, dtype=float))
    if not is_hurwitz(Am):
        raise ValueError(
            "observer matrix A is not Hurwitz (eigenvalues %s)"
            % np.round(np.linalg.eigvals(Am), 4).tolist()
        )
    Qm = np.eye(Am.shape[0]) if Q is None else check_pd(Q, "Q")
    P = scipy.linalg.solve_continuous_lyapunov(Am.T, -Qm)
    return 0.5 * (P + P.T)
