"""Graph readiness from the nodes' own DDS matching: each node's matching report
(published on ``/diagnostics``) and the orchestrator's watch over the loop's reports.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray

from .topics import LOOP_NODES, LOOP_SUBSCRIBERS

__all__ = ["GLOBAL_TOPICS", "MatchingWatch", "loop_watch", "matching"]


#: Topics outside the loop (not in a plant's namespace), left out of the matching report.
GLOBAL_TOPICS = frozenset({"/diagnostics", "/parameter_events", "/rosout", "/clock"})


def matching(node: Any) -> dict[str, int]:
    """The DDS matching of a node's loop publishers and subscriptions.

    ``{"pub:<topic>": matched subscriptions, "sub:<topic>": matched publishers}`` as the
    node's own middleware sees them: a subscription that the rest of the graph already
    shows is not yet one that this publisher delivers to (seen: the EKF's first estimate
    matched to the bank but not to the controller, which got it 0.5-1.2 s later).
    """
    out = {}
    for pub in node.publishers:
        if pub.topic_name not in GLOBAL_TOPICS:
            out[f"pub:{pub.topic_name}"] = pub.get_subscription_count()
    for sub in node.subscriptions:
        if sub.topic_name not in GLOBAL_TOPICS:
            out[f"sub:{sub.topic_name}"] = sub.get_publisher_count()
    return out


class MatchingWatch:
    """Graph readiness from the nodes' own matching, read from their ``/diagnostics``.

    ``missing()`` lists what is not ready yet: a topic of ``subscribers`` on which
    ``node`` (the orchestrator's) sees fewer subscriptions than required, a node with no
    status so far, a loop publisher that has matched fewer subscriptions than ``node``
    sees on its topic, or a subscription with fewer matched publishers than the graph
    shows (at least one). Empty: every message published from now on reaches every
    subscriber there is, the recorder included. :func:`loop_watch` builds the one of a
    plant's loop.
    """

    def __init__(self, node: Any, names: Sequence[str],
                 subscribers: dict[str, int] | None = None) -> None:
        self.node, self.names = node, list(names)
        self.subscribers = dict(subscribers or {})
        self.status: dict[str, dict[str, str]] = {}
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_status, 50)

    def _on_status(self, msg: Any) -> None:
        for st in msg.status:
            if st.name in self.names:
                self.status[st.name] = {kv.key: kv.value for kv in st.values}

    def missing(self) -> list[str]:
        out = []
        for topic, need in self.subscribers.items():
            have = self.node.count_subscribers(topic)
            if have < need:
                out.append(f"{topic}: the graph shows {have} of {need} subscriptions")
        for name in self.names:
            values = self.status.get(name)
            if values is None:
                out.append(f"{name}: no diagnostics yet")
                continue
            for key, value in values.items():
                kind, _, topic = key.partition(":")
                if kind == "pub":
                    need = self.node.count_subscribers(topic)
                elif kind == "sub":
                    need = max(1, self.node.count_publishers(topic))
                else:
                    continue
                if int(value) < need:
                    out.append(f"{name} {key}: matched {value} of {need}")
        return out


def loop_watch(node: Any, ns: str, own: dict[str, int] | None = None) -> MatchingWatch:
    """The readiness of the loop under ``ns``: its :data:`LOOP_NODES`, and the graph
    showing :data:`LOOP_SUBSCRIBERS` plus ``own`` (the orchestrator's own subscriptions,
    by topic) on each loop topic."""
    own = own or {}
    return MatchingWatch(node, [f"{ns}/{n}" for n in LOOP_NODES],
                         {f"{ns}/{t}": n + own.get(t, 0) for t, n in LOOP_SUBSCRIBERS.items()})
