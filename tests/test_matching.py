"""Start-up readiness from the nodes' own DDS matching (``common.MatchingWatch``)."""

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from mmtla_control.nodes.matching import MatchingWatch, matching


class Graph:
    """The orchestrator's node: the graph it sees, and the subscription it is given."""

    def __init__(self, subscribers: dict[str, int], publishers: dict[str, int]) -> None:
        self.subscribers, self.publishers = subscribers, publishers
        self.callback = None

    def create_subscription(self, msg_type, topic, callback, qos):
        assert msg_type is DiagnosticArray and topic == "/diagnostics"
        self.callback = callback

    def count_subscribers(self, topic: str) -> int:
        return self.subscribers.get(topic, 0)

    def count_publishers(self, topic: str) -> int:
        return self.publishers.get(topic, 0)


def status(name: str, est: int = 0, cmd: int = 0) -> DiagnosticArray:
    """A node's status with its matching of state_estimate (pub) and cmd (sub)."""
    values = {"step": -1, "pub:/trms/state_estimate": est, "sub:/trms/cmd": cmd}
    st = DiagnosticStatus(name=name, values=[KeyValue(key=k, value=str(v))
                                             for k, v in values.items()])
    return DiagnosticArray(status=[st])


def test_ready_only_when_every_entity_has_matched_what_the_graph_shows():
    g = Graph({"/trms/state_estimate": 2}, {"/trms/cmd": 1})
    w = MatchingWatch(g, ["/trms/ekf"])
    assert w.missing() == ["/trms/ekf: no diagnostics yet"]
    # the EKF's estimate has reached the bank but not yet the controller
    g.callback(status("/trms/ekf", est=1, cmd=1))
    assert w.missing() == ["/trms/ekf pub:/trms/state_estimate: matched 1 of 2"]
    g.callback(status("/trms/other"))  # not watched
    g.callback(status("/trms/ekf", est=2, cmd=1))
    assert w.missing() == []
    # a subscription needs its publisher even before the graph shows it
    g.publishers = {}
    g.callback(status("/trms/ekf", est=2, cmd=0))
    assert w.missing() == ["/trms/ekf sub:/trms/cmd: matched 0 of 1"]
    # a recorder that joins raises what the publisher must have matched
    g.callback(status("/trms/ekf", est=2, cmd=1))
    g.subscribers["/trms/state_estimate"] = 3
    assert w.missing() == ["/trms/ekf pub:/trms/state_estimate: matched 2 of 3"]


def test_matching_reports_loop_entities_only():
    class Ent:
        def __init__(self, topic, n):
            self.topic_name, self.n = topic, n

        def get_subscription_count(self):
            return self.n

        def get_publisher_count(self):
            return self.n

    class Node:
        publishers = (Ent("/trms/cmd", 3), Ent("/diagnostics", 1), Ent("/parameter_events", 2))
        subscriptions = (Ent("/trms/theta_s", 1), Ent("/clock", 1))

    assert matching(Node()) == {"pub:/trms/cmd": 3, "sub:/trms/theta_s": 1}


def test_loop_entities_have_no_event_handlers_and_an_incompatible_peer_shows_as_unmatched():
    """``WithoutEventHandlers``: no QoS event handler on any publisher or subscription
    (their teardown is where nodes hung); a publisher with an incompatible QoS (volatile,
    offered to a transient-local subscription) is still told: it stays unmatched in
    :func:`matching` and :class:`MatchingWatch` names it."""
    import os
    import time

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    from mmtla_control.nodes.event_handlers import WithoutEventHandlers
    from mmtla_control.nodes.topics import lockstep_qos

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(170 + os.getpid() % 20)
    ctx = Context()
    rclpy.init(context=ctx)

    class Loop(WithoutEventHandlers, Node):
        pass

    try:
        loop = Loop("ekf", namespace="/m", context=ctx)
        pub = loop.create_publisher(Float64MultiArray, "state_estimate", lockstep_qos())
        sub = loop.create_subscription(Float64MultiArray, "cmd", lambda m: None, lockstep_qos())
        assert pub.event_handlers == [] and sub.event_handlers == []
        assert loop._parameter_event_publisher.event_handlers == []
        other = Node("other", namespace="/m", context=ctx)
        volatile = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
        other.create_publisher(Float64MultiArray, "cmd", volatile)  # incompatible
        other.create_subscription(Float64MultiArray, "state_estimate", lambda m: None,
                                  volatile)  # compatible: volatile takes transient-local
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(loop)
        ex.add_node(other)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and (
                other.count_publishers("/m/cmd") < 1 or pub.get_subscription_count() < 1):
            ex.spin_once(timeout_sec=0.05)
        time.sleep(0.3)
        ex.spin_once(timeout_sec=0.05)
        assert matching(loop) == {"pub:/m/state_estimate": 1, "sub:/m/cmd": 0}
        g = Graph({"/m/state_estimate": other.count_subscribers("/m/state_estimate")},
                  {"/m/cmd": other.count_publishers("/m/cmd")})
        w = MatchingWatch(g, ["/m/ekf"])
        st = DiagnosticStatus(name="/m/ekf", values=[KeyValue(key=k, value=str(v))
                                                     for k, v in matching(loop).items()])
        g.callback(DiagnosticArray(status=[st]))
        assert w.missing() == ["/m/ekf sub:/m/cmd: matched 0 of 1"]
    finally:
        rclpy.try_shutdown(context=ctx)


def test_loop_watch_waits_for_the_loop_subscriptions_and_the_orchestrators_own():
    from mmtla_control.nodes.matching import loop_watch
    from mmtla_control.nodes.topics import LOOP_NODES, LOOP_SUBSCRIBERS

    g = Graph({f"/trms/{t}": n for t, n in LOOP_SUBSCRIBERS.items()}, {})
    w = loop_watch(g, "/trms", {"cmd": 1})  # an observer that also reads cmd
    assert w.names == [f"/trms/{n}" for n in LOOP_NODES]
    assert w.missing()[0] == "/trms/cmd: the graph shows 3 of 4 subscriptions"
    g.subscribers["/trms/cmd"] = 4
    assert all("no diagnostics yet" in m for m in w.missing())
