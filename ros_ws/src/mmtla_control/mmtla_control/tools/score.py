"""``mmtla-score BAG``: score a recorded experiment from its bag alone.

Reads the reference, the encoder outputs and the commands with ``rosbags``
(MCAP or sqlite3), computes the metrics of Appendix A.5 per output, and prints
them (``--json`` writes the rows in the ``mmtla-sim`` format).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..core.metrics import METRIC_KEYS, tracking_metrics

__all__ = ["bag_series", "live_changes", "main", "parameter_event", "read_bag", "score_bag",
           "score_segments"]

def _numeric_rows(rows: list[Any]) -> bool:
    """Rows of numbers (stacked into an array) rather than lists of status tuples."""
    return not rows or isinstance(rows[0], np.ndarray)


def read_bag(path: str | Path) -> dict[str, Any]:
    """Arrays of a lockstep bag: per topic, steps and values (sorted by step)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, Any] = {}
    with AnyReader([Path(path)], default_typestore=store) as reader:
        for conn, t_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            rel = conn.topic.split("/", 2)[-1]
            d = out.setdefault(rel, {"t": [], "data": [], "names": None, "labels": None})
            d["t"].append(t_ns * 1e-9)
            if conn.msgtype.endswith("JointState"):
                d["data"].append(np.asarray(msg.position, dtype=float))
                d["names"] = list(msg.name)
            elif conn.msgtype.endswith("Clock"):
                d["data"].append(np.array([msg.clock.sec + 1e-9 * msg.clock.nanosec]))
            elif conn.msgtype.endswith("DiagnosticArray"):  # (name, level, message) rows
                d["data"].append([(st.name, int(st.level), st.message) for st in msg.status])
            elif conn.msgtype.endswith("ParameterEvent"):
                d["data"].append(parameter_event(msg))
            else:
                d["data"].append(np.asarray(msg.data, dtype=float))
                d["labels"] = [(dim.label, int(dim.size)) for dim in msg.layout.dim]
        ns = {c.topic.rsplit("/", 1)[0] for c in reader.connections if c.topic.endswith("/cmd")}
    for d in out.values():
        order = np.argsort(np.asarray(d["t"]), kind="stable")
        d["t"] = np.asarray(d["t"])[order]
        d["data"] = (np.asarray(d["data"])[order] if _numeric_rows(d["data"])
                     else [d["data"][i] for i in order])
    out["_namespace"] = sorted(ns)[0] if ns else ""
    return out


def _outputs_of_joints() -> dict[tuple[str, ...], tuple[str, ...]]:
    """Plant joints (encoder names, in order) -> controlled outputs, from the registry."""
    from ..registry import PLANTS

    return {p.joints: p.outputs for p in PLANTS.values() if p.joints}


def score_bag(path: str | Path, band: float = 0.02, step_reference: bool | None = None,
              outputs: tuple[str, ...] | None = None) -> dict[str, dict[str, Any]]:
    """Metrics per output from the bag's reference, encoders and commands.

    ``outputs`` defaults to the plant's controlled outputs, told by the encoder joint
    names in the bag (TRMS: pitch, yaw; helicopter: elevation, travel).
    """
    t, series = bag_series(read_bag(path), path, step_reference, outputs)
    return {o: tracking_metrics(t, y, yd, u, band=band, step=step)
            for o, (y, yd, u, step) in series.items()}


def bag_series(b: dict[str, Any], path: str | Path, step_reference: bool | None = None,
               outputs: tuple[str, ...] | None = None
               ) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, bool]]]:
    """Times and, per output, ``(y, y_d, u, step_reference)`` of a bag read by
    :func:`read_bag` (the complete steps only)."""
    for need in ("reference", "encoders", "cmd"):
        if need not in b:
            raise ValueError(f"{path}: the bag has no {need!r} topic")
    ref, enc, cmd = b["reference"], b["encoders"], b["cmd"]
    if outputs is None:
        joints = tuple(enc["names"] or ())
        known = _outputs_of_joints()
        if joints not in known:
            raise ValueError(f"{path}: encoder joints {list(joints)} are not of a known plant;"
                             " name the outputs (--outputs)")
        outputs = known[joints]
    m = len(outputs)
    names = enc["names"] or list(outputs)
    missing = [o for o in outputs if o not in names]
    if missing:
        raise ValueError(f"{path}: outputs {missing} are not among the encoder joints {names}")
    idx = [names.index(o) for o in outputs]
    n = min(len(ref["t"]), len(enc["t"]), len(cmd["t"]))
    if "debug/applied" in b and not _lockstep_like(b, n, m):
        return _realtime_series(b, path, outputs, idx, step_reference)
    if n < 2:
        raise ValueError(f"{path}: fewer than two complete steps recorded")
    yd = ref["data"][:n, 1:].reshape(n, m, -1)
    y = enc["data"][:n][:, idx]
    u = cmd["data"][:n, 1:1 + m]
    series = {}
    for i, o in enumerate(outputs):
        is_step = step_reference if step_reference is not None else \
            bool(np.allclose(yd[:, i, 1:], 0.0))
        series[o] = (y[:, i], yd[:, i, 0], u[:, i], is_step)
    return cmd["t"][:n], series


