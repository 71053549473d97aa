"""Certainty-equivalence feedback-linearizing controllers for SISO plants.

Linear parameterization (eq. 3.6, 3.11, 3.12, 3.60)::

    y^(gamma) = P(theta)^T (F(x) + G(x) u)          (3.5, multilinear P)
    u = (v_hat - P(theta_s)^T F(x)) / (P(theta_s)^T G(x))

Nonlinear parameterization, full relative degree n (eq. 4.15, 4.34)::

    u = (-f0(x) - w_f(x).theta_s + d(x, theta_s) v_hat) / g(x)

Both use the virtual input (3.7)/(3.11)/(4.5)::

    v_hat = y_d^(gamma) + c_gamma (y_d^(gamma-1) - yhat^(gamma-1)) + ... + c_1 (y_d - y)

whose output derivatives come from the model at the current estimate
(certainty equivalence), never from differentiating a measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .lyapunov import hurwitz_poly_check

__all__ = [
    "ControlInfo",
    "LinearParamModel",
    "LinearizingController",
    "NonlinearLinearizingController",
    "NonlinearParamModel",
    "virtual_input",
]

FloatArray = NDArray[np.float64]


def virtual_input(c: FloatArray, yd: FloatArray, y: FloatArray) -> float:
    """Virtual input (3.11): ``yd`` has gamma + 1 entries, ``y`` has gamma."""
    g = c.size
    return float(yd[g]) + float(c @ (yd[:g] - y[:g]))


class LinearParamModel(Protocol):
    n: int
    p: int
    gamma: int

    def multilinear(self, theta: FloatArray) -> FloatArray: ...
    def lie_terms(self, x: FloatArray) -> tuple[FloatArray, FloatArray]: ...
    def output_derivatives(self, x: FloatArray, theta: FloatArray) -> FloatArray: ...


class NonlinearParamModel(Protocol):
    n: int
    p: int

    def np_terms(self, x: FloatArray) -> tuple[float, FloatArray, FloatArray, float]: ...


@dataclass
class ControlInfo:
    """Counters a controller keeps about its guards (for diagnostics)."""

    saturated: int = 0
    denominator_guarded: int = 0
    non_finite: int = 0
    min_denominator: float = field(default=float("inf"))


def _finish(u: float, u_limit: float | None, info: ControlInfo, last: float) -> float:
    if not np.isfinite(u):
        info.non_finite += 1
        return last if np.isfinite(last) else 0.0
    if u_limit is not None and abs(u) > u_limit:
        info.saturated += 1
        return float(np.copysign(u_limit, u))
    return u


class LinearizingController:
    """Feedback linearization for the linear parameterization (eq. 3.12, 3.60).

    Parameters
    ----------
    model : LinearParamModel
        Supplies ``P(theta)``, ``F(x)``, ``G(x)`` and ``yhat^(k)(x, theta)``.
    c : (gamma,) array_like
        Gains ``[c1, ..., c_gamma]``; ``s^gamma + c_gamma s^(gamma-1) + ... + c1``
        must be Hurwitz (checked).
    u_limit : float, optional
        Symmetric actuator limit.
    den_min : float
        ``|P^T G|`` is kept above this (sign preserved) so the inverse stays bounded.
    """

    def __init__(self, model: LinearParamModel, c: ArrayLike,
                 u_limit: float | None = None, den_min: float = 1e-6) -> None:
        cc = np.asarray(c, dtype=float).reshape(-1)
        if cc.size != model.gamma:
            raise ValueError(f"need {model.gamma} virtual-input gains, got {cc.size}")
        hurwitz_poly_check(cc)
        if u_limit is not None and not u_limit > 0:
            raise ValueError("u_limit must be > 0")
        self.model = model
        self.c = cc
        self.u_limit = u_limit
        self.den_min = float(den_min)
        self.info = ControlInfo()
        self.last_u = 0.0

    def __call__(self, x: FloatArray, theta: FloatArray, yd: FloatArray) -> float:
        """Control input at state ``x`` and estimate ``theta``; ``yd`` = (gamma+1,) derivatives."""
        m = self.model
        P = m.multilinear(theta)
        F, G = m.lie_terms(x)
        v = virtual_input(self.c, yd, m.output_derivatives(x, theta))
        den = float(P @ G)
        self.info.min_denominator = min(self.info.min_denominator, abs(den))
        if abs(den) < self.den_min:
            self.info.denominator_guarded += 1
            den = self.den_min if den >= 0 else -self.den_min
        u = _finish((v - float(P @ F)) / den, self.u_limit, self.info, self.last_u)
        self.last_u = u
        return u


class NonlinearLinearizingController:
    """Feedback linearization for the nonlinear parameterization (eq. 4.15, 4.34).

    ``d(x, theta) = w_d.theta`` is floored at ``d_min ||w_d(x)||_1`` (assumption
    d > 0 of Section 4.2, as in the nonlinear bank) and ``|g(x)|`` at ``g_min``,
    so the law stays bounded.
    """

    def __init__(self, model: NonlinearParamModel, c: ArrayLike,
                 u_limit: float | None = None, d_min: float = 0.05,
                 g_min: float = 1e-3) -> None:
        cc = np.asarray(c, dtype=float).reshape(-1)
        if cc.size != model.n:
            raise ValueError(f"need {model.n} virtual-input gains, got {cc.size}")
        hurwitz_poly_check(cc)
        if not (d_min > 0 and g_min > 0):
            raise ValueError("d_min and g_min must be > 0")
        self.model = model
        self.c = cc
        self.u_limit = u_limit
        self.d_min = float(d_min)
        self.g_min = float(g_min)
        self.info = ControlInfo()
        self.last_u = 0.0

    def __call__(self, x: FloatArray, theta: FloatArray, yd: FloatArray) -> float:
        f0, wf, wd, g = self.model.np_terms(x)
        v = virtual_input(self.c, yd, x)
        d = float(wd @ theta)
        floor = self.d_min * float(np.abs(wd).sum())
        self.info.min_denominator = min(self.info.min_denominator, abs(g))
        if d < floor:
            self.info.denominator_guarded += 1
            d = floor
        if abs(g) < self.g_min:
            self.info.denominator_guarded += 1
            g = self.g_min if g >= 0 else -self.g_min
        u = _finish((-f0 - float(wf @ theta) + d * v) / g, self.u_limit, self.info, self.last_u)
        self.last_u = u
        return u


class MIMOModel(Protocol):
    n: int
    p: int
    m: int

    def lie_terms(self, x: FloatArray, th: FloatArray) -> tuple[FloatArray, FloatArray]: ...
    def output_derivatives(self, x: FloatArray, th: FloatArray) -> FloatArray: ...


@dataclass
class MIMOControlInfo:
    """Guard counters of the MIMO controller (for diagnostics and the tables)."""

    saturated: int = 0
    near_singular: int = 0
    non_finite: int = 0
    min_sigma: float = field(default=float("inf"))


class MIMOLinearizingController:
    """Static decoupling feedback linearization (eq. 5.10, 5.14, 5.24).

    ``u = A(x, theta)^-1 (v_hat - B(x, theta))`` with the virtual inputs (5.15).
    Near the singular set of ``A`` (smallest singular value below ``sigma_min``)
    the inverse is replaced by the damped least-squares inverse
    ``A^T (A A^T + sigma_min^2 I)^-1``, so ``u`` stays bounded; the output is
    saturated at ``+-u_limit``. A lower-triangular ``A`` (the TRMS's) is solved
    row by row, each pivot damped the same way, and each later input is computed
    from the earlier inputs as applied (after saturation), which keeps the
    decoupling of the later channels when an earlier one saturates.
    ``saturated_now`` tells the scheme to freeze the adaptation for this step
    (anti-windup).

    Parameters
    ----------
    model : MIMOModel
    gains : list of (gamma_i,) array_like
        Per output ``[c1, ..., c_gamma]`` in this package's order: ``c1``
        multiplies ``y_d - y`` and ``s^gamma + c_gamma s^(gamma-1) + ... + c1``
        must be Hurwitz (checked).
    """

    def __init__(self, model: MIMOModel, gains: list[ArrayLike], u_limit: float | None = 2.5,
                 sigma_min: float = 1e-3) -> None:
        if len(gains) != model.m:
            raise ValueError(f"need gains for {model.m} outputs, got {len(gains)}")
        cs = []
        for i, g in enumerate(gains):
            c = np.asarray(g, dtype=float).reshape(-1)
            try:
                hurwitz_poly_check(c)
            except ValueError as exc:
                raise ValueError(f"output {i}: {exc}") from None
            cs.append(c)
        if u_limit is not None and not u_limit > 0:
            raise ValueError("u_limit must be > 0")
        if not sigma_min > 0:
            raise ValueError("sigma_min must be > 0")
        self.model = model
        self.c = cs
        self.u_limit = u_limit
        self.sigma_min = float(sigma_min)
        self.info = MIMOControlInfo()
        self.last_u = np.zeros(model.m)
        self.saturated_now = False
        self.sigma_now = float("inf")

    def __call__(self, x: FloatArray, theta: FloatArray, yd: FloatArray) -> FloatArray:
        """``yd`` has shape (m, gamma + 1): each output's reference derivatives."""
        m = self.model
        if hasattr(m, "control_terms"):
            B, A, yh = m.control_terms(x, theta)
        else:
            B, A = m.lie_terms(x, theta)
            yh = m.output_derivatives(x, theta)
        v = np.array([virtual_input(c, yd[i], yh[i]) for i, c in enumerate(self.c)])
        rhs = v - B
        smin = _sigma_min(A)
        self.sigma_now = smin
        if smin < self.info.min_sigma:
            self.info.min_sigma = smin
        lim = self.u_limit
        self.saturated_now = False
        sm = self.sigma_min
        if smin < sm:
            self.info.near_singular += 1
        if A.shape == (2, 2) and A[0, 1] == 0.0:
            # Lower-triangular decoupling (the TRMS): solve row by row, each input
            # regularized near its own singular pivot and saturated, and the second
            # computed from the first input as applied, so a saturated or singular
            # first channel does not corrupt the second.
            (a00, _, a10, a11), (r0, r1) = A.ravel().tolist(), rhs.tolist()
            out = []
            for i, (a, r) in enumerate(((a00, r0), (a11, r1))):
                if i == 1:
                    r -= a10 * out[0]
                ui = a * r / (a * a + sm * sm) if abs(a) < sm else r / a
                if not math.isfinite(ui):
                    self.info.non_finite += 1
                    ui = float(self.last_u[i])
                if lim is not None and abs(ui) > lim:
                    ui = math.copysign(lim, ui)
                    self.saturated_now = True
                out.append(ui)
            u = np.array(out)
            if self.saturated_now:
                self.info.saturated += 1
        else:
            if smin < self.sigma_min:
                lam2 = self.sigma_min**2
                u = A.T @ np.linalg.solve(A @ A.T + lam2 * np.eye(A.shape[0]), rhs)
            else:
                u = np.linalg.solve(A, rhs)
            if not np.all(np.isfinite(u)):
                self.info.non_finite += 1
                u = self.last_u.copy()
            if lim is not None and np.any(np.abs(u) > lim):
                self.info.saturated += 1
                self.saturated_now = True
                u = np.clip(u, -lim, lim)
        self.last_u = u
        return u


def _sigma_min(A: FloatArray) -> float:
    """Smallest singular value (closed form for 2 x 2); 0 for a non-finite matrix."""
    if not math.isfinite(float(A.sum())):
        return 0.0
    if A.shape == (2, 2):
        a, b, c, d = A.ravel().tolist()
        T = a * a + b * b + c * c + d * d
        D = abs(a * d - b * c)
        disc = max(T * T - 4.0 * D * D, 0.0)
        return math.sqrt(max(0.5 * (T - math.sqrt(disc)), 0.0))
    return float(np.linalg.svd(A, compute_uv=False)[-1])


class DynamicExtensionController:
    """Model-following control through a dynamic extension (eq. 6.10-6.13, 6.18).

    The first input is extended by a double integrator, ``u1 = z1``, ``z1' = z2``,
    ``z2' = ubar1``; the extended system is linearized statically::

        [ubar1, u2] = A_e(x, z, theta)^-1 (v_hat - B_e(x, z, theta))

    with virtual inputs of order 4 that track the reference model's outputs and
    derivatives. ``det A_e`` is proportional to the thrust ``z1``: below
    ``z1_min`` (the low-thrust guard), or when the smallest singular value of
    ``A_e`` falls under ``sigma_min``, a damped least-squares inverse is used and
    counted. The motor voltages ``Vf = (u1 + u2)/2`` and ``Vb = (u1 - u2)/2`` are
    kept within ``+-v_max`` by limiting ``u2`` (and ``z1``, whose integrator stops
    at the limit: anti-windup); ``saturated_now`` flags such periods.
    """

    def __init__(self, model: Any, gains: list[ArrayLike], dt: float, v_max: float = 24.0,
                 z1_min: float = 0.2, sigma_min: float = 1e-3) -> None:
        if len(gains) != model.m:
            raise ValueError(f"need gains for {model.m} outputs, got {len(gains)}")
        cs = []
        for i, g in enumerate(gains):
            c = np.asarray(g, dtype=float).reshape(-1)
            if c.size != 4:
                raise ValueError(f"output {i}: the extended system has relative degree 4, "
                                 "need 4 gains")
            try:
                hurwitz_poly_check(c)
            except ValueError as exc:
                raise ValueError(f"output {i}: {exc}") from None
            cs.append(c)
        if not (dt > 0 and v_max > 0 and z1_min > 0 and sigma_min > 0):
            raise ValueError("need dt, v_max, z1_min and sigma_min > 0")
        self.model = model
        self.c = cs
        self.dt = float(dt)
        self.v_max = float(v_max)
        self.z1_min = float(z1_min)
        self.sigma_min = float(sigma_min)
        self.info = MIMOControlInfo()
        self.low_thrust = 0
        self.z = np.zeros(2)
        self.last_u = np.zeros(2)
        self.saturated_now = False
        self.sigma_now = float("inf")

    def prepare(self, theta: FloatArray, x: FloatArray) -> None:
        """Start at the hover thrust the estimate ``theta`` implies at state ``x``."""
        z1 = self.model.hover_thrust(x, theta) if hasattr(self.model, "hover_thrust") else 0.0
        self.reset(float(np.clip(z1, -2.0 * self.v_max, 2.0 * self.v_max)))

    def reset(self, z1: float) -> None:
        """Start the extension at thrust ``z1`` (e.g. the hover estimate) and ``z2 = 0``."""
        self.z = np.array([float(z1), 0.0])
        self.info = MIMOControlInfo()
        self.low_thrust = 0

    def __call__(self, x: FloatArray, theta: FloatArray, yd: FloatArray) -> FloatArray:
        """``yd`` (2, 5): reference-model outputs and derivatives up to order 4."""
        B, A, yh = self.model.extension_terms(x, self.z, theta)
        v = np.array([virtual_input(c, yd[i], yh[i]) for i, c in enumerate(self.c)])
        rhs = v - B
        smin = _sigma_min(A)
        self.sigma_now = smin
        if smin < self.info.min_sigma:
            self.info.min_sigma = smin
        z1, z2 = self.z.tolist()
        low = abs(z1) < self.z1_min
        if low:
            self.low_thrust += 1
        if low or smin < self.sigma_min:
            self.info.near_singular += 1
            lam = max(self.sigma_min, float(np.max(np.abs(A))) * self.z1_min)
            w = A.T @ np.linalg.solve(A @ A.T + lam * lam * np.eye(2), rhs)
        else:
            (a, b, c, d), (r0, r1) = A.ravel().tolist(), rhs.tolist()
            det = a * d - b * c
            w = np.array([(d * r0 - b * r1) / det, (a * r1 - c * r0) / det])
        ubar1, u2 = w.tolist()
        if not (math.isfinite(ubar1) and math.isfinite(u2)):
            self.info.non_finite += 1
            ubar1 = u2 = 0.0
        lim = 2.0 * self.v_max
        sat = False
        room = max(lim - abs(z1), 0.0)  # both motors within +-v_max
        if abs(u2) > room:
            u2 = math.copysign(room, u2)
            sat = True
        u = np.array([z1, u2])
        dt = self.dt  # the extension over the period, ubar1 held, stopped at the limit
        z1n = z1 + dt * z2 + 0.5 * dt * dt * ubar1
        z2n = z2 + dt * ubar1
        if abs(z1n) > lim:
            z1n = math.copysign(lim, z1n)
            z2n = 0.0
            sat = True
        self.z = np.array([z1n, z2n])
        self.saturated_now = sat
        if sat:
            self.info.saturated += 1
        self.last_u = u
        return u
