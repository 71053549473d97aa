"""Reference trajectories with their exact time derivatives.

The virtual input (eq. 3.7, 4.5) needs ``y_d, y_d', ..., y_d^(gamma)``; they are
computed in closed form, never by numerical differentiation. Every reference
has ``derivatives(t, order)`` returning an array of shape ``(order + 1,)`` for a
scalar ``t`` or ``(order + 1, len(t))`` for an array of times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Constant", "ExpRiseSine", "Reference", "Sine", "Step", "make_reference"]

FloatArray = NDArray[np.float64]


class Reference(Protocol):
    def derivatives(self, t: ArrayLike, order: int) -> FloatArray: ...

    @property
    def amplitude(self) -> float: ...


@dataclass(frozen=True)
class Constant:
    """``y_d = value``."""

    value: float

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


def make_reference(spec: dict[str, object]) -> Reference:
    """Build a reference from a scenario mapping (``type`` plus its fields)."""
    kind = spec.get("type")
    args = {k: v for k, v in spec.items() if k != "type"}
    table: dict[str, type] = {
        "constant": Constant, "step": Step, "sine": Sine, "exp_rise_sine": ExpRiseSine,
    }
    if kind not in table:
        raise ValueError(f"unknown reference type {kind!r}; expected one of {sorted(table)}")
    try:
        return table[str(kind)](**{k: float(v) for k, v in args.items()})  # type: ignore[arg-type]
    except TypeError as exc:
        raise ValueError(f"reference {kind!r}: {exc}") from None
