"""``ekf_controller``: the sample-to-command path, the ``ekf`` and ``controller`` nodes
in one process under one executor.

Manual composition, as ``manual_composition`` of ros2/demos' ``composition`` package:
the two nodes are the same classes as the ``ekf`` and ``controller`` executables, each
with its own name, topics, parameters (a params file's ``<ns>/ekf`` and
``<ns>/controller`` entries; ``-p`` and remaps apply to both) and ``/diagnostics``, so
the rest of the graph, ``mmtla-tune`` and the bags cannot tell them from two
processes. What changes is the path from a sample to its command: the EKF's
``state_estimate`` reaches the controller inside the process (the executor runs the
controller's callback right after the EKF's, no process wake-up between them, Fast
DDS delivering within the participant), one hop of three fewer for the scheduler of
a busy host: the default of real-time runs (``mmtla-experiment --mode realtime``;
``--compose`` in lockstep; ``scripts/bench_realtime.py`` against ``--no-compose``,
docs/realtime.md). The cost: the two fail together (a crash or a kill of
the process stops both; the plant's watchdog and the controller's degraded mode then
act as for a dead controller).

Usage: ``ros2 run mmtla_control ekf_controller --ros-args -r __ns:=/trms -p
scenario:=trms_step -p scheme:=mmtla`` (``mmtla-ekf-controller`` in a venv).
"""

from __future__ import annotations

from .controller_node import ControllerNode
from .ekf_node import EkfNode
from .spin import run

__all__ = ["main"]


def main(args: list[str] | None = None) -> int:
    """Run both nodes until SIGINT / SIGTERM (:func:`.spin.run`); the exit code."""
    return run((EkfNode, ControllerNode), args)
