"""``mmtla-tune``: list, get, set and dump the parameters of running nodes (live tuning).

A small ``ros2 param`` for this suite, over the same standard parameter services::

    mmtla-tune list /trms_mmtla/controller              # names, types, ranges, descriptions
    mmtla-tune get  /trms_mmtla/controller gains_yaw
    mmtla-tune set  /trms_mmtla/controller gains_yaw "[15.0, 30.0, 15.0]"
    mmtla-tune dump /trms_mmtla/controller /trms_mmtla/second_level_weights > tuned.yaml

``set`` parses the value as YAML (numbers, lists, booleans, strings); an integer given for
a floating-point parameter (``reference.pitch.value 1``) is sent as a float. A value the
node rejects is reported with the node's reason (exit 1). ``dump`` writes a ROS 2 params
file (``<node>: {ros__parameters: {...}}``) of the nodes' tunable parameters (``--all``:
every parameter, read-only ones too) that ``mmtla-experiment --params FILE`` and a node's
``--ros-args --params-file FILE`` accept. An unknown parameter name is an error naming the
node and the closest names it has. The older forms ``mmtla-tune NODE NAME VALUE``,
``mmtla-tune NODE NAME --get`` and ``mmtla-tune NODE --list`` still work.

Exit codes: 0 done, 1 refused by the node, 2 bad input (no such node or parameter),
3 the node did not answer within ``--timeout`` (a list, describe or get is asked again
every 2 s; a set is sent once).
"""

from __future__ import annotations

import argparse
import difflib
import sys
from typing import Any

from .param_queries import ask, wait

__all__ = ["TuneError", "closest_names", "dump_document", "main", "parameter_of"]

COMMANDS = ("list", "get", "set", "dump")
#: parameters every node has that a dump leaves out (they belong to the run, not the tuning)
NOT_DUMPED = ("use_sim_time",)


class TuneError(ValueError):
    """Bad input: a node or parameter that does not exist (exit code 2)."""


def closest_names(name: str, names: list[str], n: int = 3) -> list[str]:
    """The names most like ``name`` (difflib), for 'did you mean' errors."""
    close = difflib.get_close_matches(name, names, n=n, cutoff=0.4)
    return close or [m for m in names if name.split(".")[0] in m][:n]


def unknown_parameter(node: str, name: str, names: list[str]) -> TuneError:
    close = closest_names(name, sorted(names))
    hint = f"; closest: {', '.join(close)}" if close else ""
    return TuneError(f"{node} has no parameter {name!r}{hint} (mmtla-tune list {node})")


def dump_document(values: dict[str, dict[str, Any]]) -> str:
    """A ROS 2 params file (YAML) of ``{node: {name: value}}``, dotted names nested."""
    import yaml

    doc: dict[str, Any] = {}
    for node, params in values.items():
        tree: dict[str, Any] = {}
        for name in sorted(params):
            *parents, leaf = name.split(".")
            d = tree
            for p in parents:
                d = d.setdefault(p, {})
            d[leaf] = params[name]
        doc[node] = {"ros__parameters": tree}
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def parameter_of(name: str, value: Any) -> Any:
    """An rclpy Parameter of ``value``; integers in a list sent as floats."""
    from rclpy.parameter import Parameter

    if isinstance(value, list):
        value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    return Parameter(name, value=value)


_TYPE_NAMES = {1: "bool", 2: "integer", 3: "double", 4: "string", 5: "byte array",
               6: "bool array", 7: "integer array", 8: "double array", 9: "string array"}


def _describe(d: Any) -> str:
    kind = _TYPE_NAMES.get(int(d.type), "not set")
    rng = ""
    if d.floating_point_range:
        r = d.floating_point_range[0]
        rng = f" in [{r.from_value:g}, {r.to_value:g}]"
    elif d.integer_range:
        r = d.integer_range[0]
        rng = f" in [{r.from_value}, {r.to_value}]"
    access = "read-only" if d.read_only else "tunable"
    text = f" {d.description}" if d.description else ""
    return f"{d.name}  ({kind}{rng}, {access}){text}"


