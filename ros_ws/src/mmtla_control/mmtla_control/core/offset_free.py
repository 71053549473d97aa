"""Offset-free tracking for the MIMO plants: disturbance states in the EKF, integral action.

The option also carries the new scheme's own loop settings (:class:`OffsetFreeSettings`:
where the helicopter's extension starts, the first-level gain, the damped-pivot
threshold), which address transients rather than offsets.

Why the thesis's loop rests off its set point on a rig that differs from its model
(measured, ``docs/control.md``, ``scripts/probe_offsets.py``): the EKF of A.4 runs at
the nominal theta; where the rig differs (the TRMS's cross-reaction lead-lag at lab
fidelity, whose DC gain is 1 where the model has its high-frequency gain 1.75; a tail
rotor that has lost 30 % of its gain) it explains the stationary encoder readings with
biased unmeasured states, a phantom rate among them. The virtual input (5.15) then
balances ``c1 (y_d - yhat)`` against ``c2 yhat'`` and the output rests at
``y_d - y = (c2/c1) yhat' + (yhat - y)``; the bank, which learns from the EKF's states,
cannot see the bias (its states obey the nominal model). Two remedies, usable together:

**1. Offset-free estimation** (:class:`DisturbanceModel`, :class:`DisturbanceObserver`;
Muske and Badgwell's disturbance model on the EKF of A.4). The EKF's model gets one
constant disturbance per measured output, an unknown acceleration on the state whose
derivative carries the output's second derivative (TRMS: pitch and yaw accelerations,
states 1 and 3 of (5.51))::

    x' = f(x, u, theta_nom) + E d,    d' = w_d  (random walk, intensity q_d)

Each ``d_j`` is observable from its encoder (the angle is ``d_j`` integrated twice plus
known terms). At rest with zero innovation the augmented EKF has ``yhat = y`` and
``yhat' = 0``: the mismatch lands in ``d`` instead of in a phantom rate. The bank and the
controller read the plant states of this EKF, not ``d``: the bank's first level (3.9)
then identifies the rig's actual behaviour from unbiased states, and at rest its
identification errors vanish, so ``f(xhat, u, theta_i) -> 0`` for each model and, ``f``
being affine in theta (5.20) and the weights on the simplex, ``f(xhat, u, theta_s) -> 0``:
the certainty-equivalence derivatives (5.15) are zero, ``v = c1 (y_d - yhat) = B + A u``
with ``B + A u = 0`` at rest, hence ``y = yhat = y_d``. This is an argument about the
equilibrium (where the loop comes to rest it rests without offset), not a proof that it
converges: that rests on the thesis's results for the bank and weights, and is measured
(``docs/control.md``). (Cancelling ``d`` in the control
law as well counts the mismatch twice, once in ``d`` and once in the adapted theta:
measured, the lab pitch then saturates at 0.60 rad and the yaw drifts to 0.25 rad.)

**2. Integral action** on the *encoders'* output error (:class:`OffsetFreeController`),
added to the virtual input of (5.15)/(6.13)::

    xi_i' = e_i = y_d,i - y_i
    v_i   = y_d^(g) + c_g (y_d^(g-1) - yhat^(g-1)) + ... + c_1 (y_d - yhat) + k_i xi_i

Stability of the integral action (it extends the argument of (5.12)/(3.22)): with exact
linearization and a matched disturbance ``d_i`` (the bias the mismatch leaves in ``y_i^(g) = v_i +
d_i``), the error obeys ``e^(g) + c_g e^(g-1) + ... + c_1 e + k_i xi = -d_i``; for a
constant ``d_i``, differentiating gives ``(s^(g+1) + c_g s^g + ... + c_1 s + k_i) e = 0``,
so ``e -> 0`` whenever that polynomial is Hurwitz, which :class:`IntegralSettings`
checks against the controller's gains (for the TRMS pitch gains ``s^3 + 30 s^2 + 45 s +
60`` Routh gives ``0 < k < 86``, for the yaw's ``s^3 + 15 s^2 + 30 s + 15`` it gives
``0 < k < 29``). The integrator only acts where it helps:

* **integral separation** (conditional integration): it integrates only while
  ``|e_i| <= separation_i``; during large transients it holds, so it never stores the
  error of a transient the thesis's loop handles by itself;
* **directional anti-windup**: while the input paired with output ``i`` sits at its
  voltage limit, integration that would push that input further into the limit is
  held, integration that pulls it back is allowed (a plain freeze-while-saturated can
  hold a wound-up integrator at the limit forever). The pairing is diagonal
  (pitch-``u_v``, yaw-``u_h``; the TRMS's lower-triangular ``A``) and the direction is
  the sign of the pivot ``A_ii`` at the current estimate, ``du_i / dxi_i = k_i / A_ii``.
  For a controller without such a pairing (the helicopter's dynamic extension) the
  rule is: while it saturates, the integrator may only move toward zero;
* a **clamp** ``|xi_i| <= limit_i``.

In every mode the integral term ``k_i xi_i`` is a bounded, piecewise-continuous input
to the thesis's Hurwitz error dynamics (5.12), which are input-to-state stable, so the
errors stay bounded; once the loop is unsaturated and inside the separation bands the
augmented polynomial above governs and the offset decays. This is a local argument
(as the thesis's, it presumes the linearization is exact up to ``d_i``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .lyapunov import hurwitz_poly_check

__all__ = [
    "DisturbanceModel",
    "DisturbanceObserver",
    "DisturbanceSettings",
    "IntegralCounters",
    "IntegralSettings",
    "OffsetFreeController",
    "OffsetFreeError",
    "OffsetFreeSettings",
    "disturbance_observer",
    "start_at",
]

FloatArray = NDArray[np.float64]


class OffsetFreeError(ValueError):
    """Invalid offset-free settings (the message names the setting and the output)."""


def _per_output(value: Any, outputs: Sequence[str], name: str, allow_zero: bool,
                allow_inf: bool = False) -> tuple[float, ...]:
    """A scalar (every output) or a mapping ``{output: value}`` -> a tuple in output order."""
    if isinstance(value, Mapping):
        extra = sorted(set(value) - set(outputs))
        if extra:
            raise OffsetFreeError(f"{name}: unknown output {extra[0]!r}; expected "
                                  f"{list(outputs)}")
        missing = [o for o in outputs if o not in value]
        if missing:
            raise OffsetFreeError(f"{name}: missing output {missing[0]!r}")
        raw = [value[o] for o in outputs]
    elif isinstance(value, (list, tuple)):
        if len(value) != len(outputs):
            raise OffsetFreeError(f"{name}: expected {len(outputs)} values "
                                  f"({list(outputs)}), got {len(value)}")
        raw = list(value)
    else:
        raw = [value] * len(outputs)
    out = []
    for o, v in zip(outputs, raw):
        if isinstance(v, bool):
            raise OffsetFreeError(f"{name}.{o}: expected a number, got {v!r}")
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise OffsetFreeError(f"{name}.{o}: expected a number, got {v!r}") from None
        if math.isnan(f) or (math.isinf(f) and not allow_inf) or f < 0 \
                or (f == 0 and not allow_zero):
            raise OffsetFreeError(f"{name}.{o}: expected a {'' if allow_zero else 'positive '}"
                                  f"{'number >= 0' if allow_zero else 'number'}"
                                  f"{'' if allow_inf else ' (finite)'}, got {v!r}")
        out.append(f)
    return tuple(out)


@dataclass(frozen=True)
class IntegralSettings:
    """Settings of the output integrators, one entry per controlled output.

    Parameters
    ----------
    outputs : tuple of str
        Output names (e.g. ``("pitch", "yaw")``), in the controller's order.
    ki : tuple of float
        Integral gains ``k_i`` (1/s^(g+1)); 0 switches an output's integrator off.
    separation : tuple of float
        ``|e_i|`` (rad) at or below which the integrator runs (``inf``: always).
    limit : tuple of float
        Clamp of ``|xi_i|`` (rad s).
    """

    outputs: tuple[str, ...]
    ki: tuple[float, ...]
    separation: tuple[float, ...]
    limit: tuple[float, ...]

    def __post_init__(self) -> None:
        m = len(self.outputs)
        for name in ("ki", "separation", "limit"):
            if len(getattr(self, name)) != m:
                raise OffsetFreeError(f"{name}: expected {m} values ({list(self.outputs)})")
        _per_output(self.ki, self.outputs, "ki", allow_zero=True)
        _per_output(self.separation, self.outputs, "separation", allow_zero=False,
                    allow_inf=True)
        _per_output(self.limit, self.outputs, "limit", allow_zero=False, allow_inf=True)

    @classmethod
    def from_mapping(cls, raw: Mapping[str, Any], outputs: Sequence[str]) -> IntegralSettings:
        """From ``{"ki": ..., "separation": ..., "limit": ...}`` (scalars or per output).

        ``ki`` is required; ``separation`` defaults to ``inf``, ``limit`` to ``inf``.
        Unknown keys raise :class:`OffsetFreeError` naming them.
        """
        if not isinstance(raw, Mapping):
            raise OffsetFreeError(f"expected a mapping with 'ki', got {type(raw).__name__}")
        unknown = sorted(set(raw) - {"ki", "separation", "limit"})
        if unknown:
            raise OffsetFreeError(f"unknown key {unknown[0]!r}; expected 'ki', "
                                  "'separation', 'limit'")
        if "ki" not in raw:
            raise OffsetFreeError("missing key 'ki' (the integral gain per output)")
        outs = tuple(outputs)
        return cls(outs, _per_output(raw["ki"], outs, "ki", allow_zero=True),
                   _per_output(raw.get("separation", math.inf), outs, "separation",
                               allow_zero=False, allow_inf=True),
                   _per_output(raw.get("limit", math.inf), outs, "limit",
                               allow_zero=False, allow_inf=True))

    def check_gains(self, gains: Sequence[ArrayLike]) -> None:
        """Raise unless ``s^(g+1) + c_g s^g + ... + c_1 s + k_i`` is Hurwitz per output."""
        if len(gains) != len(self.outputs):
            raise OffsetFreeError(f"ki: the controller has {len(gains)} outputs, the settings "
                                  f"{len(self.outputs)}")
        for o, k, c in zip(self.outputs, self.ki, gains):
            if k == 0.0:
                continue
            cc = np.asarray(c, dtype=float).reshape(-1)
            try:
                hurwitz_poly_check(np.concatenate([[k], cc]))
            except ValueError:
                raise OffsetFreeError(
                    f"ki.{o}: {k:g} with the gains {cc.tolist()} makes s^{cc.size + 1} + ... "
                    f"+ {cc[0]:g} s + {k:g} non-Hurwitz; lower it") from None


@dataclass
class IntegralCounters:
    """How often each rule held an output's integrator (for diagnostics and the rows)."""

    separated: list[int] = field(default_factory=list)
    held_saturated: list[int] = field(default_factory=list)
    clamped: list[int] = field(default_factory=list)

    def as_dict(self) -> dict[str, list[int]]:
        return {"integral_separated": list(self.separated),
                "integral_held_saturated": list(self.held_saturated),
                "integral_clamped": list(self.clamped)}


