"""Quanser 3-DOF laboratory helicopter: physics from Table 6.1 (thesis ch. 6).

States ``x = [elevation, its rate, pitch, its rate, travel, its rate]`` (rad, rad/s);
inputs ``u = [u1, u2] = [Vf + Vb, Vf - Vb]`` in volts, each motor voltage limited.

Written from the torque balances about the three axes with the geometry of
Table 6.1, not from the regressor form (6.19) that the controller uses
(``mmtla_control.plants.heli``); a test holds the two against each other.
Corrections (``../shared/notes/plants.md``): ``J_elevation = 0.86`` kg m^2 (not
0.086) and the pitch gravity term carries ``(Mf - Mb)`` (not ``Mf + Mb``).

Fidelity ``thesis`` is exactly (6.19); ``lab`` adds a first-order motor lag on
each motor voltage, encoder quantization (4096 counts per revolution for
elevation and pitch, 8192 for travel), seeded noise, joint stops on elevation
and pitch, and a one-sample actuation delay.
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

__all__ = ["FIDELITIES", "HeliParams", "HeliPlant", "heli_rhs"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HeliParams:
    """Physical constants of Table 6.1 (SI units), with the corrected J_elevation."""

    J_e: float = 0.86
    J_p: float = 0.044
    J_t: float = 0.82
    eta_e: float = 0.001
    eta_p: float = 0.001
    eta_t: float = 0.005
    La: float = 0.62
    Lc: float = 0.44
    Ld: float = 0.05
    Le: float = 0.02
    Lh: float = 0.177
    Mf: float = 0.69
    Mb: float = 0.69
    Mc: float = 1.67
    Km: float = 0.5
    g: float = 9.81

    def __post_init__(self) -> None:
        check_constants(self, "helicopter", ("J_e", "J_p", "J_t", "La", "Lc", "Lh"))

    @property
    def theta(self) -> FloatArray:
        """The ten parameters of (6.20), with th5 from (Mf - Mb)."""
        ta = (self.Ld + self.Le) / self.La
        tc = self.Ld / self.Lc
        th = self.Le / self.Lh
        m = self.Mf + self.Mb
        return np.array([
            (-m * self.g * self.La + self.Mc * self.g * self.Lc) / self.J_e,
            -(m * self.g * self.La * ta + self.Mc * self.g * self.Lc * tc) / self.J_e,
            -self.eta_e / self.J_e,
            self.Km * self.La / self.J_e,
            -(self.Mf - self.Mb) * self.g * self.Lh / self.J_p,
            -m * self.g * self.Lh * th / self.J_p,
            -self.eta_p / self.J_p,
            self.Km * self.Lh / self.J_p,
            -self.eta_t / self.J_t,
            -self.Km * self.La / self.J_t,
        ])

    def scaled(self, factors: dict[str, float]) -> HeliParams:
        """A copy with some constants multiplied (a load change, a rotor gain loss)."""
        return scaled_constants(self, factors, "helicopter")


_PACKED = ("J_e", "J_p", "J_t", "eta_e", "eta_p", "eta_t", "La", "Lc", "Ld", "Le", "Lh",
           "Mf", "Mb", "Mc", "Km", "g")


def _packed(par: HeliParams) -> FloatArray:
    """The constants of ``par`` as a vector in the order of :data:`_PACKED`."""
    return np.array([float(getattr(par, k)) for k in _PACKED])


def heli_rhs(x: FloatArray, vf: float, vb: float, par: HeliParams) -> FloatArray:
    """Torque balances about elevation, pitch and travel for motor voltages Vf, Vb."""
    return _rhs(np.asarray(x, dtype=float).reshape(6), float(vf), float(vb), _packed(par))


@njit(cache=True)
def _rhs(x, vf, vb, c):  # pragma: no cover - compiled
    """The torque balances (the equations are in :func:`_rhs_into`)."""
    out = np.empty(6)
    _rhs_into(x, vf, vb, c, out)
    return out


@njit(cache=True)
def _rk4(x, vf, vb, c, h):  # pragma: no cover - compiled
    """One classical RK4 step of :func:`_rhs` (the stages are in :func:`_rk4_into`)."""
    out = x.copy()
    _rk4_into(out, vf, vb, c, h, np.empty((5, 6)))
    return out


@njit(cache=True)
def _rhs_into(x, vf, vb, c, out):  # pragma: no cover - compiled
    """Torque balances about elevation, pitch and travel into ``out`` (6), allocation-free."""
    J_e, J_p, J_t, eta_e, eta_p, eta_t, La, Lc, Ld, Le, Lh, Mf, Mb, Mc, Km, g = c[0:16]
    e, de, p, dp, dt_ = x[0], x[1], x[2], x[3], x[5]
    thrust = Km * (vf + vb)  # total rotor force, N
    m = Mf + Mb
    # elevation: rotor arm La (offset Ld + Le below the axis), counterweight arm Lc (offset Ld)
    tau_e = (La * thrust * math.cos(p)
             - m * g * La * (math.cos(e) + (Ld + Le) / La * math.sin(e))
             + Mc * g * Lc * (math.cos(e) - Ld / Lc * math.sin(e))
             - eta_e * de)
    # pitch: differential thrust on arms Lh; front/back masses offset Le below the pitch axis
    tau_p = Lh * Km * (vf - vb) - (Mf - Mb) * g * Lh * math.cos(p) - m * g * Le * math.sin(p) \
        - eta_p * dp
    # travel: the horizontal component of the tilted thrust on the arm La
    tau_t = -La * thrust * math.sin(p) - eta_t * dt_
    out[0], out[1], out[2], out[3] = de, tau_e / J_e, dp, tau_p / J_p
    out[4], out[5] = dt_, tau_t / J_t


@njit(cache=True)
def _rk4_into(x, vf, vb, c, h, w):  # pragma: no cover - compiled
    """One classical RK4 step of :func:`_rhs_into`, in place on ``x`` (6).

    ``w`` is (5, >= 6) work: the four stages and the stage input.
    """
    k1, k2, k3, k4, xs = w[0], w[1], w[2], w[3], w[4]
    _rhs_into(x, vf, vb, c, k1)
    for i in range(6):
        xs[i] = x[i] + 0.5 * h * k1[i]
    _rhs_into(xs, vf, vb, c, k2)
    for i in range(6):
        xs[i] = x[i] + 0.5 * h * k2[i]
    _rhs_into(xs, vf, vb, c, k3)
    for i in range(6):
        xs[i] = x[i] + h * k3[i]
    _rhs_into(xs, vf, vb, c, k4)
    c6 = h / 6.0
    for i in range(6):
        x[i] = x[i] + c6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@dataclass
class HeliPlant(SimulatedRig):
    """A simulated 3-DOF helicopter rig (see module docstring)."""

    params: HeliParams = field(default_factory=HeliParams)
    fidelity: str = "thesis"
    changes: list[tuple[float, dict[str, float]]] = field(default_factory=list)
    v_max: float = 24.0
    motor_tau: float = 0.05
    counts_per_rev: tuple[int, int, int] = (4096, 4096, 8192)
    noise_std: float = 5e-4
    elevation_limits: tuple[float, float] = (-0.6, 0.6)
    pitch_limits: tuple[float, float] = (-1.0, 1.0)
    seed: int = 0
    x0: Any = None
    substeps: int = 1

    _pack = staticmethod(_packed)

    def __post_init__(self) -> None:
        self._check_fidelity()
        if self.v_max <= 0 or self.motor_tau <= 0 or self.noise_std < 0:
            raise ValueError("need v_max > 0, motor_tau > 0, noise_std >= 0")
        self.changes = sorted(self.changes, key=lambda c: c[0])
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(6) if self.x0 is None else np.asarray(self.x0, dtype=float).copy()
        self._reset_constants()
        self.motor = np.zeros(2)  # lagged (Vf, Vb), lab only

    @property
    def state(self) -> FloatArray:
        return self.x.copy()

    @property
    def theta(self) -> FloatArray:
        return self.current.theta

    def motor_voltages(self, u: FloatArray) -> tuple[float, float]:
        """(Vf, Vb) for ``u = [Vf + Vb, Vf - Vb]``, each limited to +-v_max."""
        vf = min(max(0.5 * (u[0] + u[1]), -self.v_max), self.v_max)
        vb = min(max(0.5 * (u[0] - u[1]), -self.v_max), self.v_max)
        return vf, vb

    def step(self, u: FloatArray, dt: float) -> None:
        c = self._constants_now()
        uu = np.asarray(u, dtype=float).reshape(2)
        if self.lab:
            uu, self._pending = self._pending, uu
        vf, vb = self.motor_voltages(uu)
        h = dt / self.substeps
        x = self.x
        for _ in range(self.substeps):
            if self.lab:  # first-order motor lag, exact for the held command
                a = math.exp(-h / self.motor_tau)
                self.motor = a * self.motor + (1 - a) * np.array([vf, vb])
                mf, mb = float(self.motor[0]), float(self.motor[1])
            else:
                mf, mb = vf, vb
            x = _rk4(x, mf, mb, c, h)
        if self.lab:
            for i, (lo, hi) in ((0, self.elevation_limits), (2, self.pitch_limits)):
                joint_stop(x, i, float(lo), float(hi))
        if not math.isfinite(float(x.sum())):
            raise FloatingPointError(f"helicopter state became non-finite at t = {self.t:.4f} s")
        self.x = x
        self.t += dt

    def measure(self) -> FloatArray:
        """Encoder angles ``[elevation, pitch, travel]``."""
        y = np.array([self.x[0], self.x[2], self.x[4]])
        if self.lab:
            y = encoder_readings(y, self.noise_std, self.rng, self.counts_per_rev)
        return y


@njit(cache=True)
def _compiled_step(s, u, c, opt, dt, w):  # pragma: no cover - compiled
    """:meth:`HeliPlant.step` on the packed state ``s = [x (6), pending u (2), motors (2)]``.

    ``opt`` is :func:`compiled_plant`'s options vector, ``w`` (6, >= 6) work.
    Returns False (``s[:6]`` then unchanged) when the new state is not finite.
    """
    lab = opt[0] != 0.0
    u0, u1 = u[0], u[1]
    if lab:  # delayed by one sample
        u0, u1 = s[6], s[7]
        s[6], s[7] = u[0], u[1]
    vmax = opt[1]
    vf = min(max(0.5 * (u0 + u1), -vmax), vmax)
    vb = min(max(0.5 * (u0 - u1), -vmax), vmax)
    sub = int(opt[11])
    h = dt / sub
    x = w[5]
    for i in range(6):
        x[i] = s[i]
    for _ in range(sub):
        if lab:  # first-order motor lag, exact for the held command
            a = math.exp(-h / opt[2])
            s[8] = a * s[8] + (1 - a) * vf
            s[9] = a * s[9] + (1 - a) * vb
            mf, mb = s[8], s[9]
        else:
            mf, mb = vf, vb
        _rk4_into(x, mf, mb, c, h, w)
    if lab:
        for i in (0, 2):
            joint_stop(x, i, opt[3 + i], opt[4 + i])
    acc = 0.0
    for i in range(6):
        acc += x[i]
    if not math.isfinite(acc):
        return False
    for i in range(6):
        s[i] = x[i]
    return True


@njit(cache=True)
def _compiled_measure(s, noise, opt, y):  # pragma: no cover - compiled
    """:meth:`HeliPlant.measure` into ``y`` with the pre-drawn standard normals ``noise``."""
    y[0], y[1], y[2] = s[0], s[2], s[4]
    if opt[0] != 0.0:
        for i in range(3):
            y[i] = encoder_reading(y[i], noise[i], opt[10], opt[7 + i])


def compiled_plant(plant: HeliPlant, steps: int) -> Any:
    """The rig for :func:`mmtla_control.core.compiled_loop.simulate_mimo_compiled`.

    As the TRMS's: the parameter changes applied in advance, the lab noise for
    ``steps`` measurements drawn now from the plant's generator.
    """
    from mmtla_control.core.compiled_loop import CompiledPlant, rig_segments

    rs = rig_segments(plant, steps, 3, _packed)
    segs = rs.segments
    lab = plant.lab
    q = 2.0 * math.pi / np.asarray(plant.counts_per_rev, dtype=float)
    opt = np.array([float(lab), plant.v_max, plant.motor_tau, *plant.elevation_limits,
                    *plant.pitch_limits, *q, plant.noise_std, plant.substeps], dtype=float)
    state = np.concatenate([plant.x, plant._pending, plant.motor]).astype(float)

    def finish(s: FloatArray, seg: int, t: float) -> None:
        plant.x = s[:6].copy()
        plant._pending = s[6:8].copy()
        plant.motor = s[8:10].copy()
        plant._resume_segment(segs, seg, t)

    def error(t: float, dt: float) -> Exception:
        return FloatingPointError(f"helicopter state became non-finite at t = {t:.4f} s")

    return CompiledPlant(
        _compiled_step, _compiled_measure, state, 6, 3, opt,
        rs.constants, rs.thetas, rs.change_times, rs.noise, finish, error)
