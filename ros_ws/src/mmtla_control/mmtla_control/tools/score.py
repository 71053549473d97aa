"""``mmtla-score BAG``: score a recorded experiment from its bag alone.

Reads the reference, the encoder outputs and the commands with ``rosbags``
(MCAP or sqlite3), computes the metrics of Appendix A.5 per output, and prints
them (``--json`` writes the rows in the ``mmtla-sim`` format).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..core.metrics import METRIC_KEYS, tracking_metrics

__all__ = ["main", "read_bag", "score_bag"]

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
    b = read_bag(path)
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
    n = min(len(ref["t"]), len(enc["t"]), len(cmd["t"]))
    if n < 2:
        raise ValueError(f"{path}: fewer than two complete steps recorded")
    m = len(outputs)
    yd = ref["data"][:n, 1:].reshape(n, m, -1)
    names = enc["names"] or list(outputs)
    missing = [o for o in outputs if o not in names]
    if missing:
        raise ValueError(f"{path}: outputs {missing} are not among the encoder joints {names}")
    idx = [names.index(o) for o in outputs]
    y = enc["data"][:n][:, idx]
    u = cmd["data"][:n, 1:1 + m]
    t = cmd["t"][:n]
    res = {}
    for i, o in enumerate(outputs):
        is_step = step_reference if step_reference is not None else \
            bool(np.allclose(yd[:, i, 1:], 0.0))
        res[o] = tracking_metrics(t, y[:, i], yd[:, i, 0], u[:, i], band=band, step=is_step)
    return res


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
    tol = scn.band * float(np.max(np.abs(yd)))
    rec = recovery(ref["t"][:n], y - yd, events, tol)
    return {"recovery": [{k: (round(v, 6) if isinstance(v, float) else v) for k, v in r.items()}
                         for r in rec]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="mmtla-score", description=__doc__)
    ap.add_argument("bag", help="bag directory (MCAP or sqlite3)")
    ap.add_argument("--json", help="write the metric rows to this file")
    ap.add_argument("--band", type=float, default=0.02,
                    help="settling band, a fraction of the reference amplitude (0.02)")
    ap.add_argument("--outputs", help="comma-separated encoder names to score (default: "
                    "the plant's outputs, from the bag's joint names)")
    args = ap.parse_args(argv)
    try:
        res = score_bag(args.bag, band=args.band,
                        outputs=tuple(args.outputs.split(",")) if args.outputs else None)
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