class OffsetFreeController:
    """A MIMO linearizing controller with output integrators (see module docstring).

    Wraps :class:`~.linearizing.MIMOLinearizingController` or
    :class:`~.linearizing.DynamicExtensionController`: the integral term is added to
    the highest reference derivative it is handed, which adds it to the virtual input
    (5.15) exactly. Call :meth:`set_measurement` with the controlled outputs'
    encoder readings before each call. Other attributes (``info``, ``saturated_now``,
    ``sigma_now``, ``low_thrust``, ...) are the wrapped controller's.

    Parameters
    ----------
    inner : controller
        Has ``c`` (per-output gains), ``model`` and returns the applied ``u`` (m,).
    settings : IntegralSettings
    dt : float
        Control period (s): the integrator's Euler step.
    u_limit : float, optional
        The inner controller's input limit (the pivot-directional rule); ``None`` for
        a controller without a diagonal input pairing (then the toward-zero rule).
    """

    def __init__(self, inner: Any, settings: IntegralSettings, dt: float,
                 u_limit: float | None = None) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise OffsetFreeError(f"dt: expected a control period > 0, got {dt!r}")
        settings.check_gains(inner.c)
        self.inner = inner
        self.settings = settings
        self.dt = float(dt)
        self.u_limit = u_limit
        self._ki = np.array(settings.ki)
        self._sep = np.array(settings.separation)
        self._lim = np.array(settings.limit)
        self._pivots = u_limit is not None and hasattr(inner.model, "control_terms")
        self.xi = np.zeros(len(settings.outputs))
        self.y: FloatArray | None = None
        self.counters = IntegralCounters()
        self.reset()

    def integral_counters(self) -> dict[str, list[int]]:
        """The integrators' hold and clamp counts per output (for the rows)."""
        return self.counters.as_dict()

    def __getattr__(self, name: str) -> Any:
        if name == "inner":  # not yet set (e.g. while unpickling)
            raise AttributeError(name)
        return getattr(self.inner, name)

    def reset(self) -> None:
        """Zero the integrators and their counters."""
        m = len(self.settings.outputs)
        self.xi = np.zeros(m)
        self.counters = IntegralCounters([0] * m, [0] * m, [0] * m)

    def prepare(self, theta: FloatArray, x: FloatArray) -> None:
        """Start of a run: zero the integrators (and prepare the wrapped controller)."""
        self.reset()
        self.y = None
        if hasattr(self.inner, "prepare"):
            self.inner.prepare(theta, x)

    def set_measurement(self, y: ArrayLike) -> None:
        """The controlled outputs as the encoders read them at this tick, shape (m,)."""
        self.y = np.asarray(y, dtype=float).reshape(-1)

    def __call__(self, x: FloatArray, theta: FloatArray, yd: FloatArray) -> FloatArray:
        """``u`` at estimate ``x``, parameter ``theta``, reference derivatives ``yd`` (m, g+1)."""
        if self.y is None:
            raise OffsetFreeError("set_measurement was not called before the control step")
        ydd = np.array(yd, dtype=float)
        ydd[:, -1] += self._ki * self.xi
        u = self.inner(x, theta, ydd)
        e = ydd[:, 0] - self.y
        self._integrate(e, x, theta, np.asarray(u, dtype=float))
        return u

    def _integrate(self, e: FloatArray, x: FloatArray, theta: FloatArray, u: FloatArray) -> None:
        """One Euler step of the integrators under the three rules."""
        c = self.counters
        if self._pivots:
            _, A, _ = self.inner.model.control_terms(x, theta)
            lim = float(self.u_limit)  # type: ignore[arg-type]
        sat = bool(getattr(self.inner, "saturated_now", False))
        for i in range(self.xi.size):
            k = self._ki[i]
            if k == 0.0 or not math.isfinite(float(e[i])):
                continue
            ei = float(e[i])
            if abs(ei) > self._sep[i]:
                c.separated[i] += 1
                continue
            if self._pivots:
                ui = float(u[i])
                pivot = float(A[i, i])
                at_limit = abs(ui) >= lim * (1.0 - 1e-12)
                # du_i / dxi_i has the sign of k / A_ii: hold if integrating pushes u_i
                # further into its limit
                if at_limit and math.copysign(1.0, ui) * ei * pivot > 0.0:
                    c.held_saturated[i] += 1
                    continue
            elif sat and ei * float(self.xi[i]) > 0.0:
                c.held_saturated[i] += 1
                continue
            xn = float(self.xi[i]) + self.dt * ei
            if abs(xn) > self._lim[i]:
                xn = math.copysign(float(self._lim[i]), xn)
                c.clamped[i] += 1
            self.xi[i] = xn


