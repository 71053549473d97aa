"""The loop's topics: relative names, the nodes that make the loop, its QoS profiles,
and the decoder of the ``cmd`` message every consumer of commands shares.
"""

from __future__ import annotations

import functools
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import messages as msgs

__all__ = ["LOOP_NODES", "LOOP_SUBSCRIBERS", "TOPICS", "cmd_codec", "lockstep_qos", "loop_qos",
           "realtime_qos", "record_qos", "unpack_cmd"]


#: Relative topic names (under the plant's namespace) of the lockstep loop.
TOPICS = {
    "encoders": "encoders",
    "true_state": "debug/true_state",
    "state_estimate": "state_estimate",
    "bank_models": "bank/models",
    "theta_s": "theta_s",
    "cmd": "cmd",
    "reference": "reference",
    # jump-aware MMTLA only: the bank's errors of step k as soon as its estimate is in,
    # and the second level's verdict on them (re-seed, prune or nothing) for the bank
    "bank_errors": "bank/errors",
    "jump_verdict": "bank/reseed",
}


#: The loop's own subscriptions of each loop topic (the graph shows at least these
#: before a run starts; recorders and observers come on top).
LOOP_SUBSCRIBERS = {"encoders": 1, "state_estimate": 2, "bank/models": 1, "theta_s": 1,
                    "cmd": 3}


#: The loop's node names (under the plant's namespace).
LOOP_NODES = ("plant", "ekf", "estimator_bank", "second_level_weights", "controller")


def lockstep_qos() -> Any:
    """Reliable, keep-last 1000, transient-local: a lockstep message is never dropped,
    and a subscriber that matches late (a recorder, a test) still gets the first ones."""
    return QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def realtime_qos() -> Any:
    """The loop's subscriptions in real time: best effort, keep-last 1, volatile.

    The newest message wins: a node that was late finds only the newest sample, estimate
    or command waiting, never a queue (lockstep's keep-last 1000 made one late period a
    backlog every later period waited behind), and a lost message is not re-sent, as
    the next period brings a newer one. The publishers keep :func:`lockstep_qos` in both
    modes (a best-effort volatile reader matches a reliable transient-local writer), so a
    recorder or an observer with :func:`record_qos` still matches them."""
    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def loop_qos(realtime: bool) -> Any:
    """The profile of a loop node's subscriptions in its mode."""
    return realtime_qos() if realtime else lockstep_qos()


def record_qos() -> Any:
    """For recorders and observers: reliable, keep-all, transient-local, so nothing is
    dropped while the recorder is busy (the writers keep the last 1000 for late joiners)."""
    return QoSProfile(depth=1000, history=HistoryPolicy.KEEP_ALL,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


@functools.lru_cache(maxsize=8)
def cmd_codec(m: int) -> msgs.ArrayCodec:
    """The :class:`~mmtla_control.messages.ArrayCodec` of ``cmd`` with ``m`` inputs (its
    layout looked up once per size, not at every command)."""
    return msgs.codec(msgs.layout("cmd", u=m))


def unpack_cmd(node: Any, msg: bytes, m: int) -> dict[str, Any] | None:
    """The fields of a serialized ``cmd`` message (a ``raw=True`` subscription), or None
    (counted in ``node.rejected``, logged)."""
    try:
        return cmd_codec(m).decode(msg)
    except msgs.MessageError as exc:
        node.rejected += 1
        node.get_logger().warn(f"rejected command: {exc}")
        return None
