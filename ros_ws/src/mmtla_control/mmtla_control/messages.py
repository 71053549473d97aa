"""The only module that knows message layouts: arrays <-> standard ROS messages.

Every lockstep message carries the control step it belongs to. Arrays travel as
``std_msgs/Float64MultiArray`` whose ``layout.dim`` labels the fields, in order,
e.g. ``step:1, u:2, saturated:1``; :func:`unpack` checks the labels and sizes and
rejects non-finite values. Encoder angles travel as ``sensor_msgs/JointState``
with the joint names of the plant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FIELDS",
    "MessageError",
    "joint_positions",
    "joint_state",
    "pack",
    "stamp_of",
    "unpack",
]

FloatArray = NDArray[np.float64]


class MessageError(ValueError):
    """A message that does not have the expected layout or holds non-finite data."""


#: Field layouts of the lockstep topics, ``name -> [(field, size or None), ...]``
#: (None: the size is given by the node's parameters and checked against them).
FIELDS: dict[str, list[tuple[str, int | None]]] = {
    "state_estimate": [("step", 1), ("xhat", None)],
    "bank_models": [("step", 1), ("theta", None), ("prev_errors", None), ("prev_valid", 1)],
    "theta_s": [("step", 1), ("theta_s", None), ("w", None)],
    "cmd": [("step", 1), ("u", None), ("saturated", 1)],
    "reference": [("step", 1), ("yd", None)],
    "true_state": [("step", 1), ("x", None), ("theta", None)],
}


def pack(fields: Sequence[tuple[str, ArrayLike]]):  # -> Float64MultiArray
    """A labelled ``Float64MultiArray`` from ``[(label, values), ...]``."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray()
    data: list[float] = []
    for label, values in fields:
        a = np.asarray(values, dtype=float).reshape(-1)
        msg.layout.dim.append(MultiArrayDimension(label=label, size=int(a.size),
                                                  stride=int(a.size)))
        data.extend(a.tolist())
    msg.data = data
    return msg


def unpack(msg, expected: Sequence[tuple[str, int]]) -> dict[str, FloatArray]:
    """Fields of a labelled array message, checked against ``[(label, size), ...]``."""
    dims = list(msg.layout.dim)
    labels = [(d.label, int(d.size)) for d in dims]
    if labels != [(lab, int(n)) for lab, n in expected]:
        raise MessageError(f"layout {labels} does not match the expected {list(expected)}")
    data = np.asarray(msg.data, dtype=float)
    total = sum(int(n) for _, n in expected)
    if data.size != total:
        raise MessageError(f"{data.size} values for a layout of {total}")
    if not math.isfinite(float(data.sum())):
        raise MessageError("message holds NaN or Inf")
    out: dict[str, FloatArray] = {}
    i = 0
    for lab, n in expected:
        out[lab] = data[i:i + int(n)]
        i += int(n)
    return out


def stamp_of(t: float):  # -> builtin_interfaces/Time
    from builtin_interfaces.msg import Time

    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


def joint_state(names: Sequence[str], positions: ArrayLike, t: float):  # -> JointState
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp = stamp_of(t)
    msg.name = list(names)
    msg.position = [float(v) for v in np.asarray(positions, dtype=float).reshape(-1)]
    return msg


def joint_positions(msg, names: Sequence[str]) -> FloatArray:
    """Positions of ``names`` from a JointState (any order); missing or NaN -> error."""
    idx = {n: i for i, n in enumerate(msg.name)}
    missing = [n for n in names if n not in idx]
    if missing:
        raise MessageError(f"joint state lacks {missing}")
    if len(msg.position) != len(msg.name):
        raise MessageError("joint state has names and positions of different lengths")
    y = np.array([msg.position[idx[n]] for n in names], dtype=float)
    if not np.all(np.isfinite(y)):
        raise MessageError("joint state holds NaN or Inf")
    return y
