"""Read a recorded bag as other tools do: rosbags, and for MCAP also the third-party
``mcap`` + ``mcap-ros2-support`` readers (the Python side of Foxglove's MCAP library).

:func:`check_bag` asserts that every message decodes with each reader, that both readers
see the same messages, and that every log time lies within the run, on one time base:
from 0 to the last step's time (and to ``t_end`` if given). ``conftest.py`` applies it to
every bag a test leaves under its ``tmp_path``.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

#: Topics with one message a step, logged at the step's simulation time.
STEP_TOPICS = ("encoders", "debug/true_state", "state_estimate", "bank/models", "theta_s",
               "cmd", "reference", "debug/applied")


def bags_under(root: Path) -> list[Path]:
    """Every rosbag2 directory (one with a ``metadata.yaml``) below ``root``."""
    return sorted(p.parent for p in Path(root).glob("**/metadata.yaml"))


def read_rosbags(bag: Path) -> list[tuple[str, int, object]]:
    """``(topic, log time ns, message)`` of every message, deserialized by rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = []
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for conn, t_ns, raw in r.messages():
            out.append((conn.topic, t_ns, r.deserialize(raw, conn.msgtype)))
    return out


def read_mcap(bag: Path) -> tuple[list[tuple[str, int, object]], tuple[int, int]]:
    """``(topic, log time ns, message)`` of every message decoded by ``mcap_ros2``, and
    the file's summary time range (what Foxglove shows as the bag's extent)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = []
    span = (0, 0)
    for f in sorted(Path(bag).glob("*.mcap")):
        with open(f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _schema, channel, message, decoded in reader.iter_decoded_messages():
                out.append((channel.topic, message.log_time, decoded))
            stats = reader.get_summary().statistics
            span = (stats.message_start_time, stats.message_end_time)
    return out, span


def check_bag(bag: Path, t_end: float | None = None) -> dict[str, int]:
    """Assert the bag reads with every reader on one time base; return messages per topic.

    Every message must decode (rosbags; for MCAP also ``mcap_ros2``, whose messages and
    log times must equal rosbags'), and every log time must lie in ``[0, T]`` with ``T``
    the last step's log time (the run's end; 0 for a bag without steps), and
    ``T <= t_end`` when given.
    """
    bag = Path(bag)
    msgs = read_rosbags(bag)
    steps = [t for topic, t, _ in msgs if topic.split("/", 2)[-1] in STEP_TOPICS]
    end = max(steps, default=0)  # a run refused before its first step: all at 0
    if t_end is not None:
        assert end <= t_end * 1e9 + 1, f"{bag}: last step at {end * 1e-9} s > {t_end} s"
    outside = [(topic, t * 1e-9) for topic, t, _ in msgs if not 0 <= t <= end]
    assert not outside, f"{bag}: log times outside the run [0, {end * 1e-9} s]: {outside[:5]}"
    if list(bag.glob("*.mcap")):
        third, span = read_mcap(bag)
        assert Counter(_sig(m) for m in third) == Counter(_sig(m) for m in msgs), \
            f"{bag}: mcap_ros2 and rosbags decode different messages"
        if third:  # (an empty file's summary range is (int64 max, 0))
            assert 0 <= span[0] <= span[1] <= end, f"{bag}: summary time range {span}"
    return dict(Counter(topic for topic, _, _ in msgs))


def _sig(m: tuple[str, int, object]) -> tuple:
    """Topic, log time and the decoded fields the suite reads, comparable across readers."""
    topic, t, msg = m
    fields = []
    for name in ("data", "position", "velocity", "name"):
        if hasattr(msg, name):
            fields.append(tuple(getattr(msg, name)))
    if hasattr(msg, "status"):
        fields.append(tuple((s.name, s.message, tuple((kv.key, kv.value) for kv in s.values))
                            for s in msg.status))
    if hasattr(msg, "clock"):
        fields.append((msg.clock.sec, msg.clock.nanosec))
    return (topic, t, *fields)
