"""Reference trajectories with their exact time derivatives.

The virtual input (eq. 3.7, 4.5) needs ``y_d, y_d', ..., y_d^(gamma)``; they are
computed in closed form, never by numerical differentiation. Every reference
has ``derivatives(t, order)`` returning an array of shape ``(order + 1,)`` for a
scalar ``t`` or ``(order + 1, len(t))`` for an array of times.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "REFERENCE_TYPES",
    "Constant",
    "ExpRiseSine",
    "FilteredSquare",
    "MultiReference",
    "Reference",
    "ReferenceSpecError",
    "Sine",
    "Step",
    "make_reference",
    "reference_fields",
    "reference_spec",
]

FloatArray = NDArray[np.float64]


class ReferenceSpecError(ValueError):
    """An invalid reference setting; ``field`` names the offending field (or None)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class Reference(Protocol):
    def derivatives(self, t: ArrayLike, order: int) -> FloatArray: ...

    @property
    def amplitude(self) -> float: ...


@dataclass(frozen=True)
class Constant:
    """``y_d = value``."""

    value: float

    def __post_init__(self) -> None:
        _check_fields(self)

    @property
    def amplitude(self) -> float:
        return abs(self.value)

    def derivatives(self, t: ArrayLike, order: int) -> FloatArray:
        tt = np.asarray(t, dtype=float)
        out = np.zeros((order + 1,) + tt.shape)
        out[0] = self.value
        return out


@dataclass(frozen=True)
class Step:
    """``y_d = initial`` before ``t0`` and ``value`` after (derivatives zero)."""

    value: float
    t0: float = 0.0
    initial: float = 0.0

    def __post_init__(self) -> None:
        _check_fields(self)

    @property
    def amplitude(self) -> float:
        return abs(self.value - self.initial)

    def derivatives(self, t: ArrayLike, order: int) -> FloatArray:
        tt = np.asarray(t, dtype=float)
        out = np.zeros((order + 1,) + tt.shape)
        out[0] = np.where(tt >= self.t0, self.value, self.initial)
        return out


@dataclass(frozen=True)
class Sine:
    """``y_d = offset + amplitude sin(omega t + phase)``."""

    amp: float
    omega: float
    phase: float = 0.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        _check_fields(self)

    @property
    def amplitude(self) -> float:
        return abs(self.amp) + abs(self.offset)

    def derivatives(self, t: ArrayLike, order: int) -> FloatArray:
        tt = np.asarray(t, dtype=float)
        arg = self.omega * tt + self.phase
        out = np.empty((order + 1,) + tt.shape)
        for k in range(order + 1):
            out[k] = self.amp * self.omega**k * np.sin(arg + 0.5 * math.pi * k)
        out[0] = out[0] + self.offset
        return out


@dataclass(frozen=True)
class ExpRiseSine:
    """``y_d = amplitude (1 - exp(-a t)) sin(omega t)`` (robot arm, Section 3.5 case 2).

    Derivatives by the Leibniz rule on the envelope and the sine.
    """

    amp: float
    a: float
    omega: float

    def __post_init__(self) -> None:
        _check_fields(self)

    @property
    def amplitude(self) -> float:
        return abs(self.amp)

    def derivatives(self, t: ArrayLike, order: int) -> FloatArray:
        tt = np.asarray(t, dtype=float)
        ex = np.exp(-self.a * tt)
        env = [1.0 - ex] + [-((-self.a) ** i) * ex for i in range(1, order + 1)]
        sin = [self.omega**k * np.sin(self.omega * tt + 0.5 * math.pi * k)
               for k in range(order + 1)]
        out = np.zeros((order + 1,) + tt.shape)
        for k in range(order + 1):
            for i in range(k + 1):
                out[k] = out[k] + math.comb(k, i) * env[i] * sin[k - i]
        return self.amp * out


def _check_fields(ref: Any, positive: tuple[str, ...] = ()) -> None:
    """Every field finite, the named ones > 0; else ``ValueError`` naming the field."""
    for f in dataclasses.fields(ref):
        v = getattr(ref, f.name)
        if not math.isfinite(v):
            raise ReferenceSpecError(f"{f.name} must be finite, got {v!r}", f.name)
        if f.name in positive and not v > 0.0:
            raise ReferenceSpecError(f"{f.name} must be > 0, got {v!r}", f.name)


def make_reference(spec: dict[str, object]) -> Reference:
    """Build a reference from a scenario mapping (``type`` plus its fields).

    Raises :class:`ReferenceSpecError` (a ``ValueError``) with the reason, and the field
    where there is one, for an unknown type, a missing, unknown, non-numeric or
    non-finite field, or a period or filter bandwidth that is not > 0.
    """
    kind = spec.get("type")
    args = {k: v for k, v in spec.items() if k != "type"}
    if kind not in REFERENCE_TYPES:
        raise ReferenceSpecError(f"unknown reference type {kind!r}; expected one of "
                             f"{sorted(REFERENCE_TYPES)}")
    cls = REFERENCE_TYPES[str(kind)]
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(args) - set(known))
    if unknown:
        raise ReferenceSpecError(f"reference {kind!r}: unknown field(s) {unknown}; its fields "
                             f"are {known}", unknown[0])
    values: dict[str, float] = {}
    for k, v in args.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ReferenceSpecError(f"reference {kind!r}: {k} must be a number, got {v!r}", k)
        values[k] = float(v)
    try:
        return cls(**values)  # type: ignore[no-any-return]
    except TypeError as exc:  # a required field missing
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in values
                   and f.default is dataclasses.MISSING]
        why = f"missing field(s) {missing}" if missing else str(exc)
        raise ReferenceSpecError(f"reference {kind!r}: {why}", (missing or [None])[0]) from None
    except ReferenceSpecError as exc:
        raise ReferenceSpecError(f"reference {kind!r}: {exc}", exc.field) from None


