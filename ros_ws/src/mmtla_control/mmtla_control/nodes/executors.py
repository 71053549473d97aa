"""The executor every node and the orchestrator spin in, chosen by ``MMTLA_EXECUTOR``.
"""

from __future__ import annotations

import os
from typing import Any

from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor

__all__ = ["DEFAULT_EXECUTOR", "EXECUTORS", "make_executor"]


#: The executor the nodes spin in unless ``MMTLA_EXECUTOR`` says otherwise: rclpy's
#: EventsExecutor measured faster than the SingleThreadedExecutor on the lockstep loop
#: (``scripts/bench_nodes.py --executor single|events``, README "Benchmarks").
DEFAULT_EXECUTOR = "events"
EXECUTORS = ("single", "events")


def make_executor(kind: str | None = None, context: Any = None) -> Any:
    """An rclpy executor by name (``MMTLA_EXECUTOR``: ``single`` or ``events``)."""
    kind = kind or os.environ.get("MMTLA_EXECUTOR", "") or DEFAULT_EXECUTOR
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    if kind == "events":
        return EventsExecutor(context=context)
    raise SystemExit(f"MMTLA_EXECUTOR must be one of {EXECUTORS}, got {kind!r}")
