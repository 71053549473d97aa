"""``mmtla-start``: start a plant node's run through its ``start`` service.

Examples::

    mmtla-start /trms/start            # a plant started by hand, lockstep or real time
    mmtla-start /trms/start --timeout 60
    mmtla-start /rig/start --no-wait-loop   # a plant alone, or other nodes than the loop

The plant (``trms-plant``, ``heli-plant``) waits for a call of its ``start`` service
(std_srvs/Trigger) before it publishes the first sample, so that every node can be up
and matched first. The wheels carry no ``ros2`` CLI, so this is the venv's
``ros2 service call /trms/start std_srvs/srv/Trigger``, and more: before the call it waits
until the loop under the service's namespace (EKF, bank, weights, controller) has matched
every link, as each node's own DDS reports it on ``/diagnostics`` (what
``mmtla-experiment`` waits for), so the first sample reaches every node. An unanswered
call is repeated (a response can be lost while the plant has not yet matched this
client's reader). Exit code 0 when the plant started (its answer is printed), 1 when it
refused (already running), 2 when no such service answered, or the loop was not ready,
within the timeout.
"""

from __future__ import annotations

import argparse
import sys
import time

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.utilities import remove_ros_args
    from std_srvs.srv import Trigger

    from ..nodes.matching import loop_watch
    from ..nodes.start_service import call_start

    args_all = sys.argv if argv is None else ["mmtla-start", *argv]
    ap = argparse.ArgumentParser(prog="mmtla-start", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("service", help="the plant's start service, e.g. /trms/start")
    ap.add_argument("--timeout", type=float, default=30.0,
                    help="seconds to wait for the service, the loop and the answer (each)")
    ap.add_argument("--no-wait-loop", action="store_true",
                    help="call at once, without waiting for the loop's nodes to match")
    args = ap.parse_args(remove_ros_args(args_all)[1:])
    rclpy.init(args=args_all)
    node = rclpy.create_node("mmtla_start")
    try:
        client = node.create_client(Trigger, args.service)
        if not client.wait_for_service(timeout_sec=args.timeout):
            print(f"mmtla-start: no service {args.service} (is the plant running, in this "
                  "ROS_DOMAIN_ID?)", file=sys.stderr)
            return 2
        if not args.no_wait_loop:
            watch = loop_watch(node, args.service.rsplit("/", 1)[0])
            deadline = time.monotonic() + args.timeout
            while watch.missing() and time.monotonic() < deadline:
                rclpy.spin_once(node, timeout_sec=0.05)
            if watch.missing():
                print(f"mmtla-start: the loop is not ready within {args.timeout:g} s, "
                      f"missing: {', '.join(watch.missing())} (--no-wait-loop to start "
                      "anyway)", file=sys.stderr)
                return 2
        try:
            message = call_start(client, lambda: rclpy.spin_once(node, timeout_sec=0.05),
                               lambda: False, timeout=args.timeout)
        except RuntimeError as exc:  # the plant's reason (already running, ...)
            print(f"mmtla-start: {args.service}: {exc}", file=sys.stderr)
            return 1
        except TimeoutError:
            print(f"mmtla-start: no answer from {args.service}", file=sys.stderr)
            return 2
        print(f"{args.service}: {message}")
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
