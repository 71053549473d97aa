"""Start-up readiness from the nodes' own DDS matching (``common.MatchingWatch``)."""

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from mmtla_control.nodes.common import MatchingWatch, matching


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
