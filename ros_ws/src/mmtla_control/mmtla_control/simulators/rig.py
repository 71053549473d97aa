"""What the MIMO rig simulators (``trms_sim``, ``heli_sim``) do alike, apart from their physics.

Each rig keeps its physical constants in a frozen dataclass, checked when built,
scaled by factors (a scenario's parameter changes) and replaced at the change
times of a run; at lab fidelity its joints hit mechanical stops and its encoders
add seeded noise and round to whole counts. The equations of motion, and which
joints have stops and how many counts the encoders have, stay in each simulator's
``model``. The compiled helpers serve the simulators' Python steps and their
compiled-loop kernels alike, so both run the same operations.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FIDELITIES",
    "SimulatedRig",
    "apply_due_changes",
    "check_constants",
    "encoder_reading",
    "encoder_readings",
    "joint_stop",
    "scaled_constants",
]

FloatArray = NDArray[np.float64]
C = TypeVar("C")
#: The simulators' fidelity levels: the thesis's model exactly, or with a real rig's effects.
FIDELITIES = ("thesis", "lab")


def check_constants(par: Any, what: str, positive: tuple[str, ...]) -> None:
    """Raise ``ValueError`` naming the first float constant of ``par`` that is not finite,
    or the first of ``positive`` that is not > 0 (``what`` names the rig)."""
    for f in dataclasses.fields(par):
        v = getattr(par, f.name)
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"{what} parameter {f.name} must be finite")
    for name in positive:
        if getattr(par, name) <= 0.0:
            raise ValueError(f"{what} parameter {name} must be > 0")


def scaled_constants(par: C, factors: dict[str, float], what: str,
                     fixed: tuple[str, ...] = ()) -> C:
    """A copy of the dataclass ``par`` with the constants named in ``factors`` multiplied.

    Raises
    ------
    ValueError
        A name in ``factors`` that is not a field of ``par`` or is one of ``fixed``
        (fields that are not numbers), naming it and the known ones.
    """
    known = {f.name for f in dataclasses.fields(par)} - set(fixed)
    bad = sorted(set(factors) - known)
    if bad:
        raise ValueError(f"unknown {what} parameter {bad[0]!r}; expected one of {sorted(known)}")
    return dataclasses.replace(par, **{k: getattr(par, k) * float(v)
                                       for k, v in factors.items()})


def apply_due_changes(current: Any, changes: list[tuple[float, dict[str, float]]], done: int,
                      t: float) -> tuple[Any, int]:
    """The constants in force at ``t`` and the number of changes applied so far.

    ``changes`` are ``(time, factors)`` sorted by time, of which the first ``done``
    are already in ``current``; every further one due at ``t`` (within 1e-12 s)
    scales ``current`` in turn (its ``scaled`` method).
    """
    while done < len(changes) and t + 1e-12 >= changes[done][0]:
        current = current.scaled(changes[done][1])
        done += 1
    return current, done


@njit(cache=True)
def joint_stop(x, i, lo, hi):  # pragma: no cover - compiled
    """An inelastic stop: joint angle ``x[i]`` outside ``[lo, hi]`` is put on the limit
    and its rate ``x[i + 1]`` set to 0."""
    if x[i] < lo or x[i] > hi:
        x[i] = min(max(x[i], lo), hi)
        x[i + 1] = 0.0


@njit(cache=True)
def encoder_reading(angle, noise, std, q):  # pragma: no cover - compiled
    """One lab encoder reading: ``angle`` plus ``std`` times the standard normal ``noise``
    (when ``std > 0``), rounded to a whole number of counts of ``q`` rad."""
    if std > 0:
        angle = angle + std * noise
    return np.rint(angle / q) * q


def encoder_readings(y: FloatArray, noise_std: float, rng: np.random.Generator,
                     counts_per_rev: ArrayLike) -> FloatArray:
    """The lab readings of the true angles ``y``: :func:`encoder_reading` over arrays.

    The noise is drawn from ``rng`` (one standard normal per encoder, when
    ``noise_std > 0``), the count is ``2 pi / counts_per_rev`` rad (one for all
    encoders or one per encoder).
    """
    if noise_std > 0:
        y = y + noise_std * rng.standard_normal(y.size)
    q = 2.0 * math.pi / np.asarray(counts_per_rev, dtype=float)
    return np.round(y / q) * q


class SimulatedRig:
    """Mixin of a rig dataclass: its fidelity and its constants in force over a run.

    The rig has the fields ``params`` (its constants at t = 0), ``fidelity`` (one of
    :data:`FIDELITIES`), ``changes`` (``(time, factors)`` sorted by time) and
    ``seed``, and packs its constants for its compiled right-hand side with
    ``_pack``. :meth:`_reset_constants` starts a run: time 0, ``current = params``,
    no change applied, no delayed input, the noise generator seeded;
    :meth:`_constants_now` applies the changes due at the rig's time ``t`` and
    returns the packed constants in force; :meth:`_resume_segment` puts the rig at
    ``t`` with the constants after the ``seg``-th change (where a compiled run ended).
    """

    params: Any
    fidelity: str
    changes: list[tuple[float, dict[str, float]]]
    seed: int
    t: float
    current: Any
    _pack: Callable[[Any], FloatArray]

    @property
    def lab(self) -> bool:
        """Whether the rig runs at ``lab`` fidelity (stops, delay, noise, counts)."""
        return self.fidelity == "lab"

    def _check_fidelity(self) -> None:
        if self.fidelity not in FIDELITIES:
            raise ValueError(f"fidelity must be one of {FIDELITIES}, got {self.fidelity!r}")

    def _reset_constants(self) -> None:
        self.t = 0.0
        self.current = self.params
        self._packed_for: Any = None
        self._c = self._pack(self.params)
        self._next = 0
        self._pending = np.zeros(2)  # the input delayed by one sample (lab)
        self.rng = np.random.default_rng(self.seed)

    def _constants_now(self) -> FloatArray:
        self.current, self._next = apply_due_changes(self.current, self.changes, self._next,
                                                     self.t)
        if self.current is not self._packed_for:
            self._packed_for, self._c = self.current, self._pack(self.current)
        return self._c

    def _resume_segment(self, segments: list[Any], seg: int, t: float) -> None:
        self.t = t
        self.current = segments[seg]
        self._next = seg
        self._packed_for, self._c = segments[seg], self._pack(segments[seg])