def _lockstep_like(b: dict[str, Any], n: int, m: int) -> bool:
    """Every step 0..n-1 has its reference and command, and the plant applied each
    command over its own step (a lockstep bag, or a real-time one that missed nothing)."""
    ref, cmd, app = b["reference"], b["cmd"], b["debug/applied"]
    steps = np.arange(n)
    return (len(app["t"]) >= n and np.array_equal(ref["data"][:n, 0], steps)
            and np.array_equal(cmd["data"][:n, 0], steps)
            and np.array_equal(app["data"][:n, 0], steps)
            and np.array_equal(app["data"][:n, 1:1 + m], cmd["data"][:n, 1:1 + m]))


def _realtime_series(b: dict[str, Any], path: str | Path, outputs: tuple[str, ...],
                     idx: list[int], step_reference: bool | None
                     ) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray,
                                                             bool]]]:
    """The series of a real-time bag, whose commands and references have gaps (steps the
    loop skipped): every period the plant applied (``debug/applied``: the voltage it
    held, the newest command or zero volts), its encoder sample of that step, and the
    reference of the newest step the controller computed at or before it (the one in
    force then; before the first, the first)."""
    ref, enc, app = b["reference"], b["encoders"], b["debug/applied"]
    m = len(outputs)
    steps = app["data"][:, 0].astype(int)
    dt = float(np.median(np.diff(app["t"]) / np.diff(steps))) if len(steps) > 1 else 0.0
    enc_steps = np.rint(enc["t"] / dt).astype(int) if dt > 0 else np.zeros(0, int)
    keep = np.isin(steps, enc_steps)
    steps = steps[keep]
    if len(steps) < 2 or len(ref["t"]) == 0:
        raise ValueError(f"{path}: fewer than two complete steps recorded")
    y = enc["data"][np.searchsorted(enc_steps, steps)][:, idx]
    u = app["data"][keep, 1:1 + m]
    ref_steps = ref["data"][:, 0].astype(int)
    at = np.clip(np.searchsorted(ref_steps, steps, side="right") - 1, 0, None)
    yd = ref["data"][at, 1:].reshape(len(steps), m, -1)
    series = {}
    for i, o in enumerate(outputs):
        is_step = step_reference if step_reference is not None else \
            bool(np.allclose(yd[:, i, 1:], 0.0))
        series[o] = (y[:, i], yd[:, i, 0], u[:, i], is_step)
    return steps * dt, series


def bag_recovery(path: str | Path, scn: Any, output: str) -> dict[str, Any]:
    """Recovery of the true ``output`` (``debug/true_state``) from each plant fault of the
    scenario ``scn``, as in ``mmtla-sim`` rows (``{}`` when it has no faults)."""
    from ..core.metrics import recovery

    events = scn.events()
    if not events:
        return {}
    b = read_bag(path)
    true, ref = b["debug/true_state"], b["reference"]
    n = min(len(true["t"]), len(ref["t"]))
    i = scn.outputs.index(output)
    m = len(scn.outputs)
    y = true["data"][:n, 1 + scn.spec.output_states[i]]
    yd = ref["data"][:n, 1:].reshape(n, m, -1)[:, i, 0]
    t = ref["t"][:n]
    if not (np.array_equal(true["data"][:n, 0], np.arange(n))
            and np.array_equal(ref["data"][:n, 0], np.arange(n))):
        # a real-time bag: the true state of each step it has, against the reference in
        # force then (of the newest step the controller computed)
        steps = true["data"][:, 0].astype(int)
        at = np.clip(np.searchsorted(ref["data"][:, 0].astype(int), steps, side="right") - 1,
                     0, None)
        y = true["data"][:, 1 + scn.spec.output_states[i]]
        yd = ref["data"][at, 1:].reshape(len(steps), m, -1)[:, i, 0]
        t = steps * scn.control_period
    tol = scn.band * float(np.max(np.abs(yd)))
    rec = recovery(t, y - yd, events, tol)
    return {"recovery": [{k: (round(v, 6) if isinstance(v, float) else v) for k, v in r.items()}
                         for r in rec]}


_VALUE_FIELDS = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value",
                 5: "byte_array_value", 6: "bool_array_value", 7: "integer_array_value",
                 8: "double_array_value", 9: "string_array_value"}


def parameter_event(msg: Any) -> dict[str, Any]:
    """A ``rcl_interfaces/msg/ParameterEvent`` as ``{node, new, changed}``, values in
    Python types (lists for arrays)."""
    def value(p: Any) -> Any:
        field = _VALUE_FIELDS.get(int(p.value.type))
        v = getattr(p.value, field) if field else None
        return v.tolist() if hasattr(v, "tolist") else (list(v) if isinstance(v, tuple) else v)

    return {"node": msg.node, "new": {p.name: value(p) for p in msg.new_parameters},
            "changed": {p.name: value(p) for p in msg.changed_parameters}}