class DisturbanceModel:
    """A state model augmented with constant input disturbances (offset-free estimation).

    ``x_a = [x, d]`` with ``x' = f(x, u, theta) + E d`` and ``d' = 0`` (a random walk
    once the EKF's process noise drives it): ``d_j`` is an unknown acceleration on
    state ``channels[j]`` (for the TRMS the pitch and yaw accelerations, states 1 and
    3, which carry the outputs' second derivatives ``y'' = F(x)`` of (5.7)). With as
    many disturbances as measured outputs, each entering the integrator chain of a
    measured angle, ``d`` is observable from the encoders (the angle is ``d``
    integrated twice), and an EKF over ``x_a`` at rest has zero innovation only if
    ``f + E d = 0`` at the *measured* angles: the mismatch lands in ``d`` instead of a
    phantom rate (the offset-free estimation of Muske and Badgwell, 2002, here on the
    EKF of A.4).
    """

    def __init__(self, model: Any, channels: Sequence[int]) -> None:
        ch = [int(c) for c in channels]
        if not ch or any(c < 0 or c >= model.n for c in ch) or len(set(ch)) != len(ch):
            raise OffsetFreeError(f"disturbance channels: expected distinct state indices in "
                                  f"0..{model.n - 1}, got {list(channels)}")
        self.base = model
        self.channels = tuple(ch)
        self.n0 = int(model.n)
        self.nd = len(ch)
        self.n = self.n0 + self.nd
        self.E = np.zeros((self.n0, self.nd))
        self.E[ch, np.arange(self.nd)] = 1.0

    def f(self, x: FloatArray, u: FloatArray, th: FloatArray) -> FloatArray:
        xa = np.asarray(x, dtype=float)
        out = np.zeros(self.n)
        out[:self.n0] = self.base.f(xa[:self.n0], u, th) + self.E @ xa[self.n0:]
        return out

    def jacobian(self, x: FloatArray, u: FloatArray, th: FloatArray) -> FloatArray:
        xa = np.asarray(x, dtype=float)
        J = np.zeros((self.n, self.n))
        J[:self.n0, :self.n0] = self.base.jacobian(xa[:self.n0], u, th)
        J[:self.n0, self.n0:] = self.E
        return J


