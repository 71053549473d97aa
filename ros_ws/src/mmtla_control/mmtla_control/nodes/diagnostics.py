"""A node's ``/diagnostics``: its periodic status with counters and matching, published
at once when the matching changes during start-up.
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from .clock import steady_clock
from .matching import matching

__all__ = ["MATCH_WATCH", "add_diagnostics", "level_of", "publish_diagnostics"]


#: Seconds after a node's start during which it publishes a change of its matching at once.
MATCH_WATCH = 10.0

#: Each node's report publisher (:func:`publish_diagnostics`).
_TICKS: weakref.WeakKeyDictionary[Any, Callable[[], None]] = weakref.WeakKeyDictionary()


def add_diagnostics(node: Any, report: Callable[[], tuple[int, str, dict[str, Any]]],
                    period: float = 1.0, stamp: Callable[[], Any] | None = None) -> Any:
    """Publish ``/diagnostics`` (DiagnosticArray) every ``period`` seconds.

    ``report()`` returns ``(level, message, values)`` with level 0 OK, 1 WARN, 2 ERROR
    (``diagnostic_msgs/DiagnosticStatus``) and the counters as key-value pairs; the
    node's :func:`matching` is added to the values. For the first ``MATCH_WATCH`` seconds
    the matching is also checked ten times a second and a change published at once, so
    that an orchestrator waiting for the graph (:class:`MatchingWatch`) sees it without
    waiting for the next report. (Not through DDS "matched" event callbacks: they would
    add an event handler to every publisher and subscription, and rclpy's teardown of
    event handlers under the EventsExecutor is where a node once hung.) The header
    stamp is the node's clock, or ``stamp()`` (a ``builtin_interfaces/Time``: the
    lockstep plant's simulation time, which it publishes on ``/clock`` but does not
    itself run on).
    """
    pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)

    def tick() -> None:
        level, message, values = report()
        st = DiagnosticStatus(level=bytes([int(level)]), name=node.get_fully_qualified_name(),
                              message=message, hardware_id="mmtla")
        st.values = [KeyValue(key=str(k), value=str(v))
                     for k, v in {**values, **matching(node)}.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = stamp() if stamp is not None else node.get_clock().now().to_msg()
        pub.publish(arr)

    seen = matching(node)
    until = time.monotonic() + MATCH_WATCH

    def watch() -> None:
        nonlocal seen
        now = matching(node)
        if now != seen:
            seen = now
            tick()
        if time.monotonic() > until:
            watcher.cancel()

    watcher = node.create_timer(0.1, watch, clock=steady_clock())
    _TICKS[node] = tick
    return node.create_timer(period, tick, clock=steady_clock())


def publish_diagnostics(node: Any) -> None:
    """Publish ``node``'s report now, besides the periodic one (:func:`add_diagnostics`):
    for a counter whose every change a subscriber (a recorder) must see, such as the
    jump-aware counters of the second level, however short the run."""
    _TICKS[node]()


def level_of(warn: bool, error: bool = False) -> tuple[int, str]:
    """Diagnostic level and word from two conditions."""
    if error:
        return 2, "ERROR"
    if warn:
        return 1, "WARN"
    return 0, "OK"