def live_changes(b: dict[str, Any], dt: float) -> tuple[dict[str, dict[str, Any]],
                                                         list[dict[str, Any]]]:
    """The run's parameters from a bag read by :func:`read_bag`.

    Returns the nodes' tunable values at the start (``{node: {name: value}}``, from the
    ``parameter_changes`` each loop node publishes before its first step) and every live
    change, in order, as ``{node, parameter, old, new, t, step}``: ``step`` is the first
    control step computed with the new value (the node publishes the change with that
    step's time), ``old`` the value before it.
    """
    rec = b.get("parameter_changes")
    initial: dict[str, dict[str, Any]] = {}
    changes: list[dict[str, Any]] = []
    if rec is None:
        return initial, changes
    current: dict[str, dict[str, Any]] = {}
    for t, ev in zip(rec["t"], rec["data"]):
        node = ev["node"]
        if ev["new"]:
            initial.setdefault(node, {}).update(ev["new"])
            current.setdefault(node, {}).update(ev["new"])
        for name, new in ev["changed"].items():
            changes.append({"node": node, "parameter": name,
                            "old": current.get(node, {}).get(name), "new": new,
                            "t": round(float(t), 9), "step": int(round(float(t) / dt))})
            current.setdefault(node, {})[name] = new
    return initial, changes


def score_segments(path: str | Path, band: float = 0.02,
                   outputs: tuple[str, ...] | None = None) -> list[dict[str, Any]]:
    """Metrics per output of each stretch of the run between two live changes.

    One segment ``[step_i, step_{i+1})`` per distinct step at which a change took effect
    (the first from step 0), each ``{"from_step", "to_step", "t0", "t1", "changes",
    "metrics": {output: metrics}}``; with no live change, one segment, equal to
    :func:`score_bag`. A segment's step-response metrics (overshoot, settling) are those
    of the response within the segment, against the reference within it.
    """
    b = read_bag(path)
    t, series = bag_series(b, path, None, outputs)
    dt = float(np.median(np.diff(t)))
    _, changes = live_changes(b, dt)
    k0 = int(round(t[0] / dt))
    cuts = sorted({c["step"] - k0 for c in changes if 0 < c["step"] - k0 < t.size})
    bounds = [0, *cuts, t.size]
    segs = []
    for a, z in itertools.pairwise(bounds):
        if z - a < 2:
            continue
        mets = {o: tracking_metrics(t[a:z], y[a:z], yd[a:z], u[a:z], band=band, step=step)
                for o, (y, yd, u, step) in series.items()}
        segs.append({"from_step": a + k0, "to_step": z + k0, "t0": float(t[a]),
                     "t1": float(t[z - 1]),
                     "changes": [c for c in changes if c["step"] == a + k0],
                     "metrics": mets})
    return segs


def _print_segments(segs: list[dict[str, Any]], json_path: str | None) -> int:
    """One table per output: a column per segment, a line per metric (as mmtla-sim)."""
    from .sim_cli import format_table

    outputs = list(segs[0]["metrics"]) if segs else []
    for o in outputs:
        rows = []
        for s in segs:
            what = "; ".join(f"{c['node'].rsplit('/', 1)[-1]}.{c['parameter']} = {c['new']}"
                             for c in s["changes"]) or "as started"
            rows.append({"label": f"steps {s['from_step']}-{s['to_step'] - 1}: {what}",
                         "metrics": {k: s["metrics"][o][k] for k in METRIC_KEYS},
                         "thesis": None})
        print(format_table(rows, f"{o}, by segment between live changes"))
        print()
    if json_path:
        Path(json_path).write_text(json.dumps(
            [{**{k: v for k, v in s.items() if k != "metrics"},
              "metrics": {o: {k: s["metrics"][o][k] for k in METRIC_KEYS} for o in outputs}}
             for s in segs], indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="mmtla-score", description=__doc__)
    ap.add_argument("bag", help="bag directory (MCAP or sqlite3)")
    ap.add_argument("--json", help="write the metric rows to this file")
    ap.add_argument("--band", type=float, default=0.02,
                    help="settling band, a fraction of the reference amplitude (0.02)")
    ap.add_argument("--outputs", help="comma-separated encoder names to score (default: "
                    "the plant's outputs, from the bag's joint names)")
    ap.add_argument("--segments", action="store_true",
                    help="score each stretch between two live parameter changes (recorded "
                         "in the bag's parameter_changes) separately: one table per segment")
    args = ap.parse_args(argv)
    outputs = tuple(args.outputs.split(",")) if args.outputs else None
    try:
        if args.segments:
            return _print_segments(score_segments(args.bag, band=args.band, outputs=outputs),
                                   args.json)
        res = score_bag(args.bag, band=args.band, outputs=outputs)
    except (ValueError, FileNotFoundError) as exc:
        print(f"mmtla-score: {exc}", file=sys.stderr)
        return 2
    rows = [{"output": o, "metrics": {k: met[k] for k in METRIC_KEYS}} for o, met in res.items()]
    for r in rows:
        print(r["output"], " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                    for k, v in r["metrics"].items()))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