class DisturbanceObserver:
    """The EKF over a :class:`DisturbanceModel`, seen by the loop as an EKF over ``x``.

    ``x``/``x_view()`` are the plant states (the bank and the controller read them);
    :attr:`disturbance` is the estimate of ``d``. ``predict``/``update`` are the
    wrapped EKF's (Appendix A.4).
    """

    def __init__(self, ekf: Any, model: DisturbanceModel) -> None:
        if ekf.n != model.n:
            raise OffsetFreeError(f"the EKF has {ekf.n} states, the augmented model {model.n}")
        self.ekf = ekf
        self.model = model

    @property
    def rejected(self) -> int:
        return int(self.ekf.rejected)

    @property
    def n(self) -> int:
        """States of the augmented filter (plant states and disturbances)."""
        return int(self.ekf.n)

    @property
    def m(self) -> int:
        return int(self.ekf.m)

    @property
    def Qc(self) -> FloatArray:
        return self.ekf.Qc  # type: ignore[no-any-return]

    @property
    def Rc(self) -> FloatArray:
        return self.ekf.Rc  # type: ignore[no-any-return]

    def set_noise(self, Q: ArrayLike | None = None, R: ArrayLike | None = None) -> None:
        """Replace Q (augmented: plant states then disturbances) and/or R."""
        self.ekf.set_noise(Q, R)

    @property
    def x(self) -> FloatArray:
        return self.ekf.x[:self.model.n0]

    @property
    def disturbance(self) -> FloatArray:
        return self.ekf.x_view()[self.model.n0:].copy()

    def x_view(self) -> FloatArray:
        return self.ekf.x_view()[:self.model.n0]

    def reset(self) -> None:
        self.ekf.reset()

    def predict(self, u: ArrayLike, theta: ArrayLike, dt: float) -> None:
        self.ekf.predict(u, theta, dt)

    def update(self, y: ArrayLike) -> bool:
        return bool(self.ekf.update(y))



