"""Declarative parameter tables: one :class:`Param` row per parameter, declared with
descriptors and ranges; start-up checks that name the parameter, and the all-or-nothing
on-set callback of the tunable ones (the idea of ros2_controllers' parameter YAML).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)

__all__ = ["MAX_LAG", "MODE", "Param", "add_tunables", "checked", "declare", "is_realtime",
           "positive_float", "require_structure"]


@dataclass(frozen=True)
class Param:
    """One row of a node's parameter table."""

    name: str
    default: Any
    description: str
    read_only: bool = False
    low: float | None = None
    high: float | None = None


def declare(node: Any, table: Sequence[Param]) -> dict[str, Any]:
    """Declare a parameter table with descriptors; return the current values."""
    values = {}
    for p in table:
        d = ParameterDescriptor(description=p.description, read_only=p.read_only)
        if p.low is not None and isinstance(p.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=p.low, to_value=p.high,
                                                         step=0.0)]
        elif p.low is not None and isinstance(p.default, int) and not isinstance(p.default, bool):
            d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=1)]
        node.declare_parameter(p.name, p.default, d)
        values[p.name] = node.get_parameter(p.name).value
    return values


def checked(name: str, fn: Callable[[], Any]) -> Any:
    """Run a start-up validation of parameter ``name``; a ValueError names the parameter."""
    try:
        return fn()
    except ValueError as exc:
        raise ValueError(f"parameter {name}: {exc}") from None


def require_structure(vals: dict[str, Any], **actual: int) -> None:
    """Structural read-only parameters (N, p) must agree with the scenario's models."""
    for name, want in actual.items():
        if int(vals[name]) != int(want):
            raise ValueError(f"parameter {name} = {vals[name]} disagrees with the scenario, "
                             f"whose model list gives {name} = {want}")


#: Real-time tolerance of the EKF, bank and weights nodes (read-only).
MAX_LAG = Param("max_lag_steps", 0, "real time: go on without the command of a step once "
                "the sample this many steps later is here, holding the last one (0: lockstep,"
                " always wait)", read_only=True, low=0, high=1000)


#: The loop's mode, on every loop node (read-only): ``lockstep`` processes every sample
#: in order, losslessly; ``realtime`` lets the newest sample win (``topics.realtime_qos``,
#: :class:`~.sequencing.LatestSequencer`). The plant's ``mode`` chooses its timing.
MODE = Param("mode", "lockstep", "lockstep (every sample, in order) | realtime (the "
             "newest sample wins; give the plant the same)", read_only=True)


def is_realtime(vals: dict[str, Any]) -> bool:
    """The ``mode`` parameter read: True for realtime; ValueError naming it otherwise."""
    if vals["mode"] not in ("lockstep", "realtime"):
        raise ValueError(f"parameter mode: expected 'lockstep' or 'realtime', "
                         f"got {vals['mode']!r}")
    return vals["mode"] == "realtime"


def add_tunables(node: Any, checks: dict[str, Callable[[Any], Callable[[], None]]]) -> None:
    """On-set callback for tunable parameters, all-or-nothing.

    ``checks[name](value)`` validates a new value and returns the action that applies
    it, or raises ``ValueError`` with the reason; if any check fails nothing changes
    and the reason is returned to the caller (``mmtla-tune``, ``ros2 param set``).
    Applied values take effect at the next control step.
    """
    def on_set(params: list[Any]) -> Any:
        actions = []
        for prm in params:
            if prm.name not in checks:
                continue
            try:
                actions.append(checks[prm.name](prm.value))
            except (ValueError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=f"{prm.name}: {exc}")
        for act in actions:
            act()
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)


def positive_float(v: Any, what: str = "value") -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and v < float("inf")):
        raise ValueError(f"{what} must be a finite number > 0, got {v!r}")
    return float(v)
