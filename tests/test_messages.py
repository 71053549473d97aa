"""The serialized fast path of the node messages (``messages.ArrayCodec``).

The nodes publish and take their Float64MultiArray topics as bytes; these tests pin
those bytes to what rclpy itself serializes, and the decoding to :func:`unpack`,
its checks and its reasons, for any layout and for messages of other encodings.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("std_msgs")

from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from mmtla_control import messages as msgs

names = st.sampled_from(["step", "u", "saturated", "xhat", "theta", "prev_errors", "w", "a" * 9])
layouts = st.lists(st.tuples(names, st.integers(1, 9)), min_size=1, max_size=5,
                   unique_by=lambda f: f[0])
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _rosbags_msg(ts, layout, values, data_offset=0):
    M = ts.types["std_msgs/msg/Float64MultiArray"]
    L = ts.types["std_msgs/msg/MultiArrayLayout"]
    D = ts.types["std_msgs/msg/MultiArrayDimension"]
    return M(layout=L(dim=[D(label=lab, size=n, stride=n) for lab, n in layout],
                      data_offset=data_offset),
             data=np.concatenate([np.asarray(v, dtype=float) for v in values]))


@settings(max_examples=200, deadline=None)
@given(layouts, st.data())
def test_pack_raw_is_the_cdr_of_the_message_and_unpack_raw_inverts_it(layout, data):
    vals = [np.array(data.draw(st.lists(finite, min_size=n, max_size=n))) for _, n in layout]
    fields = list(zip([lab for lab, _ in layout], vals))
    raw = msgs.pack_raw(fields)
    # byte for byte the CDR of rosbags (which zeroes padding, as pack_raw does) ...
    ts = _typestore()
    assert raw == bytes(ts.serialize_cdr(_rosbags_msg(ts, layout, vals),
                                         "std_msgs/msg/Float64MultiArray"))
    # ... and what rclpy reads back as the message pack() builds
    m = deserialize_message(raw, Float64MultiArray)
    assert [(d.label, d.size, d.stride) for d in m.layout.dim] == [(a, n, n) for a, n in layout]
    np.testing.assert_array_equal(np.asarray(m.data), np.concatenate(vals))
    # rclpy's own serialization (its padding bytes as it finds them) decodes alike
    for blob in (raw, bytes(serialize_message(msgs.pack(fields)))):
        try:
            back = msgs.unpack_raw(blob, layout)
        except msgs.MessageError as exc:  # finite values whose sum overflows: as unpack
            assert "NaN or Inf" in str(exc) and not np.isfinite(np.concatenate(vals).sum())
            continue
        assert list(back) == [lab for lab, _ in layout]
        for lab, v in fields:
            np.testing.assert_array_equal(back[lab], v)


def _layout_msg(dims, data):
    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label=lab, size=n, stride=n) for lab, n in dims]
    m.data = [float(x) for x in data]
    return bytes(serialize_message(m))


CMD = [("step", 1), ("u", 2), ("saturated", 1)]


@pytest.mark.parametrize("dims,data,reason", [
    ([("step", 1), ("u", 3), ("saturated", 1)], [0.0] * 5, "does not match the expected"),
    ([("step", 1), ("v", 2), ("saturated", 1)], [0.0] * 4, "does not match the expected"),
    ([("step", 1), ("u", 2), ("saturated", 1)], [0.0] * 3, "3 values for a layout of 4"),
    ([("step", 1), ("u", 2), ("saturated", 1)], [0.0, float("nan"), 1.0, 0.0], "NaN or Inf"),
    ([("step", 1), ("u", 2), ("saturated", 1)], [0.0, 1.0, float("inf"), 0.0], "NaN or Inf"),
])
def test_unpack_raw_rejects_what_unpack_rejects_with_the_same_reason(dims, data, reason):
    raw = _layout_msg(dims, data)
    with pytest.raises(msgs.MessageError, match=reason):
        msgs.unpack_raw(raw, CMD)
    with pytest.raises(msgs.MessageError, match=reason):
        msgs.unpack(deserialize_message(raw, Float64MultiArray), CMD)


@pytest.mark.parametrize("cut", [0, 3, 4, 20, 60])
def test_unpack_raw_rejects_bytes_that_are_no_message(cut):
    raw = msgs.pack_raw([("step", [1.0]), ("u", [0.5, -0.5]), ("saturated", [0.0])])
    bad = raw[:cut]
    with pytest.raises(msgs.MessageError):
        msgs.unpack_raw(bad, CMD)


def test_a_valid_message_in_another_encoding_takes_the_general_path():
    """Big-endian CDR (any DDS may send it) and a non-zero data_offset are not the fast
    path's bytes, yet the same message: decoded through deserialization."""
    ts = _typestore()
    msg = _rosbags_msg(ts, CMD, [[7.0], [0.25, -1.5], [1.0]])
    big = bytes(ts.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray", little_endian=False))
    little = bytes(ts.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray"))
    assert little == msgs.pack_raw([("step", [7.0]), ("u", [0.25, -1.5]),
                                    ("saturated", [1.0])])
    assert big != little
    for raw in (big, little):
        f = msgs.unpack_raw(raw, CMD)
        assert f["step"][0] == 7.0 and list(f["u"]) == [0.25, -1.5] and f["saturated"][0] == 1
    msg.layout.data_offset = 3  # unused by the nodes: a different prefix, same fields
    f = msgs.unpack_raw(bytes(ts.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray")), CMD)
    assert list(f["u"]) == [0.25, -1.5]


def test_decoded_arrays_are_writable_copies():
    raw = msgs.pack_raw([("step", [1.0]), ("u", [0.5, -0.5]), ("saturated", [0.0])])
    f = msgs.unpack_raw(raw, CMD)
    f["u"][0] = 9.0  # a node may update in place; the bytes are not touched
    assert msgs.unpack_raw(raw, CMD)["u"][0] == 0.5


joint_names = st.lists(st.sampled_from(["pitch", "yaw", "elevation", "travel", "j" * 7]),
                       min_size=1, max_size=4, unique=True)


@settings(max_examples=150, deadline=None)
@given(joint_names, st.data(), st.floats(0.0, 1e6))
def test_joint_state_codec_is_the_cdr_of_the_message_and_inverts_it(names, data, t):
    from sensor_msgs.msg import JointState

    y = np.array(data.draw(st.lists(finite, min_size=len(names), max_size=len(names))))
    c = msgs.JointStateCodec(names)
    raw = c.encode(y, t)
    ts = _typestore()
    T = ts.types["builtin_interfaces/msg/Time"]
    H = ts.types["std_msgs/msg/Header"]
    JS = ts.types["sensor_msgs/msg/JointState"]
    st_ = msgs.stamp_of(t)
    ref = JS(header=H(stamp=T(sec=st_.sec, nanosec=st_.nanosec), frame_id=""), name=names,
             position=y, velocity=np.zeros(0), effort=np.zeros(0))
    assert raw == bytes(ts.serialize_cdr(ref, "sensor_msgs/msg/JointState"))
    m = deserialize_message(raw, JointState)
    assert list(m.name) == names and list(m.position) == list(y)
    t_back, y_back = c.decode(raw)  # fast path
    assert t_back == st_.sec + 1e-9 * st_.nanosec
    np.testing.assert_array_equal(y_back, y)
    # rclpy's serialization of the same message, names in another order: the general way
    rev = bytes(serialize_message(msgs.joint_state(names[::-1], y[::-1], t)))
    t2, y2 = c.decode(rev)
    assert t2 == t_back
    np.testing.assert_array_equal(y2, y)


def test_joint_state_codec_rejects_with_a_reason():
    c = msgs.JointStateCodec(("pitch", "yaw"))
    with pytest.raises(msgs.MessageError, match="NaN or Inf"):
        c.decode(c.encode([0.1, float("nan")], 0.5))
    other = bytes(serialize_message(msgs.joint_state(("pitch", "roll"), [0.1, 0.2], 0.5)))
    with pytest.raises(msgs.MessageError, match="lacks"):
        c.decode(other)
    with pytest.raises(msgs.MessageError, match="not a JointState"):
        c.decode(c.encode([0.1, 0.2], 0.5)[:30])
    with pytest.raises(msgs.MessageError, match="positions for the joints"):
        c.encode([0.1], 0.5)
    # velocities and efforts filled in (a real driver's message): the general way, read
    from sensor_msgs.msg import JointState

    m = JointState(name=["yaw", "pitch"], position=[0.2, 0.1], velocity=[1.0, 2.0],
                   effort=[3.0, 4.0])
    m.header.stamp.sec, m.header.stamp.nanosec = 2, 5_000_000
    t, y = c.decode(bytes(serialize_message(m)))
    assert t == pytest.approx(2.005) and list(y) == [0.1, 0.2]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200), st.integers(0, 120), st.binary(max_size=8))
def test_decoders_on_damaged_bytes_raise_message_error_or_return_finite(noise, at, patch):
    """Random bytes, and valid messages with bytes overwritten: a MessageError or finite
    values, never another exception or a NaN."""
    good_a = msgs.pack_raw([("step", [3.0]), ("u", [0.5, -0.5]), ("saturated", [0.0])])
    good_j = msgs.JointStateCodec(("pitch", "yaw")).encode([0.1, 0.2], 0.003)
    for good, decode in ((good_a, lambda b: msgs.unpack_raw(b, CMD)),
                         (good_j, lambda b: msgs.JointStateCodec(("pitch", "yaw")).decode(b)[1])):
        for blob in (noise, good[:at] + patch + good[at + len(patch):]):
            try:
                out = decode(blob)
            except msgs.MessageError:
                continue
            vals = out.values() if isinstance(out, dict) else [out]
            assert all(np.all(np.isfinite(v)) for v in vals)


def test_layout_fills_the_variable_sizes_of_a_topic_and_names_what_is_wrong():
    from mmtla_control.messages import FIELDS, layout

    assert layout("cmd", u=2) == (("step", 1), ("u", 2), ("saturated", 1))
    assert layout("theta_s", theta_s=16, w=4) == (("step", 1), ("theta_s", 16), ("w", 4))
    assert [lab for lab, _ in layout("bank_models", theta=64, prev_errors=24)] == [
        lab for lab, _ in FIELDS["bank_models"]]
    with pytest.raises(ValueError, match="size of 'w' is needed"):
        layout("theta_s", theta_s=16)
    with pytest.raises(ValueError, match=r"no field \['v'\]"):
        layout("cmd", u=2, v=3)