@dataclass(frozen=True)
class DisturbanceSettings:
    """Disturbance states of the EKF (offset-free estimation), one per channel.

    Parameters
    ----------
    channels : tuple of int
        State indices the disturbances enter (TRMS: 1 and 3, the pitch and yaw
        accelerations; helicopter: 1, 3, 5).
    q : tuple of float
        Random-walk intensity of each disturbance (a spectral density like the EKF's
        ``Q``, (rad/s^2)^2 / (1/s)); larger follows a change faster and passes more
        encoder noise to the rates.
    p0 : tuple of float
        Initial variance of each disturbance.
    """

    channels: tuple[int, ...]
    q: tuple[float, ...]
    p0: tuple[float, ...]

    def __post_init__(self) -> None:
        nd = len(self.channels)
        if nd == 0:
            raise OffsetFreeError("disturbance.channels: expected at least one state index")
        for name in ("q", "p0"):
            vals = getattr(self, name)
            if len(vals) != nd:
                raise OffsetFreeError(f"disturbance.{name}: expected {nd} values, one per "
                                      f"channel {list(self.channels)}, got {len(vals)}")
            for j, v in enumerate(vals):
                if isinstance(v, bool) or not (isinstance(v, (int, float)) and v > 0
                                               and math.isfinite(v)):
                    raise OffsetFreeError(f"disturbance.{name}[{j}]: expected a positive "
                                          f"finite number, got {v!r}")

    @classmethod
    def from_mapping(cls, raw: Mapping[str, Any], channels: Sequence[int]
                     ) -> DisturbanceSettings:
        """From ``{"q": ..., "P0": ...}`` (a scalar or one value per channel)."""
        if not isinstance(raw, Mapping):
            raise OffsetFreeError(f"disturbance: expected a mapping, got {type(raw).__name__}")
        unknown = sorted(set(raw) - {"q", "P0"})
        if unknown:
            raise OffsetFreeError(f"disturbance: unknown key {unknown[0]!r}; expected 'q', "
                                  "'P0'")
        if "q" not in raw:
            raise OffsetFreeError("disturbance: missing key 'q' (the random-walk intensity)")
        ch = tuple(int(c) for c in channels)

        def vec(v: Any, name: str) -> tuple[float, ...]:
            vals = list(v) if isinstance(v, (list, tuple)) else [v] * len(ch)
            for j, x in enumerate(vals):
                if isinstance(x, bool) or not isinstance(x, (int, float)):
                    raise OffsetFreeError(f"disturbance.{name}[{j}]: expected a number, "
                                          f"got {x!r}")
            return tuple(float(x) for x in vals)

        return cls(ch, vec(raw["q"], "q"), vec(raw.get("P0", 1.0), "P0"))