class _Client:
    """Parameter service calls to one node, each waited for with a deadline.

    ``client`` is an ``AsyncParameterClient`` of ``target`` and ``spin`` spins the node
    that owns it once; :meth:`found` builds one for a node that is there.
    """

    def __init__(self, client: Any, spin: Any, target: str, timeout: float) -> None:
        self.client, self._spin, self.target, self.timeout = client, spin, target, timeout

    @classmethod
    def found(cls, node: Any, target: str, timeout: float) -> _Client:
        """The client of ``target``'s parameter services, once they are found: a node
        that is not there is bad input (TuneError, exit 2), not an unanswered query."""
        import rclpy
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(node, target)
        if not client.wait_for_services(timeout_sec=timeout):
            raise TuneError(f"node {target} not found (no parameter services within "
                            f"{timeout:g} s)")
        return cls(client, lambda: rclpy.spin_once(node, timeout_sec=0.05), target, timeout)

    def wait(self, fut: Any) -> Any:
        """A call sent once (set), waited for (:func:`.param_queries.wait`)."""
        return wait(self._spin, fut, self.target, self.timeout)

    def ask(self, call: Any) -> Any:
        """A query (list, describe, get), asked again until answered
        (:func:`.param_queries.ask`)."""
        return ask(self._spin, self.client, call, self.target, self.timeout)

    def names(self) -> list[str]:
        return sorted(self.ask(lambda cl: cl.list_parameters()).result.names)

    def check(self, name: str) -> None:
        names = self.names()
        if name not in names:
            raise unknown_parameter(self.target, name, names)

    def describe(self, names: list[str]) -> list[Any]:
        return list(self.ask(lambda cl: cl.describe_parameters(names)).descriptors)

    def get(self, names: list[str]) -> list[Any]:
        from rclpy.parameter import parameter_value_to_python

        return [parameter_value_to_python(v)
                for v in self.ask(lambda cl: cl.get_parameters(names)).values]

    def set(self, name: str, value: Any) -> Any:
        return self.wait(self.client.set_parameters([parameter_of(name, value)])).results[0]


def _legacy(argv: list[str]) -> list[str]:
    """``NODE NAME VALUE`` / ``NODE NAME --get`` / ``NODE --list`` -> the command forms."""
    front: list[str] = []
    argv = list(argv)
    while argv and argv[0].startswith("--timeout"):  # the shared option, before a command
        front += argv[:1 if "=" in argv[0] else 2]
        argv = argv[len(front):]
    if "--timeout" in argv[1:]:
        i = argv.index("--timeout")
        front += argv[i:i + 2]
        argv = argv[:i] + argv[i + 2:]
    if not argv or argv[0] in COMMANDS or argv[0].startswith("-"):
        return front + argv
    rest = [a for a in argv if a not in ("--get", "--list")]
    if "--list" in argv:
        return [*front, "list", *rest]
    if "--get" in argv or len(rest) == 2:
        return [*front, "get", *rest]
    return [*front, "set", *rest]


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mmtla-tune", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--timeout", type=float, default=10.0,
                    help="seconds to wait for a node and for each answer (10)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("list", help="the node's parameters: type, range, tunable or not")
    p.add_argument("node", help="fully qualified node name, e.g. /trms_mmtla/controller")
    p = sub.add_parser("get", help="print a parameter's value")
    p.add_argument("node")
    p.add_argument("name")
    p = sub.add_parser("set", help="set a parameter (YAML value)")
    p.add_argument("node")
    p.add_argument("name")
    p.add_argument("value")
    p = sub.add_parser("dump", help="write a params file of the nodes' parameters")
    p.add_argument("nodes", nargs="+")
    p.add_argument("--all", action="store_true",
                   help="every parameter, read-only ones too (default: tunable ones)")
    p.add_argument("--output", "-o", help="write to this file (default: standard output)")
    return ap


def _run(args: argparse.Namespace, node: Any) -> int:
    import yaml

    if args.cmd == "dump":
        values: dict[str, dict[str, Any]] = {}
        for target in args.nodes:
            c = _Client.found(node, target, args.timeout)
            names = [n for n in c.names() if n not in NOT_DUMPED]
            if not args.all:
                names = [d.name for d in c.describe(names) if not d.read_only]
            values[target] = dict(zip(names, c.get(names))) if names else {}
        text = dump_document(values)
        if args.output:
            with open(args.output, "w") as f:
                f.write(text)
        else:
            sys.stdout.write(text)
        return 0
    c = _Client.found(node, args.node, args.timeout)
    if args.cmd == "list":
        for d in c.describe(c.names()):
            print(_describe(d))
        return 0
    c.check(args.name)
    if args.cmd == "get":
        print(c.get([args.name])[0])
        return 0
    try:
        value = yaml.safe_load(args.value)
    except yaml.YAMLError as exc:
        raise TuneError(f"{args.name}: value {args.value!r} is not YAML: {exc}") from None
    if isinstance(value, int) and not isinstance(value, bool):
        from rcl_interfaces.msg import ParameterType

        if c.describe([args.name])[0].type == ParameterType.PARAMETER_DOUBLE:
            value = float(value)
    r = c.set(args.name, value)
    if not r.successful:
        print(f"mmtla-tune: {args.node} rejected {args.name} = {args.value}: {r.reason}",
              file=sys.stderr)
        return 1
    print(f"{args.node}: {args.name} = {value}")
    return 0


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.utilities import remove_ros_args

    args_all = sys.argv if argv is None else ["mmtla-tune", *argv]
    args = _parser().parse_args(_legacy(remove_ros_args(args_all)[1:]))
    rclpy.init(args=args_all)
    node = rclpy.create_node("mmtla_tune")
    try:
        return _run(args, node)
    except TuneError as exc:
        print(f"mmtla-tune: {exc}", file=sys.stderr)
        return 2
    except TimeoutError as exc:
        print(f"mmtla-tune: {exc}", file=sys.stderr)
        return 3
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
