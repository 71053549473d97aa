"""Recovery after a detected jump (and from the start-up): faster tracking-error dynamics
for a short window.

An option of the single-input plants' schemes: after detections, of jump-aware MMTLA
(:mod:`.jump`); at the start, of any scheme (below). Where the
parameter enters the output's derivatives below the input's order, a jump kicks the
tracking error at once, whatever the estimate: case 3.1 (eq. 3.84, ``y' = cos x2 + x3 +
theta atan x1``) gives ``e'`` a step of ``-dtheta atan x1`` at the jump. Even a
controller handed the new theta at that instant then recovers at the speed of the
virtual input's gains (3.11), shared by every scheme: with the tracking-error poles at
-2 the kick ``D`` leaves ``e(t) = D t exp(-2 t)``, a peak of ``D / (2 e)`` 0.5 s later.
The detector (:class:`.jump.JumpAwareScheme`) knows when such a transient has begun;
this option uses that.

The law
-------
The linearizing law (3.12/3.60, 4.15/4.34) imposes on the tracking error
``e = y_d - y`` (exact linearization, estimate exact) the dynamics ``p(d/dt) e = 0``
with ``p(s) = s^g + c_g s^(g-1) + ... + c_1`` Hurwitz. For ``time`` seconds after each
detection (the sample of the alarm on), the gains are those of ``p_k(s) = k^g p(s / k)``,
``k = speed`` > 1::

    c_i' = k^(g - i + 1) c_i     (i = 1 .. g)

whose roots are ``k`` times those of ``p``: the error dynamics run ``k`` times faster
(the same shape on a time axis compressed by ``k``), so the peak of a kick's response
falls by ``k`` (``D / (2 k e)`` above) and it decays ``k`` times sooner. Afterwards the
gains are the scenario's again. Where no jump is detected the option does nothing but
the start-up window below, and without ``at_start`` nothing at all (the row is its
jump-aware row to the last digit).

Stability: both polynomials are Hurwitz (``p_k``'s roots are positive multiples of
``p``'s). On a finite horizon there are finitely many detections (at most one per
control period, and after each the detector holds off, ``holdoff``/``settle``); a
detection within an open window restarts it, so the loop switches finitely often
between two exponentially stable error systems. Over each interval the error stays
bounded (the mismatch term of certainty equivalence is the thesis's, bounded on the
re-seeded bank by Theorem 3.2), and from the end of the last window on the thesis's
argument applies unchanged. The cost is a larger input during the window (the gain
on ``e`` is ``k^g`` times the scenario's): the rows show it in ``tv`` and ``ce``, and the
law's ``u_limit`` still applies.

The start-up (``at_start``)
---------------------------
The start of a run is an event of the same kind, known without a detector: the plant
starts at rest while the reference already moves, so the tracking error starts with a
kick no estimate avoids (case 3.1: ``e'(0) = y_d'(0) - y'(0) = 6 pi - cos 0 = 17.85``
whatever theta; with theta known and the scenario's gains ``e(t) = 17.85 t exp(-2 t)``),
and the bank starts across
the box, as right after a re-seed. With ``at_start`` a window also opens at the run's
first period (``ceil(time / dt)`` periods from ``t = 0``), by the same law and the
same stability argument (one more switch). It needs no detector, so any single-input
scheme can have it: the switching baseline with the same start-up window is the row
that says what the window buys and what the estimation buys (``docs/jump_aware.md``).

The switching baseline has no detector, so it keeps the scenario's gains after a jump;
the known-theta comparison of ``scripts/probe_jumps.py --known`` can be given the same
window at the true jump times (``docs/jump_aware.md``), which separates what the
faster window buys from what the estimation buys.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Clock", "Detections", "RecoveryWindow", "RecoveryWindowController", "SingleInputLaw",
           "scaled_gains"]

FloatArray = NDArray[np.float64]


class SingleInputLaw(Protocol):
    """What the window needs of a single-input linearizing law (:mod:`.linearizing`)."""

    c: FloatArray
    info: Any

    def __call__(self, x: FloatArray, theta: FloatArray, yd: FloatArray) -> float: ...


class Clock(Protocol):
    """What a start-up window needs of a scheme (:class:`.loop.Scheme`): ``t``, the end
    of the current period once the scheme has observed it (s)."""

    t: float


class Detections(Clock, Protocol):
    """What the window after detections needs of a jump-aware scheme
    (:class:`.jump.JumpAwareScheme`): its clock and the sample times of the detections
    so far."""

    detection_times: list[float]


@dataclass(frozen=True)
class RecoveryWindow:
    """Settings of the recovery window (module docstring).

    Attributes
    ----------
    speed : float
        Factor ``k`` > 1 on the roots of the tracking-error polynomial during the window.
    time : float
        Length of the window after each detection (s), > 0; it lasts ``ceil(time / dt)``
        control periods, the period of the alarm first (at least one), or from the
        run's first period with ``at_start``.
    at_start : bool
        Also open a window at the run's first period (module docstring, "The
        start-up"); the only window of a scheme without a detector.
    """

    speed: float = 3.0
    time: float = 0.5
    at_start: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.at_start, bool):
            raise ValueError(f"recovery_window.at_start: expected true or false, got "
                             f"{self.at_start!r}")
        for key, what, ok in (("speed", "a finite number > 1", lambda v: v > 1.0),
                              ("time", "a finite number > 0 (s)", lambda v: v > 0.0)):
            v = getattr(self, key)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)
                                           and ok(v)):
                raise ValueError(f"recovery_window.{key}: expected {what}, got {v!r}")
            object.__setattr__(self, key, float(v))  # YAML's 3 is 3.0 in the rows

    @classmethod
    def from_mapping(cls, d: dict[str, Any] | None) -> RecoveryWindow:
        """Settings from a scheme's ``recovery_window`` mapping; unknown keys are refused."""
        if not isinstance(d, dict):
            raise ValueError(f"recovery_window: expected a mapping, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"recovery_window: unknown key {unknown[0]!r}; expected one of "
                             f"{sorted(known)}")
        return cls(**d)

    def as_dict(self) -> dict[str, Any]:
        """Plain mapping (for rows); ``at_start`` only where it is set, so a row without
        it reads as it did before the option existed."""
        d = asdict(self)
        if not self.at_start:
            del d["at_start"]
        return d


