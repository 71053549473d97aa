"""Per-hop timing of the real-time loop: where the sample-to-command latency goes.

``MMTLA_TRACE_DIR=DIR`` (a developer aid, like ``MMTLA_PROFILE_DIR``): every node
records the ``CLOCK_MONOTONIC`` time at which each message of each of its topics
arrived (``in:<topic>``) and each message it published left (``out:<topic>``), and
writes them to ``DIR/<node>.json`` when it exits. The clock is system-wide, so the
times of different processes on one machine compare directly. The cost is one
``time.monotonic()`` and one list append per message, and the message's step key
(``step@in:<topic>``, ``step@out:<topic>``: the first value of a ``Float64MultiArray``,
the stamp in seconds of a ``JointState``; read from the serialized bytes of a raw
message, 10-20 us on the 2-core VM).

In lockstep the messages of one publisher are delivered reliably and in order, so the
i-th message of a loop topic is the one of step i (the plant publishes the sample of
step 0 when it starts; the bank the models of step 0 with the estimate of step 0). In
real time a node skips samples and a best-effort keep-last-1 reader drops superseded
ones, so the i-th message is not the i-th step: given the control period ``dt``,
:func:`critical_path` pairs the messages by their step keys instead and marks the hops
a step never reached (NaN), and :func:`attribute_misses` names where each command that
never came was lost. From the traces
:func:`critical_path` splits the latency of every step into the hops of the path
sample -> EKF -> controller -> plant (the exact sum is the latency the plant measures)
and :func:`attribute_misses` tells, for each missed period, whether the loop was too
slow (and in which hop) or the sample itself went out late (the plant's timer fired
late and left the loop less than a period). The analysis is ROS-free.
"""

from __future__ import annotations

import json
import math
import os
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ENV", "HOPS", "LOST_AT", "Tracer", "attribute_misses", "critical_path", "dump_from_env",
           "hop_table", "load_traces", "step_key", "tracer_from_env"]

ENV = "MMTLA_TRACE_DIR"

#: The hops of the sample-to-command path, in order (names as printed).
HOPS = ("sample -> EKF", "EKF", "EKF -> controller", "controller waits for theta_s",
        "controller", "controller -> plant")


#: Where a step's command was lost, by the first series of the path without that step.
LOST_AT = ("sample never reached the EKF", "EKF published no estimate",
           "estimate never reached the controller", "controller published no command",
           "command never reached the plant")


def step_key(msg: Any, stamped: bool = False) -> float:
    """The step key of a loop message (its object or serialized bytes): the first value
    of a ``Float64MultiArray`` (the step), the header stamp in seconds of a message
    with one (``JointState``; for bytes, ``stamped`` says it is one), NaN for anything
    else."""
    if isinstance(msg, (bytes, bytearray, memoryview)):
        raw = bytes(msg)
        try:
            if stamped:
                sec, nsec = struct.unpack_from("<iI", raw, 4)
                return sec + 1e-9 * nsec
            return _raw_step_key(raw)
        except (struct.error, ValueError, IndexError):
            return float("nan")
    header = getattr(msg, "header", None)
    if header is not None:
        return header.stamp.sec + 1e-9 * header.stamp.nanosec
    data = getattr(msg, "data", None)
    try:
        return float(data[0]) if data is not None and len(data) else float("nan")
    except (TypeError, ValueError):
        return float("nan")


def _raw_step_key(raw: bytes) -> float:
    """The first value of a ``Float64MultiArray`` in little-endian CDR bytes."""
    body = 4  # after the encapsulation header; alignment counted from here
    ndim = struct.unpack_from("<I", raw, body)[0]
    if ndim > 64:
        raise ValueError("not a Float64MultiArray layout")
    # the dims (label, size, stride), data_offset, the length of data, data at 8
    off = 4
    for _ in range(ndim):
        n = struct.unpack_from("<I", raw, body + off)[0]
        off += 4 + n
        off += -off % 4
        off += 8
    off += 4  # data_offset
    count = struct.unpack_from("<I", raw, body + off)[0]
    off += 4
    off += -off % 8
    if count == 0:
        return float("nan")
    return struct.unpack_from("<d", raw, body + off)[0]