def reference_fields(kind: str) -> dict[str, float | None]:
    """The fields of a reference type with their defaults (None: required)."""
    if kind not in REFERENCE_TYPES:
        raise ValueError(f"unknown reference type {kind!r}; expected one of "
                         f"{sorted(REFERENCE_TYPES)}")
    return {f.name: (None if f.default is dataclasses.MISSING else float(f.default))
            for f in dataclasses.fields(REFERENCE_TYPES[kind])}


def reference_spec(ref: Any) -> dict[str, Any]:
    """The scenario mapping of a reference: ``make_reference(reference_spec(r)) == r``."""
    kind = {cls: name for name, cls in REFERENCE_TYPES.items()}[type(ref)]
    return {"type": kind, **dataclasses.asdict(ref)}


#: w * tau past which the filter's step response is 1 in double precision
#: (exp(-80) * 80^3 / 6 ~ 2e-30).
_SETTLED = 80.0


@dataclass(frozen=True)
class FilteredSquare:
    """Square wave through the smoothing filter ``omega^4 / (s + omega)^4``.

    The wave is ``offset + amplitude`` for the first half of each ``period`` and
    ``offset - amplitude`` for the second, starting from ``offset`` at t < 0 (so
    the first edge, at t = 0, is a step of ``amplitude``). The filter's output and
    its first three derivatives are continuous (relative degree 4), which is what
    a relative-degree-3 loop needs; they are exact sums of the filter's step
    response ``s(tau) = 1 - exp(-w tau) (1 + w tau + (w tau)^2/2 + (w tau)^3/6)``
    over the past edges.
    """

    amp: float
    period: float
    omega: float = 2.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        _check_fields(self, positive=("period", "omega"))

    @property
    def amplitude(self) -> float:
        return abs(self.amp) + abs(self.offset)

    def derivatives(self, t: ArrayLike, order: int) -> FloatArray:
        if order > 4:
            raise ValueError("the smoothed square provides derivatives up to order 4")
        if order == 4:
            # The filter is its own reference model: y^(4) = w^4 (u_M - y) - 4 w^3 y^(3)
            # - 6 w^2 y^(2) - 4 w y^(1), with u_M the square wave itself.
            d = self.derivatives(t, 3)
            w = self.omega
            tt = np.asarray(t, dtype=float)
            phase = np.mod(tt, self.period) < 0.5 * self.period
            uM = self.offset + np.where(tt >= 0.0, np.where(phase, self.amp, -self.amp), 0.0)
            d4 = w**4 * (uM - d[0]) - 4 * w**3 * d[3] - 6 * w**2 * d[2] - 4 * w * d[1]
            return np.concatenate([d, d4[None]], axis=0)
        tt = np.asarray(t, dtype=float)
        w = self.omega
        out = np.zeros((order + 1,) + tt.shape)
        out[0] = self.offset
        tmax = float(np.max(tt)) if tt.size else 0.0
        tmin = float(np.min(tt)) if tt.size else 0.0
        half = 0.5 * self.period
        # Edges more than _SETTLED / omega before every t have settled: step response 1
        # and derivatives 0 to far below double precision; together they contribute the
        # wave's level after the last of them (the cost stays bounded on long runs).
        k = 0
        last_settled = math.floor((tmin - _SETTLED / w) / half)
        if last_settled >= 0:
            out[0] = out[0] + (self.amp if last_settled % 2 == 0 else -self.amp)
            k = last_settled + 1
        while k * half <= tmax:
            t_edge = k * half
            jump = self.amp if k == 0 else (-2.0 * self.amp if k % 2 else 2.0 * self.amp)
            tau = np.maximum(tt - t_edge, 0.0)
            on = tt >= t_edge
            wt = w * tau
            ex = np.exp(-wt)
            resp = [1.0 - ex * (1.0 + wt + wt**2 / 2.0 + wt**3 / 6.0),
                    w * ex * wt**3 / 6.0,
                    w**2 * ex * (3.0 * wt**2 - wt**3) / 6.0,
                    w**3 * ex * (6.0 * wt - 6.0 * wt**2 + wt**3) / 6.0]
            for d in range(order + 1):
                out[d] = out[d] + np.where(on, jump * resp[d], 0.0)
            k += 1
        return out


#: Scenario ``type`` -> reference class.
REFERENCE_TYPES: dict[str, type] = {
    "constant": Constant, "step": Step, "sine": Sine, "exp_rise_sine": ExpRiseSine,
    "square": FilteredSquare,
}


@dataclass(frozen=True)
class MultiReference:
    """One reference per output; ``derivatives`` has shape (m, order + 1, ...)."""

    refs: tuple[Any, ...]

    def derivatives(self, t: ArrayLike, order: int) -> FloatArray:
        # np.array of the equal-shaped arrays: what np.stack gives, in a third of the
        # time (the controller calls this every control step)
        return np.array([r.derivatives(t, order) for r in self.refs])