def scaled_gains(c: ArrayLike, k: float) -> FloatArray:
    """Gains ``[c_1 .. c_g]`` of ``k^g p(s / k)``: ``c_i k^(g - i + 1)``, roots times ``k``."""
    cc = np.asarray(c, dtype=float).reshape(-1)
    g = cc.size
    return cc * float(k) ** (g - np.arange(g))


class RecoveryWindowController:
    """A single-input linearizing controller with the recovery window (module docstring).

    Parameters
    ----------
    controller : LinearizingController or NonlinearLinearizingController
        The scenario's law; its gains ``c`` are swapped for the window's during a call.
    settings : RecoveryWindow
        Speed factor and window length.
    scheme : JumpAwareScheme or Scheme
        Its clock ``t`` and, if it has them, its ``detection_times`` (a jump-aware
        scheme, :class:`Detections`) open the windows; a scheme without detections
        (:class:`Clock`) has only the start-up window, so it needs ``at_start``.
    dt : float
        Control period (s).
    """

    def __init__(self, controller: SingleInputLaw, settings: RecoveryWindow,
                 scheme: Detections | Clock, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError("recovery_window: the control period must be > 0")
        self.controller = controller
        self.settings = settings
        self.scheme = scheme
        self.dt = float(dt)
        self.c0 = np.asarray(controller.c, dtype=float).copy()
        with np.errstate(over="ignore"):  # refused below, with the reason
            self.c_fast = scaled_gains(self.c0, settings.speed)
        if not np.all(np.isfinite(self.c_fast)):
            raise ValueError(f"recovery_window.speed: {settings.speed} overflows the "
                             f"window's gains ({self.c_fast.tolist()})")
        if not settings.at_start and not hasattr(scheme, "detection_times"):
            raise ValueError("recovery_window: a scheme without a jump detector opens "
                             "only the start-up window; set at_start: true")
        #: length of a window in control periods
        self.window_periods = max(1, math.ceil(settings.time / self.dt - 1e-9))
        #: control periods run with the window's gains (this run's: restarts with the
        #: scheme's clock)
        self.periods = 0
        self._t = -math.inf  # the period decided last (scheme.t)
        self._on = False

    @property
    def info(self) -> Any:
        """The wrapped law's counters (:class:`.linearizing.ControlInfo`)."""
        return self.controller.info

    def active(self) -> bool:
        """Whether the current period is one of the ``window_periods`` from the last
        opening's: the last detection's or, with ``at_start``, the run's first period
        (counted in whole periods, so a long run's clock rounding does not move the
        window's end)."""
        times: list[float] = getattr(self.scheme, "detection_times", [])
        if times:
            opened = times[-1]
        elif self.settings.at_start:
            opened = 0.0
        else:
            return False
        elapsed = round((self.scheme.t - self.dt - opened) / self.dt)
        return 0 <= elapsed < self.window_periods

    def __call__(self, x: FloatArray, theta: FloatArray, yd: FloatArray) -> float:
        """The law (3.12/3.60, 4.15/4.34) with the virtual input (3.11) at the window's
        gains in a window, at the scenario's otherwise."""
        t = self.scheme.t
        if t != self._t:  # the period's first call decides it (RK4 stages call again)
            if t < self._t:  # a new run
                self.periods = 0
            self._t = t
            self._on = self.active()
            self.periods += self._on
        if not self._on:
            return self.controller(x, theta, yd)
        inner = self.controller
        inner.c = self.c_fast
        try:
            return inner(x, theta, yd)
        finally:
            inner.c = self.c0