class Tracer:
    """Times and step keys of every message a node takes and sends, by topic
    (``in:``/``out:``; ``step@in:``/``step@out:``)."""

    def __init__(self) -> None:
        self.times: dict[str, list[float]] = {}

    def timed(self, key: str, fn: Callable[[Any], Any]) -> Callable[[Any], Any]:
        """``fn`` that first appends the time to the series ``key`` (``in:/ns/topic``
        for a callback, ``out:/ns/topic`` for a publish) and the message's
        :func:`step_key` to ``step@`` + ``key``."""
        series = self.times.setdefault(key, [])
        steps = self.times.setdefault("step@" + key, [])
        now = time.monotonic
        stamped = key.endswith("/encoders")  # the loop's one JointState topic

        def traced(msg: Any) -> Any:
            series.append(now())
            steps.append(step_key(msg, stamped))
            return fn(msg)

        return traced

    def install(self, node: Any) -> None:
        """Wrap every subscription callback and publisher of ``node`` (an rclpy node),
        before it is added to an executor."""
        for sub in node.subscriptions:
            sub.callback = self.timed("in:" + sub.topic_name, sub.callback)
        for pub in node.publishers:
            pub.publish = self.timed("out:" + pub.topic_name, pub.publish)

    def dump(self, path: str | os.PathLike[str]) -> None:
        Path(path).write_text(json.dumps(
            {k: [None if isinstance(x, float) and math.isnan(x) else x for x in v]
             for k, v in self.times.items()}))


def tracer_from_env() -> Tracer | None:
    return Tracer() if os.environ.get(ENV) else None


def dump_from_env(tracer: Tracer | None, node_name: str) -> None:
    if tracer is not None:
        tracer.dump(Path(os.environ[ENV]) / f"{node_name}.json")


def load_traces(directory: str | os.PathLike[str]) -> dict[str, dict[str, np.ndarray]]:
    """``{node name: {"in:/ns/topic" | "out:/ns/topic": times (s)}}`` from a trace dir."""
    out = {}
    for f in sorted(Path(directory).glob("*.json")):
        out[f.stem] = {k: np.asarray([np.nan if x is None else x for x in v], dtype=float)
                       for k, v in json.loads(f.read_text()).items()}
    return out


def _series(traces: dict[str, dict[str, np.ndarray]], node: str, key: str) -> np.ndarray:
    """The series of ``node`` whose topic ends with ``key``'s topic (namespace-free)."""
    kind, topic = key.split(":", 1)
    found = [v for k, v in traces.get(node, {}).items()
             if k.startswith(kind + ":") and (k == key or k.endswith("/" + topic))]
    if len(found) != 1:
        raise KeyError(f"trace of node {node!r} has {len(found)} series for {key!r} "
                       f"(nodes traced: {sorted(traces)})")
    return found[0]


def _by_step(traces: dict[str, dict[str, np.ndarray]], node: str, key: str,
             dt: float) -> dict[int, float] | None:
    """``{step: time}`` of a series from its step keys (None: the trace has none)."""
    times = _series(traces, node, key)
    kind, topic = key.split(":", 1)
    found = [v for k, v in traces.get(node, {}).items()
             if k.startswith("step@" + kind + ":") and k.endswith("/" + topic)]
    if len(found) != 1 or len(found[0]) != len(times):
        return None
    keys = found[0] / dt if topic == "encoders" else found[0]  # stamps -> steps
    out: dict[int, float] = {}
    for k, t in zip(keys, times):
        if np.isfinite(k):
            out.setdefault(int(round(k)), float(t))  # the first arrival of a step
    return out


def critical_path(traces: dict[str, dict[str, np.ndarray]],
                  dt: float | None = None) -> dict[str, np.ndarray]:
    """Per step k: the time of the sample (``sample``), each hop of :data:`HOPS` and
    their sum (``latency``), in seconds, for the steps every series has.

    With ``dt`` (the control period) and traces that carry step keys, the messages are
    paired by step (real time: a step a node skipped or a reader dropped is NaN from its
    first missing series on, ``lost_at`` the index of that series in :data:`LOST_AT`,
    -1 for a complete path) for every sample the plant sent (``step``).

    The hops: delivery of the encoders to the EKF (0 when the plant hands the sample
    over in the process, ``plant_loop``: then the sample's time is the EKF's taking it,
    before its publication); the EKF from taking them to
    publishing the estimate (waiting, if it must, for the command of step k - 1), or to
    handing it to the controller in the process (then the next hop is 0); its
    delivery to the controller; the controller waiting for the combined estimate of
    step k after the state estimate is there (0 if it came first); the controller from
    having both to publishing the command (or handing it to the plant in the process);
    the command's delivery to the plant.
    """
    if dt is not None:
        keyed = [_by_step(traces, n, k, dt) for n, k in _PATH]
        if all(d is not None for d in keyed):
            return _critical_path_by_step(keyed)  # type: ignore[arg-type]
    sample = _series(traces, "plant", "out:encoders")
    ekf_in = _series(traces, "ekf", "in:encoders")
    ekf_out = _series(traces, "ekf", "out:state_estimate")
    ctl_x = _series(traces, "controller", "in:state_estimate")
    ctl_th = _series(traces, "controller", "in:theta_s")
    ctl_out = _series(traces, "controller", "out:cmd")
    plant_in = _series(traces, "plant", "in:cmd")
    n = min(map(len, (sample, ekf_in, ekf_out, ctl_x, ctl_th, ctl_out, plant_in)))
    s, a, b, c, th, d, e = (v[:n] for v in (sample, ekf_in, ekf_out, ctl_x, ctl_th,
                                            ctl_out, plant_in))
    s, b, d = _handed_off(s, a), _handed_off(b, c), _handed_off(d, e)
    ready = np.maximum(c, th)
    hops = dict(zip(HOPS, (a - s, b - a, c - b, ready - c, d - ready, e - d)))
    return {"sample": s, **hops, "latency": e - s}


