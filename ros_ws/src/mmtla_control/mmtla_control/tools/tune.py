"""``mmtla-tune``: get, list and set parameters of a running node (live tuning).

Examples::

    mmtla-tune /trms/controller gains_yaw "[15.0, 30.0, 15.0]"
    mmtla-tune /trms/controller gains_yaw --get
    mmtla-tune /trms/second_level_weights --list

The value is parsed as YAML (numbers, lists, booleans, strings); an integer given for a
floating-point parameter (``reference.pitch.value 1``) is sent as a float. A value the node
rejects is reported with the node's reason and exit code 1; on a full Jazzy
install ``ros2 param set`` does the same through the same parameter services.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

__all__ = ["main"]


def _to_parameter(name: str, value: Any) -> Any:
    from rclpy.parameter import Parameter

    if isinstance(value, list):
        value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    return Parameter(name, value=value)


def main(argv: list[str] | None = None) -> int:
    import rclpy
    import yaml
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.utilities import remove_ros_args

    args_all = sys.argv if argv is None else ["mmtla-tune", *argv]
    ap = argparse.ArgumentParser(prog="mmtla-tune", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("node", help="fully qualified node name, e.g. /trms/controller")
    ap.add_argument("name", nargs="?", help="parameter name")
    ap.add_argument("value", nargs="?", help="new value (YAML)")
    ap.add_argument("--get", action="store_true", help="print the parameter's value")
    ap.add_argument("--list", action="store_true", help="list the node's parameters")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the node")
    args = ap.parse_args(remove_ros_args(args_all)[1:])
    rclpy.init(args=args_all)
    node = rclpy.create_node("mmtla_tune")
    try:
        client = AsyncParameterClient(node, args.node)
        if not client.wait_for_services(timeout_sec=args.timeout):
            print(f"mmtla-tune: node {args.node} not found (no parameter services)",
                  file=sys.stderr)
            return 2

        def wait(fut: Any) -> Any:
            deadline = time.monotonic() + args.timeout
            while not fut.done():
                rclpy.spin_once(node, timeout_sec=0.05)
                if time.monotonic() > deadline:
                    raise TimeoutError("no answer from the node")
            return fut.result()

        if args.list:
            res = wait(client.list_parameters())
            for n in sorted(res.result.names):
                print(n)
            return 0
        if not args.name:
            ap.error("a parameter name is needed unless --list is given")
        if args.get or args.value is None:
            res = wait(client.get_parameters([args.name]))
            from rclpy.parameter import parameter_value_to_python

            print(parameter_value_to_python(res.values[0]))
            return 0
        value = yaml.safe_load(args.value)
        if isinstance(value, int) and not isinstance(value, bool):
            from rcl_interfaces.msg import ParameterType

            current = wait(client.get_parameters([args.name])).values
            if current and current[0].type == ParameterType.PARAMETER_DOUBLE:
                value = float(value)
        res = wait(client.set_parameters([_to_parameter(args.name, value)]))
        r = res.results[0]
        if not r.successful:
            print(f"mmtla-tune: {args.node} rejected {args.name} = {args.value}: {r.reason}",
                  file=sys.stderr)
            return 1
        print(f"{args.node}: {args.name} = {value}")
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
