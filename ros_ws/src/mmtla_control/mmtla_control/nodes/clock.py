"""The clock of the nodes' timers: steady wall time, never simulation time.
"""

from __future__ import annotations

from typing import Any

from rclpy.clock import Clock, ClockType

__all__ = ["steady_clock"]


def steady_clock() -> Any:
    """The clock of every timer in the nodes: the monotonic wall clock, never sim time.

    Timers here are watchdogs and reporting (diagnostics, degraded mode, the real-time
    plant's period): with ``use_sim_time`` they must still fire while the simulation
    clock stands still, which is exactly when something is stuck.
    """
    return Clock(clock_type=ClockType.STEADY_TIME)
