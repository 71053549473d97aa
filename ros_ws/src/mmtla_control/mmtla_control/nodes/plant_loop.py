"""``plant_loop``: the rig and its sample-to-command path, the ``plant``, ``ekf`` and
``controller`` nodes in one process under one executor.

The arrangement of ros2_control's controller manager, which reads the hardware, updates
the controllers and writes the hardware in one loop of one process: here the plant's
tick reads the rig, the EKF and the controller compute, and the command is back at the
plant before the tick returns. Manual composition, as :mod:`.ekf_controller` (the same
node classes, names, topics, parameters and ``/diagnostics``; a params file's
``<ns>/plant``, ``<ns>/ekf`` and ``<ns>/controller`` entries); the estimator bank and
the second level stay processes of their own, on the topics. In real time (``mode:
realtime``; real time's default: ``mmtla-experiment --mode realtime``,
``scripts/bench_realtime.py``, the README's run by hand) the plant hands its newest
sample to the EKF by a call, the EKF its estimate to the controller
(:func:`.ekf_controller.connect`) and the controller its command to the plant: no DDS
delivery and no other thread's wake-up between a sample and its command, which the plant
still times from the sample's publication to the command's arrival (its latency figures
then measure the computation). Everything is published as before, for the bank, the
weights, the bags and ``mmtla-tune``. In lockstep the three nodes talk over the topics
within the process (the same bag, bit for bit). The cost: the rig and its controller
fail together (a crash or a kill of the process stops all three), and a stall of the
computation is a stall of the rig's tick, which then integrates every period due
(``late_samples_total``), as for a stalled plant.

Usage: ``ros2 run trms_sim plant_loop --ros-args -r __ns:=/trms -p
scenario:=trms_step -p scheme:=mmtla -p mode:=realtime`` (``trms-plant-loop`` in a venv;
``heli_sim``'s ``heli-plant-loop``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.node import Node

from . import ekf_controller
from .controller_node import ControllerNode
from .ekf_node import EkfNode
from .plant_node import PlantNode
from .spin import run

__all__ = ["connect", "run_loop"]


def _ignore(msg: bytes) -> None:
    """The DDS copy of a message the node already had by the hand-off."""


def connect(nodes: list[Node]) -> None:
    """Real time: sample, estimate and command each handed on by a call.

    The plant calls the EKF's ``encoders`` callback with its newest sample's bytes
    before publishing them (a late tick's older samples go on the topic only: the
    newest wins); the EKF hands its estimate to the controller
    (:func:`.ekf_controller.connect`); the controller calls the plant's ``cmd`` callback
    with each command before publishing it. The subscriptions stay (the graph is that
    of three processes) and ignore the copies DDS still delivers. The EKF reads the
    commands on the topic, as in ``ekf_controller``: a call from within its own
    correction would re-enter its sequencer. In lockstep nothing is wired.
    """
    plant, ekf, ctl = nodes
    if not (isinstance(plant, PlantNode) and isinstance(ekf, EkfNode)
            and isinstance(ctl, ControllerNode)):
        raise TypeError("plant_loop.connect wants [PlantNode, EkfNode, ControllerNode]")
    ekf_controller.connect([ekf, ctl])
    if not (plant.realtime and ekf.realtime and ctl.realtime):
        return
    plant.handoff, ekf.sub_encoders.callback = ekf.sub_encoders.callback, _ignore
    ctl.cmd_handoff, plant.sub_cmd.callback = plant.sub_cmd.callback, _ignore


def run_loop(make_plant: Callable[..., Any], args: list[str] | None = None) -> int:
    """Run the three nodes until SIGINT / SIGTERM (:func:`.spin.run`); the exit code.

    ``make_plant`` builds the simulator (``trms_sim.make_plant``, ``heli_sim.make_plant``).
    """
    def plant() -> PlantNode:
        return PlantNode(make_plant)

    plant.NODE_NAME = PlantNode.NODE_NAME  # type: ignore[attr-defined]  # start-up errors
    return run((plant, EkfNode, ControllerNode), args, connect=connect)