def _handed_off(sent: np.ndarray, taken: np.ndarray) -> np.ndarray:
    """The end of a node's hop: its publication, or the next node's taking the message
    where that came first (a hand-off in real time, ``ekf_controller``, ``plant_loop``:
    the next node runs inside the sender's call, before the message is published)."""
    with np.errstate(invalid="ignore"):
        return np.where(taken < sent, taken, sent)


_PATH = (("plant", "out:encoders"), ("ekf", "in:encoders"), ("ekf", "out:state_estimate"),
         ("controller", "in:state_estimate"), ("controller", "in:theta_s"),
         ("controller", "out:cmd"), ("plant", "in:cmd"))


def _critical_path_by_step(keyed: list[dict[int, float]]) -> dict[str, np.ndarray]:
    """:func:`critical_path` from ``{step: time}`` series in :data:`_PATH` order."""
    steps = np.array(sorted(keyed[0]), dtype=int)
    s, a, b, c, th, d, e = (np.array([m.get(int(k), np.nan) for k in steps]) for m in keyed)
    s, b, d = _handed_off(s, a), _handed_off(b, c), _handed_off(d, e)
    # the controller waited for theta_s of step k only if it came before the command
    # (in real time it never waits: a later one was not waited for)
    waited = np.isfinite(th) & (th <= d)
    ready = np.where(waited, np.maximum(c, np.where(waited, th, c)), c)
    hops = dict(zip(HOPS, (a - s, b - a, c - b, ready - c, d - ready, e - d)))
    lost = np.full(len(steps), -1)
    for i, v in enumerate((a, b, c, d, e)):
        lost = np.where((lost < 0) & ~np.isfinite(v), i, lost)
    return {"step": steps, "sample": s, **hops, "latency": e - s, "lost_at": lost}


def attribute_misses(path: dict[str, np.ndarray], dt: float,
                     first: int = 0) -> dict[str, Any]:
    """Missed periods of steps ``first``.. and their causes.

    The plant's tick k + 1 publishes the sample of step k + 1 right after it has
    applied the command it holds; the command of step k missed that period if it
    arrived after the sample of step k + 1 went out. Cause: ``slow loop`` when the
    latency was over one period ``dt`` (counted by the hop that took longest), else
    ``late sample``: the loop answered within a period, but the sample of step k went
    out late (the plant's timer fired late), leaving less than a period before the next
    tick (which keeps to its grid).
    """
    s, lat = path["sample"], path["latency"]
    k = np.arange(first, len(s) - 1)
    with np.errstate(invalid="ignore"):
        missed = k[~(s[k] + lat[k] <= s[k + 1])]  # NaN: the command never came
        never = missed[~np.isfinite(lat[missed])]
        missed_came = missed[np.isfinite(lat[missed])]
        slow = missed_came[lat[missed_came] > dt]
    hops = np.stack([path[h] for h in HOPS])
    by_hop = {h: 0 for h in HOPS}
    for j in slow:
        by_hop[HOPS[int(np.nanargmax(hops[:, j]))]] += 1
    out = {"missed": int(missed.size), "steps": missed.tolist(), "slow_loop": int(slow.size),
           "slow_by_hop": by_hop, "late_sample": int(missed_came.size - slow.size),
           "periods": int(k.size)}
    if "lost_at" in path:
        out["never"] = int(never.size)
        out["lost_at"] = {w: int(np.sum(path["lost_at"][never] == i))
                          for i, w in enumerate(LOST_AT)}
        out["step_of_index"] = path["step"][missed].tolist()
    return out


def hop_table(path: dict[str, np.ndarray], first: int = 0) -> list[tuple[str, float, float,
                                                                       float]]:
    """``(hop, p50, p99, max)`` in milliseconds over steps ``first``.., the latency last."""
    rows = []
    for h in (*HOPS, "latency"):
        v = path[h][first:] * 1e3
        v = v[np.isfinite(v)]  # a step the path never completed (real time)
        p50, p99 = np.percentile(v, [50, 99]) if v.size else (float("nan"),) * 2
        rows.append((h, float(p50), float(p99), float(v.max()) if v.size else float("nan")))
    return rows
