"""Twin Rotor MIMO System: physics from Table 5.1 and the momentum equations (A.6).

States ``x = [pitch, pitch rate, yaw, yaw rate, main-rotor momentum, tail-rotor
momentum]`` (rad, rad/s, rad, rad/s, and the two momenta in the thesis's
normalized units); inputs ``u = [u_v, u_h]`` in volts.

Written from the physical momentum equations (A.6.1)-(A.6.5), not from the
regressor form the controller uses (``mmtla_control.plants.trms``); a test holds
the two against each other.

Corrections (``../shared/notes/plants.md``): the friction term acts through
``sin(2 x1)`` (the pitch), not ``sin(2 x2)``; the cross-reaction sign follows
(5.51)/(A.6.6) by default (``cross_sign="thesis"``), the literal reading of
(A.6.3) is ``cross_sign="momentum"``.

Fidelity levels:

* ``thesis`` -- exactly the structure the controller assumes: the cross
  reaction is its high-frequency gain ``T0/Tp = 1.75`` times ``M1``.
* ``lab`` -- what a real rig adds: the cross-reaction lead-lag
  ``k_c (T0 s + 1)/(Tp s + 1)`` kept as a seventh state, voltage saturation,
  encoder quantization, seeded measurement noise, a one-sample actuation delay
  and pitch stops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from mmtla_control.simulators.rig import (
    FIDELITIES,
    SimulatedRig,
    check_constants,
    encoder_reading,
    encoder_readings,
    joint_stop,
    scaled_constants,
)

__all__ = ["FIDELITIES", "TRMSParams", "TRMSPlant", "trms_rhs"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TRMSParams:
    """Physical constants of Table 5.1 (SI units)."""

    l1: float = 0.068
    l2: float = 0.02
    a1: float = 0.0135
    b1: float = 0.0294
    a2: float = 0.02
    b2: float = 0.09
    Mg: float = 0.32
    B1v: float = 0.006
    B1h: float = 0.1
    kgy: float = 0.0155
    km: float = 1.1
    kt: float = 0.8
    T11: float = 1.1
    T10: float = 1.0
    T21: float = 1.0
    T20: float = 1.0
    Tp: float = 2.0
    T0: float = 3.5
    kc: float = -0.2
    fric: float = 0.0326
    cross_sign: str = "thesis"

    def __post_init__(self) -> None:
        if self.cross_sign not in ("thesis", "momentum"):
            raise ValueError("cross_sign must be 'thesis' or 'momentum'")
        check_constants(self, "TRMS", ("l1", "l2", "T11", "T21", "Tp"))

    @property
    def theta(self) -> FloatArray:
        """The 16 parameters of (5.52) (with the cross-reaction sign of (5.51))."""
        hf = self.T0 / self.Tp
        s = 1.0 if self.cross_sign == "thesis" else -1.0
        return np.array([
            self.a1 / self.l1, self.b1 / self.l1, self.Mg / self.l1, self.B1v / self.l1,
            self.fric / (2.0 * self.l1), self.kgy * self.a1 / self.l1,
            self.kgy * self.b1 / self.l1, self.a2 / self.l2, self.b2 / self.l2,
            self.B1h / self.l2, -s * hf * self.kc * self.a1 / self.l2,
            -s * hf * self.kc * self.b1 / self.l2, self.T10 / self.T11, self.km / self.T11,
            self.T20 / self.T21, self.kt / self.T21,
        ])

    def scaled(self, factors: dict[str, float]) -> TRMSParams:
        """A copy with some constants multiplied (a load change, a rotor gain loss)."""
        return scaled_constants(self, factors, "TRMS", fixed=("cross_sign",))


#: Order of the constants in the packed vector the compiled right-hand side reads.
_PACKED = ("a1", "b1", "a2", "b2", "Mg", "B1v", "fric", "kgy", "l1", "T0", "Tp", "kc",
           "B1h", "l2", "km", "T10", "T11", "kt", "T20", "T21")


def _packed(par: TRMSParams) -> FloatArray:
    """The constants of ``par`` as a vector (order :data:`_PACKED`) plus the cross sign."""
    sign = 1.0 if par.cross_sign == "thesis" else -1.0
    return np.array([float(getattr(par, k)) for k in _PACKED] + [sign])


def trms_rhs(x: FloatArray, u: FloatArray, par: TRMSParams, lead_lag: bool = False) -> FloatArray:
    """Right-hand side of the momentum equations (see :func:`_rhs`)."""
    n = 7 if lead_lag else 6
    return _rhs(np.asarray(x, dtype=float).reshape(n), np.asarray(u, dtype=float).reshape(2),
                _packed(par), lead_lag)


@njit(cache=True)
def _rhs(x, u, c, lead_lag):  # pragma: no cover - compiled
    """Right-hand side of the momentum equations (A.6.1)-(A.6.5).

    ``x`` has 6 states, or 7 with ``lead_lag`` (the low-pass state ``z`` of the
    cross reaction, ``Tp z' = M1 - z``, so that ``M_R = k_c (T0/Tp M1 + (1 - T0/Tp) z)``).
    ``c`` holds the constants in the order of :data:`_PACKED`, then the cross sign.
    """
    a1, b1, a2, b2, Mg, B1v, fric, kgy, l1, T0, Tp, kc = c[0:12]
    B1h, l2, km, T10, T11, kt, T20, T21, sign = c[12:21]
    av, dav, dah, s1, s2 = x[0], x[1], x[3], x[4], x[5]
    M1 = a1 * s1 * s1 + b1 * s1  # main-rotor static characteristic (A.6.1)
    M2 = a2 * s2 * s2 + b2 * s2
    M_fg = Mg * math.sin(av)
    M_b = B1v * dav - 0.5 * fric * math.sin(2.0 * av) * dah * dah
    M_g = kgy * M1 * dah * math.cos(av)
    hf = T0 / Tp
    out = np.empty(x.size)
    if lead_lag:
        M_R = kc * (hf * M1 + (1.0 - hf) * x[6])
        out[6] = (M1 - x[6]) / Tp
    else:
        M_R = kc * hf * M1
    out[0] = dav
    out[1] = (M1 - M_fg - M_b - M_g) / l1
    out[2] = dah
    # (5.51)/(A.6.6) carry -th11 x5^2 - th12 x5 = +1.75 kc M1 / l2.
    out[3] = (M2 - B1h * dah + sign * M_R) / l2
    out[4] = (km * u[0] - T10 * s1) / T11
    out[5] = (kt * u[1] - T20 * s2) / T21
    return out


@njit(cache=True)
def _integrate(x, u, c, lead_lag, h, substeps):  # pragma: no cover - compiled
    """``substeps`` classical RK4 steps of :func:`_rhs` with ``u`` held."""
    for _ in range(substeps):
        k1 = _rhs(x, u, c, lead_lag)
        k2 = _rhs(x + 0.5 * h * k1, u, c, lead_lag)
        k3 = _rhs(x + 0.5 * h * k2, u, c, lead_lag)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + _rhs(x + h * k3, u, c, lead_lag))
    return x


@dataclass
class TRMSPlant(SimulatedRig):
    """A simulated TRMS rig: integrates the physics, applies the lab effects.

    Parameters
    ----------
    params : TRMSParams
        Physical constants at t = 0.
    fidelity : {"thesis", "lab"}
    changes : list of (t, {name: factor})
        Multiplicative changes of the constants at given times.
    u_max : float
        Voltage limit of both inputs (lab fidelity; the controller also limits).
    counts_per_rev : int
        Encoder resolution (lab).
    noise_std : float
        Standard deviation of the angle measurement noise in rad (lab).
    pitch_limits : (float, float)
        Mechanical stops of the pitch angle in rad (lab).
    seed : int
        Seed of the measurement noise.
    """

    params: TRMSParams = field(default_factory=TRMSParams)
    fidelity: str = "thesis"
    changes: list[tuple[float, dict[str, float]]] = field(default_factory=list)
    u_max: float = 2.5
    counts_per_rev: int = 4096
    noise_std: float = 5e-4
    pitch_limits: tuple[float, float] = (-1.0, 1.0)
    seed: int = 0
    x0: Any = None
    substeps: int = 1

    _pack = staticmethod(_packed)

    def __post_init__(self) -> None:
        self._check_fidelity()
        if self.counts_per_rev < 1 or self.u_max <= 0 or self.noise_std < 0:
            raise ValueError("need counts_per_rev >= 1, u_max > 0, noise_std >= 0")
        self.changes = sorted(self.changes, key=lambda c: c[0])
        self.reset()

    def reset(self) -> None:
        n = 7 if self.lab else 6
        x = np.zeros(n)
        if self.x0 is not None:
            x[:6] = np.asarray(self.x0, dtype=float)
        self.x = x
        self._reset_constants()

    @property
    def state(self) -> FloatArray:
        """The six states of (5.51) (true values, for scoring the observer)."""
        return self.x[:6].copy()

    @property
    def theta(self) -> FloatArray:
        """The true 16-parameter vector at the current time."""
        return self.current.theta

    def step(self, u: FloatArray, dt: float) -> None:
        """Hold ``u`` for ``dt`` (lab: saturated and delayed by one sample)."""
        c = self._constants_now()
        uu = np.asarray(u, dtype=float).reshape(2)
        if self.lab:
            uu = np.clip(uu, -self.u_max, self.u_max)
            uu, self._pending = self._pending, uu
        x = _integrate(self.x, uu, c, self.lab, dt / self.substeps, self.substeps)
        if self.lab:
            joint_stop(x, 0, float(self.pitch_limits[0]), float(self.pitch_limits[1]))
        if not math.isfinite(float(x.sum())):
            raise FloatingPointError(f"TRMS state became non-finite at t = {self.t + dt:.4f} s")
        self.x = x
        self.t += dt

    def measure(self) -> FloatArray:
        """Encoder angles ``[pitch, yaw]`` (lab: noise, then quantization)."""
        y = np.array([self.x[0], self.x[2]])
        if self.lab:
            y = encoder_readings(y, self.noise_std, self.rng, self.counts_per_rev)
        return y


@njit(cache=True)
def _compiled_step(s, u, c, opt, dt, w):  # pragma: no cover - compiled
    """:meth:`TRMSPlant.step` on the packed state ``s = [x (6, or 7 in lab), pending u (2)]``.

    ``opt`` is :func:`compiled_plant`'s options vector; the work ``w`` of the
    loop's plant-step signature is not used. Returns False (``s`` then
    holds the new pending input only) when the new state is not finite.
    """
    lab = opt[0] != 0.0
    nx = 7 if lab else 6
    uu = np.empty(2)
    if lab:  # saturated, then delayed by one sample
        umax = opt[1]
        for i in range(2):
            uu[i] = s[nx + i]
            s[nx + i] = min(max(u[i], -umax), umax)
    else:
        uu[0], uu[1] = u[0], u[1]
    sub = int(opt[6])
    x = _integrate(s[:nx].copy(), uu, c, lab, dt / sub, sub)
    if lab:
        joint_stop(x, 0, opt[2], opt[3])
    acc = 0.0
    for v in x:
        acc += v
    if not math.isfinite(acc):
        return False
    s[:nx] = x
    return True


@njit(cache=True)
def _compiled_measure(s, noise, opt, y):  # pragma: no cover - compiled
    """:meth:`TRMSPlant.measure` into ``y`` with the pre-drawn standard normals ``noise``."""
    y[0], y[1] = s[0], s[2]
    if opt[0] != 0.0:
        for i in range(2):
            y[i] = encoder_reading(y[i], noise[i], opt[5], opt[4])


def compiled_plant(plant: TRMSPlant, steps: int) -> Any:
    """The rig for :func:`mmtla_control.core.compiled_loop.simulate_mimo_compiled`.

    Reads ``plant`` as :meth:`TRMSPlant.reset` left it; the parameter changes are
    applied in advance (each segment's packed constants and true theta) and the lab
    fidelity's noise for ``steps`` measurements is drawn now from the plant's
    generator, as ``steps`` calls of :meth:`measure` would draw it.
    """
    from mmtla_control.core.compiled_loop import CompiledPlant, rig_segments

    rs = rig_segments(plant, steps, 2, _packed)
    segs = rs.segments
    lab = plant.lab
    lo, hi = plant.pitch_limits
    opt = np.array([float(lab), plant.u_max, lo, hi, 2.0 * math.pi / plant.counts_per_rev,
                    plant.noise_std, plant.substeps], dtype=float)
    nx = plant.x.size
    state = np.concatenate([plant.x, plant._pending]).astype(float)

    def finish(s: FloatArray, seg: int, t: float) -> None:
        plant.x = s[:nx].copy()
        plant._pending = s[nx:nx + 2].copy()
        plant._resume_segment(segs, seg, t)

    def error(t: float, dt: float) -> Exception:
        return FloatingPointError(f"TRMS state became non-finite at t = {t + dt:.4f} s")

    return CompiledPlant(
        _compiled_step, _compiled_measure, state, 6, 2, opt,
        rs.constants, rs.thetas, rs.change_times, rs.noise, finish, error)
