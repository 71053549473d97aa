"""Baseline: multiple fixed identification models with switching (Appendix A.2).

Cezayirli & Ciliz (refs. [9], [10]) run N fixed observers (A.2.2) and apply the
controller of the model with the smallest cost

* instantaneous (A.2.4): ``J_j = e_j^T G e_j``, or
* the Narendra index (2.29): ``J_j = alpha e_j^T G e_j + beta int_0^t
  exp(-lambda (t - tau)) e_j^T G e_j dtau``,

switching (A.2.5) only when the current model's cost exceeds the best one by
the hysteresis ``kappa > 0``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .lyapunov import check_pd

__all__ = ["SwitchingSelector"]

FloatArray = NDArray[np.float64]


class SwitchingSelector:
    """Hysteresis switching among N models on a performance index.

    Parameters
    ----------
    N, n : int
        Number of models and of states.
    kappa : float
        Hysteresis (> 0).
    G : (n, n) array_like, optional
        Positive definite weight of the cost; identity if omitted.
    index : {"instantaneous", "narendra"}
        Cost (A.2.4) or index (2.29).
    alpha, beta, lam : float
        Constants of (2.29); ``lam`` is the forgetting rate (1/s).
    initial : int
        Index of the model used at ``t = 0``.
    """

    def __init__(
        self,
        N: int,
        n: int,
        kappa: float,
        G: ArrayLike | None = None,
        index: str = "instantaneous",
        alpha: float = 1.0,
        beta: float = 0.0,
        lam: float = 1.0,
        initial: int = 0,
    ) -> None:
        if not kappa > 0.0:
            raise ValueError("switching hysteresis kappa must be > 0")
        if index not in ("instantaneous", "narendra"):
            raise ValueError(f"unknown switching index {index!r}")
        if index == "narendra" and not (alpha >= 0 and beta >= 0 and lam > 0):
            raise ValueError("Narendra index needs alpha >= 0, beta >= 0, lambda > 0")
        if not 0 <= initial < N:
            raise ValueError(f"initial model index {initial} outside 0..{N - 1}")
        self.N, self.n = int(N), int(n)
        self.kappa = float(kappa)
        self.G = np.eye(n) if G is None else check_pd(G, "switching weight G")
        self.index = index
        self.alpha, self.beta, self.lam = (
            (float(alpha), float(beta), float(lam)) if index == "narendra" else (1.0, 0.0, 1.0)
        )
        self.initial = int(initial)
        self.current = self.initial
        self.integral = np.zeros(self.N)
        self.switch_count = 0

    def reset(self) -> None:
        self.current = self.initial
        self.integral = np.zeros(self.N)
        self.switch_count = 0

    def cost(self, E: ArrayLike) -> FloatArray:
        """Current index of every model for errors ``E`` (N, n)."""
        Ev = np.asarray(E, dtype=float)
        inst = np.einsum("ij,jk,ik->i", Ev, self.G, Ev)
        return self.alpha * inst + self.beta * self.integral

    def update(self, E: ArrayLike, dt: float) -> int:
        """Decide the model for this control period (A.2.5); return its index.

        The integral term is advanced over ``dt`` afterwards with the
        instantaneous cost held (exact for a zero-order hold).
        """
        Ev = np.asarray(E, dtype=float)
        J = self.cost(Ev)
        best = int(np.argmin(J))
        if best != self.current and J[self.current] - J[best] >= self.kappa:
            self.current = best
            self.switch_count += 1
        if self.beta > 0.0:
            inst = np.einsum("ij,jk,ik->i", Ev, self.G, Ev)
            decay = np.exp(-self.lam * dt)
            self.integral = decay * self.integral + (1.0 - decay) / self.lam * inst
        return self.current
