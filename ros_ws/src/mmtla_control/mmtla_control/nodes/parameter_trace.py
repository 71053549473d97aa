"""The trace a live change leaves: each loop node's tunable parameters, stamped by step.

A live change (``mmtla-tune set``, ``ros2 param set``) is applied by a node between two
control steps and takes effect from the next step it computes. rclpy's own
``/parameter_events`` are stamped with the node's clock when the change was accepted,
which in lockstep lies anywhere between two steps; :class:`ParameterTrace` instead
publishes, on the relative topic ``parameter_changes`` (``rcl_interfaces/msg/
ParameterEvent``):

- before the node's first step, its tunable (not read-only) parameters as
  ``new_parameters``, stamped with step 0's time: what the run started with;
- at the first step computed with a changed value, the change as
  ``changed_parameters``, stamped with that step's time ``k * control_period``.

A bag of the run therefore tells which stretch of it ran with which settings
(``mmtla-score --segments``, the report of ``mmtla-experiment``), and a replayed or
rescored bag does too. The publisher is reliable and transient-local, like the loop's
topics, so a recorder that matched before the start gets every event.
"""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node

from .topics import lockstep_qos

__all__ = ["PARAMETER_CHANGES", "ParameterTrace"]

#: the relative topic of the trace
PARAMETER_CHANGES = "parameter_changes"
#: parameters of every node that belong to the run, not to its tuning
_UNTRACED = frozenset({"use_sim_time"})


class ParameterTrace:
    """Publish a node's tunable parameters at its first step and each change at the step
    it took effect (see the module docstring). Call :meth:`step` once per control step,
    before computing it: it does nothing but one test unless a change is pending."""

    def __init__(self, node: Node, control_period: float) -> None:
        self.node, self.dt = node, float(control_period)
        self.pub = node.create_publisher(ParameterEvent, PARAMETER_CHANGES, lockstep_qos())
        self.pending: dict[str, Any] = {}
        self.started = False
        node.add_post_set_parameters_callback(self._on_set)

    def _on_set(self, params: list[Any]) -> None:
        for p in params:
            if p.name not in _UNTRACED:
                self.pending[p.name] = p

    def _tunables(self) -> list[Any]:
        every = self.node.get_parameters_by_prefix("")
        return [p for name, p in sorted(every.items())
                if name not in _UNTRACED and not self.node.describe_parameter(name).read_only]

    def step(self, k: int) -> None:
        """Step ``k`` is about to be computed: publish what it is the first to use."""
        if self.started and not self.pending:
            return
        ev = ParameterEvent()
        ev.node = self.node.get_fully_qualified_name()
        t_ns = int(round(k * self.dt * 1e9))
        ev.stamp.sec, ev.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        if not self.started:
            ev.new_parameters = [p.to_parameter_msg() for p in self._tunables()]
            self.started = True
            self.pending.clear()  # set before the first step: part of what it starts with
        else:
            ev.changed_parameters = [p.to_parameter_msg() for _, p in
                                     sorted(self.pending.items())]
            self.pending.clear()
        self.pub.publish(ev)
