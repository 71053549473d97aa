"""``mmtla-replay BAG``: republish a recorded bag's topics with their original timing,
as ``ros2 bag play`` does.

Examples::

    mmtla-replay out/exp/mmtla/bag --topics encoders,cmd          # drive an EKF node
    mmtla-replay out/exp/mmtla/bag --rate 10 --loop
    mmtla-replay out/exp/mmtla/bag --clock --start-offset 5       # /clock from the bag
    mmtla-replay out/exp/mmtla/bag --remap /trms_mmtla/cmd:=/rig/cmd

Messages are republished unchanged (their serialized bytes) under their recorded
topic names, or under ``--namespace`` (global ones such as ``/diagnostics`` keep their
name), or under the name a ``--remap FROM:=TO`` gives (FROM: the recorded name, or its
name relative to the recorded namespace), spaced by their recorded log times divided by
``--rate``. ``--start-offset S`` starts ``S`` seconds into the bag (earlier messages
are skipped). ``--clock [HZ]`` publishes ``/clock`` (rosgraph_msgs/Clock) at ``HZ`` per
wall-clock second (default 40, as ``ros2 bag play --clock``) carrying the bag's time at
that point of the playback, so nodes with ``use_sim_time`` follow the bag (remap it
with ``--ros-args -r /clock:=...``).

Publishers are reliable and transient-local like the loop's. Before the first message
the replay waits until each selected topic has ``--wait-subscribers`` subscriptions
(default 1) and until they are matched in DDS, not only seen in the graph (the
experiment's readiness rule): its own writer has matched every subscription the graph
shows, and every subscribing node that reports on ``/diagnostics`` (the suite's nodes:
``sub:<topic>``) has matched this publisher from its side. At the end it waits until
every subscriber has acknowledged every message (reliable delivery) before leaving.
Exit codes: 0 done, 2 bad arguments or an unreadable bag, 3 no (matched) subscribers or
messages not acknowledged within ``--timeout``, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

__all__ = ["SubscriberMatching", "main", "parse_remaps", "split_ros_args"]


def parse_remaps(items: list[str]) -> dict[str, str]:
    """``["FROM:=TO", ...]`` as a dict; ValueError naming a malformed rule."""
    out = {}
    for item in items:
        src, sep, dst = item.partition(":=")
        if not sep or not src or not dst:
            raise ValueError(f"--remap {item!r}: expected FROM:=TO")
        out[src] = dst
    return out


class SubscriberMatching:
    """Whether the subscribers of some topics have matched ``node``'s publishers in DDS.

    The experiment's rule (``MatchingWatch``) restricted to the topics replayed: per
    topic, the graph shows at least ``need`` subscriptions, this node's writer has
    matched as many (its own DDS), and every subscribing node that reports on
    ``/diagnostics`` shows ``sub:<topic>`` at least the number of publishers in the
    graph (the reader's side of the match, which only that node's DDS sees).
    """

    def __init__(self, node: Any, pubs: dict[str, Any], need: int) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.node, self.pubs, self.need = node, pubs, need
        self.status: dict[str, dict[str, str]] = {}
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_status, 50)

    def _on_status(self, msg: Any) -> None:
        for st in msg.status:
            self.status[st.name] = {kv.key: kv.value for kv in st.values}

    def _reports(self, name: str, ns: str) -> bool:
        from rclpy.node import NodeNameNonExistentError

        try:
            topics = self.node.get_publisher_names_and_types_by_node(name, ns)
        except NodeNameNonExistentError:  # it left the graph meanwhile
            return False
        return any(t == "/diagnostics" for t, _ in topics)

    def missing(self) -> list[str]:
        """What is not matched yet (empty: every subscriber gets what is published now)."""
        out = []
        for topic, pub in self.pubs.items():
            seen = self.node.count_subscribers(topic)
            if seen < self.need:
                out.append(f"{topic}: the graph shows {seen} of {self.need} subscriptions")
                continue
            if pub.get_subscription_count() < seen:
                out.append(f"{topic}: this publisher matched {pub.get_subscription_count()}"
                           f" of {seen} subscriptions")
            writers = self.node.count_publishers(topic)
            for info in self.node.get_subscriptions_info_by_topic(topic):
                ns = info.node_namespace
                if not ns.startswith("/"):  # its node's name not discovered yet
                    out.append(f"{topic}: a subscription of a node not discovered yet ({ns})")
                    continue
                fq = f"{ns.rstrip('/')}/{info.node_name}"
                if fq == self.node.get_fully_qualified_name() or \
                        not self._reports(info.node_name, ns):
                    continue
                matched = self.status.get(fq, {}).get(f"sub:{topic}")
                if matched is None or int(matched) < writers:
                    out.append(f"{fq} sub:{topic}: matched {matched or 0} of {writers}")
        return out


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """``(own, ros)``: the program's arguments and its ``--ros-args ... [--]`` sections.

    Unlike ``rclpy.utilities.remove_ros_args``, an argument such as ``FROM:=TO`` outside
    ``--ros-args`` stays the program's (rcl would take it for a deprecated remap rule).
    """
    own, ros, inside = [], [], False
    for a in argv:
        if a == "--ros-args":
            inside = True
            ros.append(a)
        elif inside and a == "--":
            inside = False
            ros.append(a)
        else:
            (ros if inside else own).append(a)
    return own, ros


def _read(bag: str, want: set[str] | None, namespace: str | None,
          remap: dict[str, str]) -> tuple[list[tuple[int, str, bytes]], dict[str, str]]:
    """The selected messages ``(log time ns, topic to publish on, bytes)`` and types."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    msgs: list[tuple[int, str, bytes]] = []
    types: dict[str, str] = {}
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, t_ns, raw in reader.messages():
            ns, _, rel = conn.topic.lstrip("/").partition("/")
            if not rel:  # a global topic (/diagnostics): its own name, no namespace
                rel, topic = ns, conn.topic
            else:
                topic = f"{namespace or '/' + ns}/{rel}"
            if want is not None and rel not in want:
                continue
            topic = remap.get(conn.topic, remap.get(rel, topic))
            types[topic] = conn.msgtype
            msgs.append((t_ns, topic, bytes(raw)))
    msgs.sort(key=lambda m: m[0])
    return msgs, types


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.duration import Duration

    from ..nodes.topics import lockstep_qos
    from .recorder import msgtype_of

    args_all = sys.argv if argv is None else ["mmtla-replay", *argv]
    ap = argparse.ArgumentParser(prog="mmtla-replay", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag")
    ap.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    ap.add_argument("--topics", help="comma-separated relative topics (default: all)")
    ap.add_argument("--namespace", help="republish under this namespace instead")
    ap.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                    help="publish the recorded topic FROM (absolute, or relative to the "
                         "recorded namespace) on TO; repeatable")
    ap.add_argument("--clock", type=float, nargs="?", const=40.0, default=None,
                    metavar="HZ", help="publish /clock from the bag's time, HZ times per "
                                       "wall-clock second (default 40)")
    ap.add_argument("--start-offset", type=float, default=0.0, metavar="SEC",
                    help="start SEC seconds after the bag's first message")
    ap.add_argument("--loop", action="store_true", help="start again at the end")
    ap.add_argument("--wait-subscribers", type=int, default=1, metavar="N",
                    help="subscriptions each topic needs before the replay starts")
    ap.add_argument("--timeout", type=float, default=30.0,
                    help="seconds to wait for matched subscribers, and at the end for "
                         "every message to be acknowledged (default 30)")
    own, ros_args = split_ros_args(args_all[1:])
    args = ap.parse_args(own)
    if not args.rate > 0:
        ap.error("--rate must be > 0")
    if args.clock is not None and not args.clock > 0:
        ap.error("--clock must be > 0 Hz")
    if not args.start_offset >= 0:
        ap.error("--start-offset must be >= 0")
    try:
        remap = parse_remaps(args.remap)
    except ValueError as exc:
        ap.error(str(exc))
    want = set(args.topics.split(",")) if args.topics else None
    try:
        msgs, types = _read(args.bag, want, args.namespace, remap)
    except Exception as exc:  # rosbags raises several types for unreadable bags
        print(f"mmtla-replay: cannot read {args.bag}: {exc}", file=sys.stderr)
        return 2
    if not msgs:
        print("mmtla-replay: nothing to replay", file=sys.stderr)
        return 2
    start_ns = msgs[0][0] + int(round(args.start_offset * 1e9))
    if start_ns > msgs[-1][0]:
        print(f"mmtla-replay: --start-offset {args.start_offset} s is past the bag's end "
              f"({(msgs[-1][0] - msgs[0][0]) * 1e-9:.3f} s after its first message)",
              file=sys.stderr)
        return 2
    msgs = [m for m in msgs if m[0] >= start_ns]
    rclpy.init(args=[args_all[0], *ros_args])
    node = rclpy.create_node("mmtla_replay")
    try:
        pubs = {t: node.create_publisher(msgtype_of(tn), t, lockstep_qos())
                for t, tn in types.items()}
        clock_pub = None
        if args.clock is not None:
            from rosgraph_msgs.msg import Clock

            clock_pub = node.create_publisher(Clock, "/clock", lockstep_qos())
        watch = SubscriberMatching(node, pubs, args.wait_subscribers)
        deadline = time.monotonic() + args.timeout
        while missing := watch.missing():
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > deadline:
                print("mmtla-replay: subscribers not matched within "
                      f"{args.timeout} s: {'; '.join(missing)}", file=sys.stderr)
                return 3
        _play(msgs, pubs, clock_pub, start_ns, args.rate, args.clock, args.loop)
        left = [t for t, p in pubs.items()
                if not p.wait_for_all_acked(Duration(seconds=args.timeout))]
        if left:
            print(f"mmtla-replay: not acknowledged by every subscriber within {args.timeout}"
                  f" s: {', '.join(left)}", file=sys.stderr)
            return 3
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _play(msgs: list[tuple[int, str, bytes]], pubs: dict[str, Any], clock_pub: Any,
          start_ns: int, rate: float, clock_hz: float | None, loop: bool) -> None:
    """Publish ``msgs`` at their log times from ``start_ns`` on (scaled by ``rate``), with
    a ``/clock`` of the bag's time every ``1 / clock_hz`` wall-clock seconds."""
    from rosgraph_msgs.msg import Clock

    def tick(bag_ns: int) -> None:
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(int(bag_ns), 1_000_000_000)
        clock_pub.publish(clock)

    period = 1.0 / clock_hz if clock_hz else None
    while True:
        t0 = time.monotonic()
        next_tick = t0
        for t_ns, topic, raw in msgs:
            due = t0 + (t_ns - start_ns) * 1e-9 / rate
            while (now := time.monotonic()) < due:
                if period is not None and now >= next_tick:
                    tick(start_ns + (now - t0) * rate * 1e9)
                    next_tick += period
                wait = due - now if period is None else min(due, next_tick) - now
                time.sleep(max(0.0, min(wait, 0.01)))
            if period is not None and time.monotonic() >= next_tick:
                tick(t_ns)
                next_tick = time.monotonic() + period
            pubs[topic].publish(raw)
        if period is not None:
            tick(msgs[-1][0])  # the bag's end
        if not loop:
            break
