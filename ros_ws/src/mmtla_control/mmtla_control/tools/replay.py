"""``mmtla-replay BAG``: republish a recorded bag's topics with their original timing.

Examples::

    mmtla-replay out/exp/mmtla/bag --topics encoders,cmd          # drive an EKF node
    mmtla-replay out/exp/mmtla/bag --rate 10 --loop

Messages are republished unchanged (their serialized bytes) under their recorded
topic names (or under ``--namespace``; global ones such as ``/diagnostics`` keep their
name), spaced by their recorded time stamps
divided by ``--rate``. Publishers are reliable and transient-local like the
loop's, and the replay waits until every selected topic has a subscriber
(``--wait-subscribers``, default 1) before it starts.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.utilities import remove_ros_args
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from ..nodes.topics import lockstep_qos
    from .recorder import msgtype_of

    args_all = sys.argv if argv is None else ["mmtla-replay", *argv]
    ap = argparse.ArgumentParser(prog="mmtla-replay", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag")
    ap.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    ap.add_argument("--topics", help="comma-separated relative topics (default: all)")
    ap.add_argument("--namespace", help="republish under this namespace instead")
    ap.add_argument("--loop", action="store_true", help="start again at the end")
    ap.add_argument("--wait-subscribers", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=30.0)
    args = ap.parse_args(remove_ros_args(args_all)[1:])
    if not args.rate > 0:
        ap.error("--rate must be > 0")
    store = get_typestore(Stores.ROS2_JAZZY)
    want = set(args.topics.split(",")) if args.topics else None
    msgs: list[tuple[int, str, bytes]] = []
    types: dict[str, str] = {}
    try:
        with AnyReader([Path(args.bag)], default_typestore=store) as reader:
            for conn, t_ns, raw in reader.messages():
                ns, _, rel = conn.topic.lstrip("/").partition("/")
                if not rel:  # a global topic (/diagnostics): its own name, no namespace
                    rel, topic = ns, conn.topic
                else:
                    topic = f"{args.namespace or '/' + ns}/{rel}"
                if want is not None and rel not in want:
                    continue
                types[topic] = conn.msgtype
                msgs.append((t_ns, topic, bytes(raw)))
    except Exception as exc:  # rosbags raises several types for unreadable bags
        print(f"mmtla-replay: cannot read {args.bag}: {exc}", file=sys.stderr)
        return 2
    if not msgs:
        print("mmtla-replay: nothing to replay", file=sys.stderr)
        return 2
    msgs.sort(key=lambda m: m[0])
    rclpy.init(args=args_all)
    node = rclpy.create_node("mmtla_replay")
    try:
        pubs = {t: node.create_publisher(msgtype_of(tn), t, lockstep_qos())
                for t, tn in types.items()}
        deadline = time.monotonic() + args.timeout
        while any(p.get_subscription_count() < args.wait_subscribers for p in pubs.values()):
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > deadline:
                print("mmtla-replay: no subscribers", file=sys.stderr)
                return 3
        while True:
            t0_bag, t0 = msgs[0][0], time.monotonic()
            for t_ns, topic, raw in msgs:
                due = t0 + (t_ns - t0_bag) * 1e-9 / args.rate
                while (wait := due - time.monotonic()) > 0:
                    time.sleep(min(wait, 0.01))
                pubs[topic].publish(raw)
            if not args.loop:
                break
        time.sleep(0.5)  # let the last messages leave
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
