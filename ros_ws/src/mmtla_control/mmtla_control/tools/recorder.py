"""Record the topics of one experiment into a rosbag2 bag (MCAP or sqlite3).

The recorder is an rclpy node that subscribes with ``raw=True`` (the serialized
CDR bytes, written unchanged) and writes through ``rosbags``, so no rosbag2
install is needed. Every lockstep message is stamped with its simulation time (the
step it belongs to times the control period), which makes a seeded lockstep run give
the same bag every time. Besides those (``RECORDED``) it records the experiment's
clock (``clock`` under the namespace: the orchestrator remaps each experiment's
``/clock`` there), logged at the time it carries, and the ``/diagnostics`` of the
experiment's nodes, logged at the recorder's simulation time when they arrive (the
latest step time it has seen, as ``ros2 bag record --use-sim-time`` logs at its
``/clock``): their header stamps are their publishers' clocks (0 before a loop
node's first ``/clock``; the wall clock in real time), and a bag whose log times
mixed the two would span 1970 to now, which Foxglove refuses. So every log time of a
bag lies within the run, on one time base. The bag is closed on any exit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .interrupts import STOP

__all__ = ["ALSO_RECORDED", "RECORDED", "Recorder", "bag_bytes_estimate", "msgtype_of"]

#: relative topic -> ROS type name, in the rosbags spelling
RECORDED = {
    "encoders": "sensor_msgs/msg/JointState",
    "debug/true_state": "std_msgs/msg/Float64MultiArray",
    "state_estimate": "std_msgs/msg/Float64MultiArray",
    "bank/models": "std_msgs/msg/Float64MultiArray",
    "theta_s": "std_msgs/msg/Float64MultiArray",
    "cmd": "std_msgs/msg/Float64MultiArray",
    "reference": "std_msgs/msg/Float64MultiArray",
    "debug/applied": "std_msgs/msg/Float64MultiArray",
}

#: topics that are not one message a step, stamped by their own time: the clock, the
#: nodes' diagnostics, and their parameters (``parameter_changes``: each loop node's
#: tunable values when it starts and every live change at the step it took effect;
#: ``/parameter_events``: rclpy's own events, as ``ros2 param`` tools know them)
ALSO_RECORDED = {
    "clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "parameter_changes": "rcl_interfaces/msg/ParameterEvent",
    "/parameter_events": "rcl_interfaces/msg/ParameterEvent",
}


def msgtype_of(name: str) -> Any:
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.msg import ParameterEvent
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    return {"sensor_msgs/msg/JointState": JointState,
            "std_msgs/msg/Float64MultiArray": Float64MultiArray,
            "rosgraph_msgs/msg/Clock": Clock,
            "diagnostic_msgs/msg/DiagnosticArray": DiagnosticArray,
            "rcl_interfaces/msg/ParameterEvent": ParameterEvent}[name]


class Recorder:
    """Subscribe to ``RECORDED`` under ``namespace`` and write every message to ``path``."""

    def __init__(self, node: Any, namespace: str, path: Path, dt: float,
                 storage: str = "mcap") -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        from ..nodes.topics import record_qos

        if storage not in ("mcap", "sqlite3"):
            raise ValueError("storage must be 'mcap' or 'sqlite3'")
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.writer = Writer(path, version=9, storage_plugin=plugin)
        self.writer.open()
        self.dt = dt
        self.counts: dict[str, int] = {}
        self.conns = {}
        self.steps: dict[str, int] = {}
        #: the recorder's simulation time, ns: the latest step time written
        self.now_ns = 0
        #: the OSError of the first failed write (then nothing more is written)
        self.error: OSError | None = None
        for rel, tname in RECORDED.items():
            topic = f"{namespace}/{rel}"
            self.conns[rel] = self.writer.add_connection(topic, tname, typestore=self.typestore)
            self.counts[rel] = 0
            node.create_subscription(msgtype_of(tname), rel,
                                     lambda raw, rel=rel, tname=tname: self._on(rel, tname, raw),
                                     record_qos(), raw=True)
        self.namespace = namespace
        for rel, tname in ALSO_RECORDED.items():
            topic = rel if rel.startswith("/") else f"{namespace}/{rel}"
            self.conns[rel] = self.writer.add_connection(topic, tname, typestore=self.typestore)
            # the clock as the step topics; diagnostics come from volatile publishers
            node.create_subscription(msgtype_of(tname), rel,
                                     lambda raw, rel=rel, tname=tname: self._on_also(rel, tname,
                                                                                     raw),
                                     record_qos() if rel in ("clock", "parameter_changes")
                                     else 100, raw=True)

    def _on_also(self, rel: str, tname: str, raw: bytes) -> None:
        """The clock and the diagnostics of this experiment's nodes, at their own stamps."""
        msg = self.typestore.deserialize_cdr(raw, tname)
        if tname.endswith("DiagnosticArray"):
            if not any(st.name.startswith(f"{self.namespace}/") for st in msg.status):
                return  # another experiment's node in the same ROS domain
            self._write(rel, self.now_ns, raw)
            return
        if tname.endswith("ParameterEvent"):
            if not msg.node.startswith(f"{self.namespace}/"):
                return  # another experiment's node
            if rel == "/parameter_events" and not msg.changed_parameters:
                return  # declarations at start-up (the nodes' clocks not yet on sim time)
            # the nodes' sim time: the step a change took effect (parameter_changes), the
            # time it was accepted (/parameter_events)
            self._write(rel, int(msg.stamp.sec) * 1_000_000_000 + int(msg.stamp.nanosec), raw)
            return
        t_ns = int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)
        self.now_ns = max(self.now_ns, t_ns)
        self._write(rel, t_ns, raw)

    def _write(self, rel: str, t_ns: int, raw: bytes) -> bool:
        """Write one message; after a failed write (disk full, quota, I/O error) keep
        nothing more, so the bag has no gap, and never raise mid-spin."""
        if self.error is not None:
            return False
        # a stop signal waits for the write to end: rosbags' MCAP writer counts a message
        # in its statistics and index before it writes the record (interrupts.py)
        STOP.held += 1
        try:
            self.writer.write(self.conns[rel], t_ns, raw)
        except OSError as exc:
            self.error = exc
            return False
        finally:
            STOP.release()
        return True

    def _on(self, rel: str, tname: str, raw: bytes) -> None:
        msg = self.typestore.deserialize_cdr(raw, tname)
        if tname.endswith("JointState"):
            t_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            step = int(round(t_ns * 1e-9 / self.dt))
        else:
            step = int(round(float(msg.data[0]))) if len(msg.data) else 0
            t_ns = int(round(step * self.dt * 1e9))
        if not self._write(rel, t_ns, raw):
            return
        self.now_ns = max(self.now_ns, t_ns)
        self.counts[rel] += 1
        self.steps[rel] = step

    def close(self) -> None:
        """Close the bag (its summary, index and ``metadata.yaml``) whole: a stop signal
        meanwhile is raised after it."""
        with STOP.holding():
            self.writer.close()


def bag_bytes_estimate(steps: int, floats_per_step: int,
                       topics: int = len(RECORDED) + 1) -> int:
    """A generous size of a bag of ``steps`` lockstep steps (measured: about 2.2 kB a step
    for the TRMS with N = 4, i.e. 8 bytes a value plus about 120 bytes a message)."""
    return int(1.3 * steps * (8 * floats_per_step + 120 * topics))