def disturbance_observer(model: Any, measured: Sequence[int], settings: DisturbanceSettings,
                         Q: ArrayLike = 1.0 / 3.0, R: ArrayLike = 0.1 / 3.0,
                         P0: ArrayLike = 1.0, noise_time: str = "continuous"
                         ) -> DisturbanceObserver:
    """The EKF of A.4 over ``model`` augmented with the disturbances of ``settings``.

    ``Q`` and ``P0`` are the plant states' (scalar or ``(n,)``, as for
    :class:`~.ekf.ContinuousDiscreteEKF`); the disturbances get ``settings.q`` and
    ``settings.p0`` on the diagonal.
    """
    from .ekf import ContinuousDiscreteEKF

    dm = DisturbanceModel(model, settings.channels)
    n0 = dm.n0

    def diag(v: ArrayLike, extra: tuple[float, ...], name: str) -> FloatArray:
        a = np.asarray(v, dtype=float)
        if a.ndim == 0:
            a = np.full(n0, float(a))
        if a.shape != (n0,):
            raise OffsetFreeError(f"{name}: with disturbance states give a scalar or "
                                  f"{n0} values for the plant states, got shape {a.shape}")
        return np.concatenate([a, np.asarray(extra, dtype=float)])

    ekf = ContinuousDiscreteEKF(dm, measured, diag(Q, settings.q, "EKF Q"), R,
                                diag(P0, settings.p0, "EKF P0"), noise_time)
    return DisturbanceObserver(ekf, dm)


