"""The only module that knows message layouts: arrays <-> standard ROS messages.

Every lockstep message carries the control step it belongs to. Arrays travel as
``std_msgs/Float64MultiArray`` whose ``layout.dim`` labels the fields, in order,
e.g. ``step:1, u:2, saturated:1``; :func:`unpack` checks the labels and sizes and
rejects non-finite values. The nodes send and take their own topics serialized,
through :class:`ArrayCodec` (the same bytes, without building ROS message objects).
Encoder angles travel as ``sensor_msgs/JointState`` with the joint names of the plant.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FIELDS",
    "ArrayCodec",
    "JointStateCodec",
    "MessageError",
    "clock_raw",
    "codec",
    "joint_positions",
    "joint_state",
    "layout",
    "pack",
    "pack_raw",
    "stamp_of",
    "unpack",
    "unpack_raw",
]

FloatArray = NDArray[np.float64]


class MessageError(ValueError):
    """A message that does not have the expected layout or holds non-finite data."""


#: Field layouts of the lockstep topics, ``name -> [(field, size or None), ...]``, keyed
#: as ``nodes.topics.TOPICS`` (None: the size is given by the node's parameters and
#: checked against them). Receivers unpack with :func:`layout`; the tests check every
#: recorded message against it.
FIELDS: dict[str, list[tuple[str, int | None]]] = {
    "state_estimate": [("step", 1), ("xhat", None)],
    "bank_models": [("step", 1), ("theta", None), ("prev_errors", None), ("prev_valid", 1)],
    "theta_s": [("step", 1), ("theta_s", None), ("w", None)],
    "cmd": [("step", 1), ("u", None), ("saturated", 1)],
    "reference": [("step", 1), ("yd", None)],
    "true_state": [("step", 1), ("x", None), ("theta", None)],
    "applied": [("step", 1), ("u", None), ("watchdog", 1)],
    # jump-aware MMTLA only (docs/jump_aware.md, "Over the nodes")
    "bank_errors": [("step", 1), ("errors", None)],
    "jump_verdict": [("step", 1), ("action", 1), ("mask", None), ("theta", None)],
}


def layout(topic: str, **sizes: int) -> tuple[tuple[str, int], ...]:
    """The layout of ``topic`` (:data:`FIELDS`) with the sizes of its variable fields,
    e.g. ``layout("cmd", u=2)``; ValueError naming a size missing or a field unknown."""
    out = []
    left = dict(sizes)
    for label, n in FIELDS[topic]:
        if n is None:
            if label not in left:
                raise ValueError(f"layout of {topic}: the size of {label!r} is needed")
            n = int(left.pop(label))
        out.append((label, n))
    if left:
        raise ValueError(f"layout of {topic}: no field {sorted(left)} (fields "
                         f"{[lab for lab, _ in FIELDS[topic]]})")
    return tuple(out)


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
    if not _all_finite(data):
        raise MessageError("message holds NaN or Inf")
    out: dict[str, FloatArray] = {}
    i = 0
    for lab, n in expected:
        out[lab] = data[i:i + int(n)]
        i += int(n)
    return out


class ArrayCodec:
    """Serialized (CDR) bytes <-> fields of one fixed labelled ``Float64MultiArray`` layout.

    The fast path of :func:`pack` / :func:`unpack` for a node's own topics: a layout
    fixes every byte of the message before its data, so encoding is that prefix plus
    the values as little-endian doubles, and a received message whose bytes start with
    the same prefix (and are as long) needs no ROS message objects at all. Anything
    else, a valid message in another encoding included, goes the general way
    (deserialized, then :func:`unpack`, with its checks and reasons). Used with
    ``create_subscription(..., raw=True)`` and ``Publisher.publish(bytes)``: the wire
    type stays ``std_msgs/Float64MultiArray``, the bytes rclpy would send (with its
    padding bytes zeroed).
    """

    def __init__(self, fields: Sequence[tuple[str, int]]) -> None:
        self.fields = [(str(lab), int(n)) for lab, n in fields]
        self.total = sum(n for _, n in self.fields)
        self.prefix = _cdr_prefix(self.fields)
        self.size = len(self.prefix) + 8 * self.total
        bounds = np.cumsum([0] + [n for _, n in self.fields])
        self.slices = [(lab, slice(int(a), int(b)))
                       for (lab, _), a, b in zip(self.fields, bounds[:-1], bounds[1:])]
        self._data = struct.Struct(f"<{self.total}d")
        self._at = len(self.prefix)

    def encode(self, values: Sequence[ArrayLike]) -> bytes:
        """The serialized message of ``values``, one array per field, in layout order."""
        data = np.concatenate([np.asarray(v, dtype="<f8").reshape(-1) for v in values])
        if data.size != self.total:
            raise MessageError(f"{data.size} values for a layout of {self.total}")
        return self.prefix + data.tobytes()

    def encode_flat(self, data: Sequence[float]) -> bytes:
        """:meth:`encode` of the values of every field in one flat sequence of numbers
        (``[k, *x]``), the same bytes: packed as little-endian doubles by one
        :class:`struct.Struct`, without the arrays :meth:`encode` builds (the loop
        nodes' per-step messages)."""
        try:
            return self.prefix + self._data.pack(*data)
        except struct.error:
            raise MessageError(f"{len(data)} values for a layout of {self.total}") from None

    def decode(self, raw: bytes) -> dict[str, FloatArray]:
        """The fields of a serialized message, checked as :func:`unpack` checks them."""
        if len(raw) != self.size or not raw.startswith(self.prefix):
            from rclpy.serialization import deserialize_message
            from std_msgs.msg import Float64MultiArray

            try:
                msg = deserialize_message(raw, Float64MultiArray)
            except Exception as exc:  # any undecodable bytes
                raise MessageError(f"not a Float64MultiArray: {exc}") from None
            return unpack(msg, self.fields)
        data = np.frombuffer(raw, dtype="<f8", offset=self._at).astype(float)
        if not _all_finite(data):
            raise MessageError("message holds NaN or Inf")
        return {lab: data[s] for lab, s in self.slices}


def _all_finite(a: FloatArray) -> bool:
    """No NaN or Inf in a short 1-D array (over Python floats: a tenth of the time of a
    numpy reduction on the loop's messages of 2-30 values)."""
    return all(map(math.isfinite, a.tolist()))


class _Cdr:
    """A little-endian plain-CDR body being written (alignment from its start)."""

    def __init__(self) -> None:
        self.body = bytearray()

    def align(self, k: int) -> _Cdr:
        self.body.extend(b"\0" * (-len(self.body) % k))
        return self

    def u32(self, *values: int) -> _Cdr:
        self.align(4).body.extend(struct.pack(f"<{len(values)}I", *values))
        return self

    def string(self, text: str) -> _Cdr:
        raw = text.encode() + b"\0"
        self.u32(len(raw)).body.extend(raw)
        return self


CDR_LE = b"\x00\x01\x00\x00"  # encapsulation header: plain CDR, little endian


def _cdr_prefix(fields: Sequence[tuple[str, int]]) -> bytes:
    """Every byte of a ``Float64MultiArray`` before its data, padding zeroed.

    Little-endian plain CDR (encapsulation ``00 01 00 00``; alignment counted from the
    end of that header): ``layout.dim`` (a sequence of label string, size, stride),
    ``layout.data_offset`` = 0, the length of ``data``, then ``data`` aligned to 8.
    Zeroed padding makes the bytes a function of the message alone (rclpy leaves
    padding bytes as it finds them in memory).
    """
    w = _Cdr().u32(len(fields))
    for lab, n in fields:
        w.string(lab).u32(n, n)
    w.u32(0, sum(n for _, n in fields)).align(8)  # data_offset, len(data); doubles at 8
    return CDR_LE + bytes(w.body)


@functools.lru_cache(maxsize=64)
def codec(fields: tuple[tuple[str, int], ...]) -> ArrayCodec:
    """The :class:`ArrayCodec` of a layout, built once per process."""
    return ArrayCodec(fields)


def pack_raw(fields: Sequence[tuple[str, ArrayLike]]) -> bytes:
    """:func:`pack`, serialized: the bytes rclpy would send for that message (padding
    zeroed)."""
    arrays = [np.asarray(v, dtype=float).reshape(-1) for _, v in fields]
    layout = tuple((str(lab), int(a.size)) for (lab, _), a in zip(fields, arrays))
    return codec(layout).encode(arrays)


def unpack_raw(raw: bytes, expected: Sequence[tuple[str, int]]) -> dict[str, FloatArray]:
    """:func:`unpack` of a serialized message (a ``raw=True`` subscription's bytes)."""
    key = expected if isinstance(expected, tuple) else tuple(  # :func:`layout`'s as is
        (str(lab), int(n)) for lab, n in expected)
    return codec(key).decode(raw)


class JointStateCodec:
    """Serialized ``sensor_msgs/JointState`` of fixed joint names <-> (stamp, positions).

    The plant's ``encoders`` messages: header (stamp, empty ``frame_id``), the names,
    the positions, no velocities or efforts; little-endian CDR, padding zeroed.
    :meth:`decode` reads such bytes in place and takes anything else (other names or
    order, velocities, another encoding) the general way, :func:`joint_positions`.
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(str(n) for n in names)
        w = _Cdr().u32(0, 0).string("").u32(len(self.names))  # stamp placeholder, frame_id
        for n in self.names:
            w.string(n)
        w.u32(len(self.names)).align(8)  # position: length, then doubles at 8
        self.mid = bytes(w.body[8:])
        self.tail = bytes(_Cdr().u32(0, 0).body)  # no velocities, no efforts
        self.size = len(CDR_LE) + 8 + len(self.mid) + 8 * len(self.names) + len(self.tail)
        self._data_at = len(CDR_LE) + 8 + len(self.mid)

    def encode(self, positions: ArrayLike, t: float) -> bytes:
        y = np.asarray(positions, dtype="<f8").reshape(-1)
        if y.size != len(self.names):
            raise MessageError(f"{y.size} positions for the joints {list(self.names)}")
        return (CDR_LE + struct.pack("<iI", *_sec_nsec(t)) + self.mid + y.tobytes()
                + self.tail)

    def decode(self, raw: bytes) -> tuple[float, FloatArray]:
        """``(stamp in s, positions of the names in order)``; bad input -> MessageError."""
        if (len(raw) == self.size and raw.startswith(CDR_LE) and raw.endswith(self.tail)
                and raw[12:self._data_at] == self.mid):
            sec, nsec = struct.unpack_from("<iI", raw, 4)
            y = np.frombuffer(raw, dtype="<f8", count=len(self.names),
                              offset=self._data_at).astype(float)
            if not _all_finite(y):
                raise MessageError("joint state holds NaN or Inf")
            return sec + 1e-9 * nsec, y
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState

        try:
            msg = deserialize_message(raw, JointState)
        except Exception as exc:  # any undecodable bytes
            raise MessageError(f"not a JointState: {exc}") from None
        return (msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                joint_positions(msg, self.names))


def _sec_nsec(t: float) -> tuple[int, int]:
    """Whole seconds and nanoseconds of a time in seconds (a stamp's two fields)."""
    sec = math.floor(t)
    nsec = int(round((t - sec) * 1e9))
    return (int(sec) + 1, 0) if nsec == 1_000_000_000 else (int(sec), nsec)


def clock_raw(t: float) -> bytes:
    """A serialized ``rosgraph_msgs/Clock`` of ``t`` seconds (little-endian CDR: its
    ``builtin_interfaces/Time``, ``int32 sec`` and ``uint32 nanosec``), the bytes rclpy
    sends for ``Clock(clock=stamp_of(t))`` without building the message."""
    return CDR_LE + struct.pack("<iI", *_sec_nsec(t))


def stamp_of(t: float):  # -> builtin_interfaces/Time
    from builtin_interfaces.msg import Time

    sec, nsec = _sec_nsec(t)
    return Time(sec=sec, nanosec=nsec)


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
