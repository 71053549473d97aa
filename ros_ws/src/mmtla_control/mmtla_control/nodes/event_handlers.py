"""The loop nodes' publishers and subscriptions without rclpy's default QoS event
handlers (the teardown of one is where two node hangs were seen).
"""

from __future__ import annotations

from typing import Any

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

__all__ = ["WithoutEventHandlers"]


class WithoutEventHandlers:
    """Mixin for the loop's rclpy nodes (``class EkfNode(WithoutEventHandlers, Node)``):
    their publishers and subscriptions get no QoS event handlers.

    rclpy gives every publisher and subscription two by default (incompatible QoS,
    incompatible type), each a middleware listener; the node hangs that ended with the
    liveness watchdog's code 1 (a demo run's controller, a CI run's bank) were both in
    the teardown of one (``event_handler.__exit__`` under ``destroy_node``) while the
    peers were leaving too. What the incompatible-QoS warning told is now on
    ``/diagnostics``: a subscription whose publisher offers an incompatible QoS stays
    at ``sub:<topic>`` 0 with the publisher in the graph, and :class:`MatchingWatch`
    names it ("matched 0 of 1").
    """

    def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any,
                         **kw: Any) -> Any:
        kw.setdefault("event_callbacks", PublisherEventCallbacks(use_default_callbacks=False))
        return super().create_publisher(msg_type, topic, qos_profile, **kw)  # type: ignore[misc]

    def create_subscription(self, msg_type: Any, topic: str, callback: Any,
                            qos_profile: Any, **kw: Any) -> Any:
        kw.setdefault("event_callbacks",
                      SubscriptionEventCallbacks(use_default_callbacks=False))
        return super().create_subscription(  # type: ignore[misc]
            msg_type, topic, callback, qos_profile, **kw)