@dataclass(frozen=True)
class OffsetFreeSettings:
    """The option of the new scheme: disturbance states, integral action, start-up settings.

    From a scenario's ``offset_free`` mapping::

        offset_free:
          disturbance: {q: 100.0}                 # EKF disturbance states (P0 optional)
          integral: {ki: {pitch: 20, yaw: 3}, separation: {...}, limit: {...}}
          start: nominal                          # dynamic extension (heli) starts at the
                                                  # nominal model's hover thrust
          adaptation_gain: 10.0                   # this scheme's first-level Gamma = g I
          sigma_min: 0.3                          # this scheme's damping of a singular pivot

    ``start`` and ``adaptation_gain`` address the helicopter's transients, not an
    offset (``docs/control.md``: its elevation overshoot is the start of the extension at
    the initial estimate's hover thrust, 4.79 V against the rig's 3.82 V, and the lag of
    the first level, Gamma = I, on the rising edge):

    * ``start: nominal``: :meth:`DynamicExtensionController.prepare` receives the nominal
      theta (the one the EKF of A.4 runs at) instead of the initial combined estimate,
      so ``z1(0)`` is the nominal hover thrust. The thesis's argument (6.10-6.13) holds
      for any initial state of the extension; this only changes the initial error.
    * ``adaptation_gain``: the first-level law (3.9)/(6.16) with ``Gamma = g I``; its
      Lyapunov argument (``V = e'e/2 + (theta - theta_i)' Gamma^-1 (theta - theta_i)/2``)
      holds for every ``g > 0``; a larger ``g`` shrinks the parameter transient that
      drives the tracking error through certainty equivalence (5.15).
    * ``sigma_min``: the controller's ``sigma_min``, below which a pivot of the decoupling
      matrix (5.8) is inverted damped, ``u = a r / (a^2 + sigma^2)`` instead of ``r / a``
      (the TRMS's square and sine pitch, whose negative half drives the main rotor to
      the thrust vertex where ``A11 = th14 (2 th1 x5 + th2 - ...)`` vanishes; with the
      thesis's 1e-3 the law there is ``r / a`` with ``|a| -> 0`` and its sign flipping,
      a bang-bang chatter between the voltage limits that the cross reaction carries
      into the yaw, ``docs/control.md``). The damped inverse is bounded,
      ``|u| <= |r| / (2 sigma)``, continuous through ``a = 0`` and of the sign of the exact
      one; where ``|a| >= sigma`` the law is (5.14) unchanged. The thesis's stability
      argument presumes a nonsingular ``A`` and does not cover the singular set with
      either value; there the input is a bounded, continuous feedback.
    """

    disturbance: DisturbanceSettings | None = None
    integral: IntegralSettings | None = None
    start: str = "estimate"
    adaptation_gain: float | None = None
    sigma_min: float | None = None

    @classmethod
    def from_mapping(cls, raw: Mapping[str, Any], outputs: Sequence[str],
                     channels: Sequence[int]) -> OffsetFreeSettings:
        """Validated settings; errors name the key (``disturbance.q``, ``integral.ki.yaw``)."""
        keys = {"disturbance", "integral", "start", "adaptation_gain", "sigma_min"}
        if not isinstance(raw, Mapping) or not raw:
            raise OffsetFreeError("expected a mapping with 'disturbance', 'integral', "
                                  "'start' and/or 'adaptation_gain'")
        unknown = sorted(set(raw) - keys)
        if unknown:
            raise OffsetFreeError(f"unknown key {unknown[0]!r}; expected one of "
                                  f"{sorted(keys)}")
        dist = integ = None
        if raw.get("disturbance") is not None:
            if not channels:
                raise OffsetFreeError("disturbance: this plant declares no disturbance states")
            dist = DisturbanceSettings.from_mapping(raw["disturbance"], channels)
        if raw.get("integral") is not None:
            try:
                integ = IntegralSettings.from_mapping(raw["integral"], outputs)
            except OffsetFreeError as exc:
                raise OffsetFreeError(f"integral.{exc}") from None
        start = raw.get("start", "estimate")
        if start not in ("estimate", "nominal"):
            raise OffsetFreeError(f"start: expected 'estimate' or 'nominal', got {start!r}")
        pos = {}
        for key in ("adaptation_gain", "sigma_min"):
            v = raw.get(key)
            if v is not None:
                if isinstance(v, bool) or not isinstance(v, (int, float)) \
                        or not (v > 0 and math.isfinite(v)):
                    raise OffsetFreeError(f"{key}: expected a positive finite number, "
                                          f"got {v!r}")
                v = float(v)
            pos[key] = v
        if dist is None and integ is None and start == "estimate" \
                and all(v is None for v in pos.values()):
            raise OffsetFreeError("expected 'disturbance', 'integral', 'start: nominal', "
                                  "'adaptation_gain' and/or 'sigma_min'")
        return cls(dist, integ, start, pos["adaptation_gain"], pos["sigma_min"])


def start_at(controller: Any, theta: ArrayLike) -> Any:
    """Make ``controller.prepare`` start at parameter ``theta`` whatever estimate it gets.

    For a controller with state (the helicopter's dynamic extension, whose ``prepare``
    sets ``z1(0)`` to the hover thrust of the theta it is handed): ``start: nominal`` of
    :class:`OffsetFreeSettings`. The controller keeps its type (the compiled loop and
    the nodes take it as it is); a controller without ``prepare`` is returned unchanged.
    """
    base = getattr(controller, "prepare", None)
    if base is None:
        return controller
    th = np.array(theta, dtype=float)

    def prepare(_theta: FloatArray, x: FloatArray) -> None:
        base(th.copy(), x)

    controller.prepare = prepare
    return controller
