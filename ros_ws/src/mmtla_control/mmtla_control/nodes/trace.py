"""Per-hop timing of the real-time loop: where the sample-to-command latency goes.

``MMTLA_TRACE_DIR=DIR`` (a developer aid, like ``MMTLA_PROFILE_DIR``): every node
records the ``CLOCK_MONOTONIC`` time at which each message of each of its topics
arrived (``in:<topic>``) and each message it published left (``out:<topic>``), and
writes them to ``DIR/<node>.json`` when it exits. The clock is system-wide, so the
times of different processes on one machine compare directly. The cost is one
``time.monotonic()`` and one list append per message.

Messages of one publisher are delivered reliably and in order, so the i-th message of
a loop topic is the one of step i (the plant publishes the sample of step 0 when it
starts; the bank the models of step 0 with the estimate of step 0). From the traces
:func:`critical_path` splits the latency of every step into the hops of the path
sample -> EKF -> controller -> plant (the exact sum is the latency the plant measures)
and :func:`attribute_misses` tells, for each missed period, whether the loop was too
slow (and in which hop) or the sample itself went out late (the plant's timer fired
late and left the loop less than a period). The analysis is ROS-free.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ENV", "HOPS", "Tracer", "attribute_misses", "critical_path", "dump_from_env",
           "hop_table", "load_traces", "tracer_from_env"]

ENV = "MMTLA_TRACE_DIR"

#: The hops of the sample-to-command path, in order (names as printed).
HOPS = ("sample -> EKF", "EKF", "EKF -> controller", "controller waits for theta_s",
        "controller", "controller -> plant")


class Tracer:
    """Times of every message a node takes and sends, by topic (``in:``/``out:``)."""

    def __init__(self) -> None:
        self.times: dict[str, list[float]] = {}

    def timed(self, key: str, fn: Callable[[Any], Any]) -> Callable[[Any], Any]:
        """``fn`` that first appends the time to the series ``key`` (``in:/ns/topic``
        for a callback, ``out:/ns/topic`` for a publish)."""
        series = self.times.setdefault(key, [])
        now = time.monotonic

        def traced(msg: Any) -> Any:
            series.append(now())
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
        Path(path).write_text(json.dumps(self.times))


def tracer_from_env() -> Tracer | None:
    return Tracer() if os.environ.get(ENV) else None


def dump_from_env(tracer: Tracer | None, node_name: str) -> None:
    if tracer is not None:
        tracer.dump(Path(os.environ[ENV]) / f"{node_name}.json")


def load_traces(directory: str | os.PathLike[str]) -> dict[str, dict[str, np.ndarray]]:
    """``{node name: {"in:/ns/topic" | "out:/ns/topic": times (s)}}`` from a trace dir."""
    out = {}
    for f in sorted(Path(directory).glob("*.json")):
        out[f.stem] = {k: np.asarray(v, dtype=float) for k, v in json.loads(f.read_text()).items()}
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


def critical_path(traces: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Per step k: the time of the sample (``sample``), each hop of :data:`HOPS` and
    their sum (``latency``), in seconds, for the steps every series has.

    The hops: delivery of the encoders to the EKF; the EKF from taking them to
    publishing the estimate (waiting, if it must, for the command of step k - 1); its
    delivery to the controller; the controller waiting for the combined estimate of
    step k after the state estimate is there (0 if it came first); the controller from
    having both to publishing the command; the command's delivery to the plant.
    """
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
    ready = np.maximum(c, th)
    hops = dict(zip(HOPS, (a - s, b - a, c - b, ready - c, d - ready, e - d)))
    return {"sample": s, **hops, "latency": e - s}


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
    missed = k[s[k] + lat[k] > s[k + 1]]
    hops = np.stack([path[h] for h in HOPS])
    slow = missed[lat[missed] > dt]
    by_hop = {h: 0 for h in HOPS}
    for j in slow:
        by_hop[HOPS[int(np.argmax(hops[:, j]))]] += 1
    return {"missed": int(missed.size), "steps": missed.tolist(), "slow_loop": int(slow.size),
            "slow_by_hop": by_hop, "late_sample": int(missed.size - slow.size),
            "periods": int(k.size)}


def hop_table(path: dict[str, np.ndarray], first: int = 0) -> list[tuple[str, float, float,
                                                                       float]]:
    """``(hop, p50, p99, max)`` in milliseconds over steps ``first``.., the latency last."""
    rows = []
    for h in (*HOPS, "latency"):
        v = path[h][first:] * 1e3
        p50, p99 = np.percentile(v, [50, 99]) if v.size else (float("nan"),) * 2
        rows.append((h, float(p50), float(p99), float(v.max()) if v.size else float("nan")))
    return rows
