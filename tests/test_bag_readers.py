"""Bags other tools read: the third-party MCAP readers decode every message of an
experiment's bag, on one time base (sim time) that spans the run only, and the shipped
Foxglove layout shows topics the bags have."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from bagcheck import STEP_TOPICS, check_bag, read_mcap, read_rosbags
from rosproc import ros_env

pytest.importorskip("rclpy")
pytest.importorskip("mcap_ros2")

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "docs" / "foxglove" / "mmtla.json"
#: long enough for the nodes' 1 Hz diagnostics to be logged during the run too
HORIZON = 1.5


def _layout_paths() -> list[str]:
    """Every topic path (``/topic.field[i]``) the shipped Foxglove layout shows."""
    paths = []

    def walk(x):
        if isinstance(x, dict):
            for k, v in x.items():
                if k in ("value", "topicPath", "topicToRender") and isinstance(v, str) \
                        and v.startswith("/"):
                    paths.append(v)
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)

    walk(json.loads(LAYOUT.read_text())["configById"])
    return paths


def _field_at(labels: list[tuple[str, int]], index: int) -> tuple[str, int, int]:
    """The field of a labelled array that holds element ``index``: label, position
    within the field, field size."""
    off = 0
    for label, size in labels:
        if index < off + size:
            return label, index - off, size
        off += size
    raise IndexError(f"element {index} beyond the layout {labels}")


#: What each array path of the layout must point at: the field of ``messages.FIELDS``.
WANT_FIELD = {"cmd": "u", "theta_s": "w", "reference": "yd"}


@pytest.mark.parametrize("plant,scenario,domain", [("trms", "trms_step", 120),
                                                   ("heli", "heli_square", 121)])
def test_an_experiment_bag_reads_with_mcap_ros2_within_the_run(tmp_path, plant, scenario,
                                                               domain):
    out = tmp_path / "exp"
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", plant, "--scenario", scenario,
         "--scheme", "mmtla", "--out", str(out), "--horizon", str(HORIZON), "--no-progress"],
        env=ros_env(domain + 2 * (os.getpid() % 10)), capture_output=True, text=True,
        timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    bag = out / "mmtla" / "bag"
    ns = f"/{plant}_mmtla"
    rows = json.loads((out / "metrics.json").read_text())
    assert rows and all(r["thesis"] is None for r in rows)  # 1.5 s is not the thesis's run
    counts = check_bag(bag, t_end=HORIZON)
    steps = round(HORIZON / 1e-3)
    for rel in STEP_TOPICS:
        assert counts[f"{ns}/{rel}"] == steps, (rel, counts)
    third, (start, end) = read_mcap(bag)
    assert len(third) == sum(counts.values())
    # what Foxglove shows as the bag's extent: the run, not 1970 to now
    assert start == 0 and end == (steps - 1) * 1_000_000, (start, end)
    msgs = read_rosbags(bag)
    diags = [(t, m) for topic, t, m in msgs if topic == "/diagnostics"]
    names = {st.name for _, m in diags for st in m.status}
    assert f"{ns}/plant" in names and len(names) >= 2, names
    for t, m in diags:
        assert 0 <= t <= end  # logged at the recorder's sim time
        # stamped in sim time: the loop nodes on the plant's /clock, the plant its own
        stamp = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        assert 0 <= stamp <= HORIZON, (m.status[0].name, stamp)
    # the Foxglove layout's panels for this plant point at the fields they are named for
    first = {}
    for topic, _, m in msgs:
        first.setdefault(topic, m)
    mine = [p for p in _layout_paths() if p.startswith(ns + "/")]
    assert mine
    for p in mine:
        topic, _, field = p.partition(".")
        name, _, index = field.rstrip("]").partition("[")
        values = getattr(first[topic], name)
        assert int(index) < len(values), p
        rel = topic.rsplit("/", 1)[-1]
        if rel in WANT_FIELD:
            labels = [(d.label, d.size) for d in first[topic].layout.dim]
            label, within, size = _field_at(labels, int(index))
            assert label == WANT_FIELD[rel], (p, labels)
            if rel == "reference":  # y_d itself, not one of its derivatives (2 outputs)
                assert within % (size // 2) == 0, (p, labels)


def test_a_bag_logged_at_wall_clock_time_is_refused_by_the_check(tmp_path):
    """The check itself: a bag whose diagnostics are logged at the wall clock, as the
    recorder did before, fails it (naming the topic)."""
    import time

    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    Diag = store.types["diagnostic_msgs/msg/DiagnosticArray"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Multi = store.types["std_msgs/msg/Float64MultiArray"]
    Layout = store.types["std_msgs/msg/MultiArrayLayout"]
    import numpy as np

    bag = tmp_path / "wall" / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cmd = w.add_connection("/x/cmd", Multi.__msgtype__, typestore=store)
        diag = w.add_connection("/diagnostics", Diag.__msgtype__, typestore=store)
        for k in range(3):
            msg = Multi(layout=Layout(dim=[], data_offset=0), data=np.array([k, 0.5]))
            w.write(cmd, k * 1_000_000, store.serialize_cdr(msg, Multi.__msgtype__))
        now = time.time_ns()
        msg = Diag(header=Header(stamp=Time(sec=now // 10**9, nanosec=now % 10**9),
                                 frame_id=""), status=[])
        w.write(diag, now, store.serialize_cdr(msg, Diag.__msgtype__))
    with pytest.raises(AssertionError, match="/diagnostics"):
        check_bag(bag)
    import shutil

    shutil.rmtree(tmp_path / "wall")  # not a bag for the after-test check


def test_the_foxglove_layout_plots_topics_the_bags_have():
    """Every topic path of the shipped layout is one the recorder writes, for the TRMS
    and the helicopter (namespace ``/<plant>_<scheme>``), with a field its type has."""
    from mmtla_control.tools.recorder import ALSO_RECORDED, RECORDED

    paths = _layout_paths()
    assert paths
    fields = {"sensor_msgs/msg/JointState": "position",
              "std_msgs/msg/Float64MultiArray": "data",
              "diagnostic_msgs/msg/DiagnosticArray": "status",
              "rosgraph_msgs/msg/Clock": "clock"}
    plants = set()
    for p in paths:
        topic, _, field = p.partition(".")
        if topic == "/diagnostics":
            rel, ns = "/diagnostics", None
        else:
            ns, _, rel = topic.lstrip("/").partition("/")
            plants.add(ns.split("_")[0])
        tname = {**RECORDED, **ALSO_RECORDED}.get(rel)
        assert tname is not None, f"{p}: the recorder does not write {rel!r}"
        assert not field or field.startswith(fields[tname]), f"{p}: {tname} has no {field!r}"
    assert plants == {"trms", "heli"}, plants


def _record_with_a_signal_mid_write(tmp_path, name: str, handler) -> tuple[Path, bool]:
    """Write steps 0-9 of ``cmd`` through the experiment's :class:`Recorder`, then step 10
    with SIGTERM sent to this process inside rosbags' MCAP ``write`` (after it counted
    the message, before it wrote the record), ``handler`` installed; close the bag.
    Returns the bag and whether ``KeyboardInterrupt`` came out of the write."""
    import signal

    import numpy as np
    import rosbags.rosbag2.storage_mcap as storage_mcap

    from mmtla_control.tools.recorder import Recorder

    class NoNode:  # the recorder's subscriptions are not under test
        def create_subscription(self, *args, **kwargs):
            return None

    dt = 0.01
    rec = Recorder(NoNode(), "/x", tmp_path / name / "bag", dt)
    store = rec.typestore
    Multi = store.types["std_msgs/msg/Float64MultiArray"]
    Layout = store.types["std_msgs/msg/MultiArrayLayout"]

    def raw(k: int) -> bytes:
        msg = Multi(layout=Layout(dim=[], data_offset=0), data=np.array([k, 0.5]))
        return bytes(store.serialize_cdr(msg, Multi.__msgtype__))

    for k in range(10):
        rec._on("cmd", Multi.__msgtype__, raw(k))
    real = storage_mcap.write_record

    def signalled(bio, op, record):
        if op == 0x05:  # the message record: its statistics and index entry are counted
            os.kill(os.getpid(), signal.SIGTERM)
        real(bio, op, record)

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    interrupted = False
    try:
        handler()
        storage_mcap.write_record = signalled
        try:
            rec._on("cmd", Multi.__msgtype__, raw(10))
        except KeyboardInterrupt:
            interrupted = True
    finally:
        storage_mcap.write_record = real
        for s, h in old.items():
            signal.signal(s, h)
    rec.close()
    return tmp_path / name / "bag", interrupted


def test_a_stop_signal_inside_a_bag_write_waits_for_the_write(tmp_path):
    """SIGTERM (or SIGINT) at any bytecode of the orchestrator: inside rosbags' MCAP
    ``write`` it used to leave a summary time range and index entry naming a message the
    file does not have (seen in CI: the summary ended after the last message either
    reader found). With :data:`STOP` installed the write ends whole, then the stop is
    raised, and the closed bag's summary range is exactly its messages' range."""
    from mmtla_control.tools.interrupts import STOP

    seen = len(STOP.received)
    try:
        bag, interrupted = _record_with_a_signal_mid_write(tmp_path, "held", STOP.install)
        assert interrupted, "the stop signal was not raised after the write"
        assert STOP.terminated and len(STOP.received) == seen + 1
        assert STOP.held == 0 and not STOP.pending
    finally:  # this process's later in-process experiments must not see it (STOP.check)
        del STOP.received[seen:]
    third, span = read_mcap(bag)
    times = sorted(t for _, t, _ in third)
    assert len(times) == 11 and times == sorted(t for _, t, _ in read_rosbags(bag))
    assert span == (times[0], times[-1]) == (0, 100_000_000)
    check_bag(bag)

    # the control, as the orchestrator's SIGTERM handler was: raise right away
    def raise_now(signum, frame):
        raise KeyboardInterrupt

    def plain():
        import signal

        signal.signal(signal.SIGTERM, raise_now)

    bag, interrupted = _record_with_a_signal_mid_write(tmp_path, "control", plain)
    assert interrupted
    third, span = read_mcap(bag)
    assert len(third) == 10 and span[1] == 100_000_000 > max(t for _, t, _ in third)
    import shutil

    shutil.rmtree(tmp_path / "control")  # not a bag for the after-test check
