"""``ekf_controller``: the sample-to-command path, the ``ekf`` and ``controller`` nodes
in one process under one executor.

Manual composition, as ``manual_composition`` of ros2/demos' ``composition`` package:
the two nodes are the same classes as the ``ekf`` and ``controller`` executables, each
with its own name, topics, parameters (a params file's ``<ns>/ekf`` and
``<ns>/controller`` entries; ``-p`` and remaps apply to both) and ``/diagnostics``, so
the rest of the graph, ``mmtla-tune`` and the bags cannot tell them from two
processes. What changes is the path from a sample to its command, one process
wake-up of three fewer for the scheduler of a busy host. In real time (``mode:
realtime``; ``mmtla-experiment --mode realtime --compose path``,
``scripts/bench_realtime.py --compose path``; real time's default, :mod:`.plant_loop`,
adds the plant to these two) the EKF hands each estimate to
the controller by a call (:func:`connect`), so the sample's command is computed and
sent before the estimate is published to the bank and the bag: no delivery between the
two nodes, and no estimate the controller could miss. In lockstep (``--compose``) the
estimate goes over the topic within the process, as between two processes (the same
bag, bit for bit; docs/realtime.md). The cost: the two fail together (a crash or a kill of
the process stops both; the plant's watchdog and the controller's degraded mode then
act as for a dead controller).

Usage: ``ros2 run mmtla_control ekf_controller --ros-args -r __ns:=/trms -p
scenario:=trms_step -p scheme:=mmtla`` (``mmtla-ekf-controller`` in a venv).
"""

from __future__ import annotations

from rclpy.node import Node

from .controller_node import ControllerNode
from .ekf_node import EkfNode
from .spin import run

__all__ = ["connect", "main"]


def _ignore(msg: bytes) -> None:
    """The DDS copy of an estimate the controller already had by the hand-off."""


def connect(nodes: list[Node]) -> None:
    """Real time: the EKF hands each estimate to the controller by a call.

    The callback of the controller's ``state_estimate`` subscription (as traced,
    ``MMTLA_TRACE_DIR``) is called by the EKF with the estimate's bytes right after its
    correction, before the EKF publishes them, so the command of the sample goes out
    before the estimate's publication to the bank and the bag. The subscription stays
    (the graph shows the two nodes as two processes would) and ignores the copies DDS
    still delivers. In lockstep the two nodes talk over the topic as two processes do
    (the same bag, bit for bit).
    """
    ekf, ctl = nodes
    assert isinstance(ekf, EkfNode) and isinstance(ctl, ControllerNode)
    if not (ekf.realtime and ctl.realtime):
        return
    sub = ctl.sub_estimate
    ekf.handoff = sub.callback
    sub.callback = _ignore  # still subscribed: the graph is that of two processes
    ctl.handoff = True


def main(args: list[str] | None = None) -> int:
    """Run both nodes until SIGINT / SIGTERM (:func:`.spin.run`); the exit code."""
    return run((EkfNode, ControllerNode), args, connect=connect)
