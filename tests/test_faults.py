"""Faults over real processes: a node killed mid-run, the orchestrator interrupted."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosproc import record_fault, ros_env, scenario_variant

pytest.importorskip("rclpy")
BIN = Path(sys.executable).parent


def _running() -> list[tuple[int, str, list[str]]]:
    """Every running (not zombie) process: pid, name and the ``/proc/<pid>/stat`` fields
    after the name (state first, then ppid, pgrp, ...); one that ends meanwhile is left."""
    procs = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            name, fields = stat.read_text().rsplit(")", 1)
        except (OSError, ValueError):
            continue
        fields = fields.split()
        if fields and fields[0] != "Z":
            procs.append((int(stat.parent.name), name.split("(", 1)[1], fields))
    return procs


def _children(pid: int) -> dict[str, int]:
    """The node processes of an orchestrator, by console-script name.

    Read from /proc rather than ``ps``: ``ps`` cuts its last column at the terminal width
    (``COLUMNS``), which under a long checkout path hides the script name.
    """
    kids = {}
    for child, _, fields in _running():
        if int(fields[1]) != pid:
            continue
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue  # the process ended while we looked
        # console scripts run as "python /path/to/mmtla-controller --ros-args ..."
        names = [Path(tok.decode(errors="replace")).name for tok in cmdline if tok]
        exe = next((n for n in names if n.startswith("mmtla-") or n.endswith("-plant")), "")
        if exe:
            kids[exe] = child
    return kids


def _start_experiment(out: Path, domain: int, horizon: str = "300",
                      sigint_ignored: bool = False) -> subprocess.Popen:
    """The TRMS step experiment; by default long enough (300 s of simulated time, about
    a minute of wall time here) to be still running when a test interrupts it: 30 s had
    come to an end in the 5 s a test lets it run once the loop made 500 steps a second."""
    return subprocess.Popen(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", "trms_step",
         "--scheme", "mmtla", "--out", str(out), "--horizon", horizon, "--no-progress"],
        env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
        preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
        if sigint_ignored else None)


def _cleanup(proc: subprocess.Popen) -> None:
    """Whatever a test did, no orchestrator or node process outlives it."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _outcome(proc: subprocess.Popen, kids: dict[str, int]) -> tuple[str, list[str]]:
    """Wait for the orchestrator to end: its stderr and the nodes still running after."""
    err = proc.stderr.read()
    proc.wait(timeout=60)
    time.sleep(0.5)
    return err, [n for n, p in kids.items() if _alive(p)]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is not a running node
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split()[2] != "Z"


def _wait_running(proc: subprocess.Popen, bag: Path, timeout: float = 90.0,
                  settle: float = 5.0) -> None:
    """Wait for the orchestrator's "running" line, then let the loop run a while."""
    import threading

    started = threading.Event()

    def watch() -> None:
        for line in proc.stdout:
            if "running" in line:
                started.set()
                return

    threading.Thread(target=watch, daemon=True).start()
    if not started.wait(timeout):
        pytest.fail("experiment did not start")
    time.sleep(settle)  # the first steps are slow (discovery completes, first-call imports)
    assert proc.poll() is None


def test_killed_node_is_named_the_others_stop_and_the_bag_stays_readable(tmp_path):
    from mmtla_control.tools.score import read_bag

    out = tmp_path / "exp"
    proc = _start_experiment(out, 50 + os.getpid() % 20)
    bag = out / "mmtla" / "bag"
    try:
        _wait_running(proc, bag)
        kids = _children(proc.pid)
        assert len(kids) == 5, kids
        os.kill(kids["mmtla-controller"], signal.SIGKILL)
        err = proc.stderr.read()
        proc.wait(timeout=60)
        time.sleep(0.5)
        alive = [n for n, p in kids.items() if _alive(p)]  # before the clean-up kills them
    finally:
        _cleanup(proc)
    assert proc.returncode == 3
    assert "controller" in err and "died" in err
    assert not alive, f"nodes left running: {alive}"  # every other node was stopped
    b = read_bag(bag)  # closed and readable
    n_cmd = len(b["cmd"]["t"])
    assert n_cmd > 10
    # every message up to the fault is there: steps 0..n-1 of the commands, contiguous,
    # and the plant published exactly one more step than it received commands for
    steps = [int(d[0]) for d in b["cmd"]["data"]]
    assert steps == list(range(n_cmd))
    # the plant stopped advancing at the fault: at most the commands still in flight
    # from the killed process when it died (never recorded) separate the two counts
    assert n_cmd <= len(b["encoders"]["t"]) <= n_cmd + 3
    record_fault("process", "SIGKILL to the controller mid-run (lockstep)",
                 f"named, others stopped, exit 3, bag readable ({n_cmd} steps)", "0")


@pytest.mark.parametrize("sig,code,ignored", [("SIGINT", 130, False), ("SIGTERM", 143, False),
                                              ("SIGINT", 130, True)])
def test_signal_to_the_orchestrator_stops_everything_and_closes_the_bag(tmp_path, sig, code,
                                                                        ignored):
    """``ignored``: the orchestrator was started with SIGINT ignored (as a shell starts a
    command with & without job control; Python keeps the disposition): it installs its
    handler, so SIGINT still stops it (before, it ran on to the horizon)."""
    from mmtla_control.tools.score import read_bag

    out = tmp_path / "exp"
    proc = _start_experiment(out, 50 + os.getpid() % 20 + (1 if sig == "SIGINT" else 2)
                             + (3 if ignored else 0), sigint_ignored=ignored)
    bag = out / "mmtla" / "bag"
    try:
        _wait_running(proc, bag)
        kids = _children(proc.pid)
        proc.send_signal(getattr(signal, sig))
        err, alive = _outcome(proc, kids)
    finally:
        _cleanup(proc)
    assert proc.returncode == code, err
    assert not alive, f"nodes left running: {alive}"
    assert "interrupted" in err
    b = read_bag(bag)
    steps = [int(d[0]) for d in b["cmd"]["data"]]
    assert steps == list(range(len(steps))) and len(steps) > 10
    assert (bag / "metadata.yaml").exists()
    record_fault("process", f"{sig} to the orchestrator mid-run",
                 f"all nodes stopped, bag closed with metadata, exit {code}", "0")


def _group(pgid: int) -> list[str]:
    """The running (not zombie) processes of a process group: ``pid name`` each."""
    return [f"{pid} {name}" for pid, name, fields in _running() if int(fields[2]) == pgid]


def test_a_signal_while_the_nodes_start_leaves_no_node_running(tmp_path):
    """SIGTERM as soon as the first node process exists (the orchestrator is starting the
    others, or its recorder): it stops the ones started, exits 143 and says so. Before,
    a stop there came before the clean-up's ``try`` and left the started nodes running
    with no parent. Every process of the run's process group counts, so a node started
    after the signal or already orphaned is seen too."""
    out = tmp_path / "exp"
    proc = _start_experiment(out, 50 + os.getpid() % 20 + 7)
    try:
        deadline = time.monotonic() + 120.0
        while not _children(proc.pid) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        assert _children(proc.pid), "no node process started"
        proc.send_signal(signal.SIGTERM)
        err = proc.stderr.read()
        proc.wait(timeout=60)
        deadline = time.monotonic() + 5.0  # a node SIGKILLed at the end: reaped by now
        while _group(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = _group(proc.pid)
    finally:
        _cleanup(proc)
    assert proc.returncode == 143, err
    assert not left, f"processes left running: {left}; orchestrator said: {err}"
    assert "interrupted" in err
    record_fault("process", "SIGTERM to the orchestrator while the nodes start",
                 "the started nodes stopped, exit 143", "0")


STARTUP_CASES = [  # (executable, node name, parameter, bad value)
    ("mmtla-bank", "estimator_bank", "adaptation_gain", -1.0),
    ("mmtla-bank", "estimator_bank", "N", 5),
    ("mmtla-weights", "second_level_weights", "gamma", -3.0),
    ("mmtla-weights", "second_level_weights", "N", 2),
    ("mmtla-controller", "controller", "gains_pitch", [1.0, -2.0, 3.0]),
    ("mmtla-controller", "controller", "gains_yaw", [1.0, 2.0]),
    ("mmtla-controller", "controller", "reference.pitch.type", "spline"),
    ("mmtla-controller", "controller", "reference.pitch.type", "square"),  # amp, period?
    ("mmtla-controller", "controller", "reference.yaw.value", float("nan")),
    ("mmtla-ekf", "ekf", "Q", [-1.0, 1.0, 1.0, 1.0, 1.0, 1.0]),
    ("mmtla-ekf", "ekf", "R", [0.1]),
    ("trms-plant", "plant", "watchdog_timeout", -1.0),
    ("trms-plant", "plant", "mode", "fast"),
]


def test_bad_parameters_in_a_params_file_stop_the_node_at_start_up_naming_them(tmp_path):
    """Each bad value: exit code 2 and one line naming the parameter; nothing spins."""
    import yaml

    env = ros_env(140 + os.getpid() % 15)
    rows = []
    # two at a time (the machine's cores): thirteen at once beside a busy core took
    # longer than a node's bounded teardown (SHUTDOWN_GRACE + 3 s) after its refusal,
    # and the watchdog's exit code 1 hid the code 2 under test
    for start in range(0, len(STARTUP_CASES), 2):
        batch = list(enumerate(STARTUP_CASES))[start:start + 2]
        procs = []
        try:
            for i, (exe, node, name, value) in batch:
                f = tmp_path / f"params_{i}.yaml"
                f.write_text(yaml.safe_dump({f"/t/{node}": {"ros__parameters": {name: value}}}))
                procs.append(subprocess.Popen(
                    [str(BIN / exe), "--ros-args", "-r", "__ns:=/t", "--params-file", str(f)],
                    env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
            for (_, (exe, _, name, value)), p in zip(batch, procs):
                _, err = p.communicate(timeout=120)
                rows.append((exe, name, value, p.returncode, err.strip().splitlines()[-1]))
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
    print("\nstart-up parameter rejection:")
    for exe, name, value, code, line in rows:
        setting = f"{name}={value!r}"
        print(f"  {exe:17s} {setting:42s} exit {code}: {line[:110]}")
    for exe, name, value, code, line in rows:
        assert code == 2, (exe, name, line)
        assert "not started" in line and name in line, (exe, name, line)
        record_fault("parameter", f"{exe} {name}={value!r} (params file)",
                     f"not started, exit {code}, names {name}")


@pytest.mark.parametrize("victim,exe", [("weights", "mmtla-weights"), ("bank", "mmtla-bank")])
def test_restarting_the_second_level_or_the_bank_degrades_and_then_resumes(victim, exe):
    """Kill a node mid-run: the controller holds its last combined estimate (WARN,
    degraded) and the loop goes on; restart it: fresh estimates return, the mode ends."""
    from diagnostic_msgs.msg import DiagnosticArray
    from test_nodes_lockstep import Loop, _in_process

    # the degraded loop runs a step per 5-6 ms: 5000 steps leave a restart that is slow to
    # come up (imports, compiled kernels; a loaded machine) 20 s, at little cost otherwise
    steps, kill_at = 5000, 400
    loop = Loop("mmtla", steps, 155 + (os.getpid() + (victim == "bank")) % 4)
    seen = []  # the controller's /diagnostics while it runs
    last = {}  # every loop node's last status: message and values (to say what failed)

    def on_diag(m):
        seen.extend((st.level, st.message) for st in m.status if st.name.endswith("/controller"))
        for st in m.status:
            last[st.name.rsplit("/", 1)[-1]] = (st.message, {kv.key: kv.value
                                                             for kv in st.values})

    loop.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    try:
        loop.start()
        loop.spin_until(kill_at, timeout=120)
        loop.procs.procs[victim].kill()
        loop.procs.procs[victim].wait(10)
        k_dead = len(loop.cmds)
        loop.spin_until(k_dead + 300, timeout=120, allow_dead=(victim,))  # degraded
        assert len(loop.cmds) >= k_dead + 300, "the loop stalled without the node"
        loop.procs.start(victim, exe, {"horizon_steps": str(steps)} if victim == "bank" else None)
        loop.spin_until(steps, timeout=240)
    finally:
        codes = loop.close()
    log = loop.procs.output("controller")
    u = loop.u()  # every step has its command
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 2.5)
    assert "degraded mode" in log, log[-2000:]
    degraded = [msg for level, msg in seen if msg.startswith("degraded")]
    assert degraded and all(level == b"\x01" for level, msg in seen
                            if msg.startswith("degraded")), seen[-5:]  # WARN, with the reason
    assert "holding the one of step" in degraded[0]
    m = re.search(r"left degraded mode after (\d+) steps", log)
    node = {"bank": "estimator_bank", "weights": "second_level_weights"}[victim]
    # what to read first when it fails: the restarted node's last status (a status from
    # the new process or none), its output, then the others' and the controller's log
    assert m, (f"restarted {node}: last status {last.get(node)}; output "
               f"{loop.procs.output(victim)[:800]!r}; the others: "
               f"{ {n: v for n, v in last.items() if n != node} }; commands {len(loop.cmds)}"
               f" of {steps}, killed at {k_dead}; controller: {log[-800:]}")
    held = int(m.group(1))
    assert 300 <= held < steps - k_dead, held  # resumed well before the end
    # up to the fault the run is the undisturbed lockstep run
    ref = _in_process("mmtla", kill_at)
    # the same step functions on the same doubles (messages carry them bit for bit); as for
    # the golden files, 1e-9 leaves room only for a reordered floating-point sum
    np.testing.assert_allclose(u[: kill_at - 5], ref[: kill_at - 5], rtol=0, atol=1e-9)
    assert codes["controller"] == 0 and codes[victim] == 0, codes
    record_fault("process", f"{victim} node SIGKILL at step {k_dead}, restarted later",
                 f"controller degraded {held} steps, then fresh estimates; every step "
                 "commanded", "0")


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of a given size (root only); skipped where mounting is not allowed."""
    mounts = []

    def make(size: str) -> Path:
        d = tmp_path / f"disk{len(mounts)}"
        d.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"cannot mount a small tmpfs here: {r.stderr.strip()}")
        mounts.append(d)
        return d

    yield make
    for d in mounts:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


def test_an_output_disk_too_small_is_refused_before_anything_starts(small_disk):
    out = small_disk("1m") / "exp"
    p = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", "trms_step",
         "--scheme", "mmtla", "--out", str(out), "--horizon", "2", "--no-progress"],
        env=ros_env(141 + os.getpid() % 15), capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert "not enough space" in p.stderr and "MB needed" in p.stderr
    assert not (out / "mmtla" / "plant.log").exists()  # no node was started
    record_fault("disk", "output on a 1 MB file system", "refused before start, exit 2")


def test_a_disk_that_fills_up_mid_run_stops_cleanly_and_says_so(small_disk):
    disk = small_disk("8m")
    out = disk / "exp"
    proc = _start_experiment(out, 142 + os.getpid() % 15, horizon="2.5")
    try:
        _wait_running(proc, out, settle=0.5)
        kids = _children(proc.pid)
        with open(disk / "filler", "wb") as f:  # take what is left
            try:
                while True:
                    f.write(b"\0" * 65536)
                    f.flush()
            except OSError:
                pass
        err, alive = _outcome(proc, kids)
    finally:
        _cleanup(proc)
    assert proc.returncode == 3, err
    assert "recording stopped at step" in err and "holds the steps before that only" in err, err
    assert "Traceback" not in err
    assert len(kids) == 5 and not alive, (kids, alive)  # every node was stopped
    step = re.search(r"recording stopped at step (\d+)", err).group(1)
    record_fault("disk", "output file system fills up mid-run",
                 f"stopped at step {step}, nodes stopped, exit 3, says the bag is partial",
                 "0 (nothing after the failed write)")


def test_a_stuck_encoder_holds_its_reading_for_the_stated_window_only():
    from mmtla_control.simulators.faults import EncoderFaults
    from trms_sim.model import TRMSPlant

    p = EncoderFaults(TRMSPlant(x0=[0.0, 1.0, 0.0, -1.0, 0.0, 0.0]), [(0.01, 0.02, 0, "pitch")])
    ys = []
    for _ in range(40):
        ys.append(p.measure())
        p.step(np.zeros(2), 1e-3)
    ys = np.array(ys)
    assert np.all(ys[10:30, 0] == ys[10, 0])  # pitch stuck from 10 ms to 30 ms
    assert ys[30, 0] > ys[29, 0] + 0.01  # free again: it jumps to the moving joint
    assert np.all(np.diff(ys[:, 1]) < 0)  # yaw never stuck
    assert p.stuck_samples == 20


def test_fault_scenario_keys_are_checked(tmp_path):
    import yaml

    from mmtla_control.scenario import ScenarioError, load_scenario, resolve_scenario

    d = yaml.safe_load(Path(resolve_scenario("trms_faults")).read_text())
    d["plant"]["faults"] = [{"t": 1.0, "stuck": "roll"}]
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(d))
    with pytest.raises(ScenarioError, match=r"bad.yaml.*plant.faults\[0\].stuck.*'roll'"):
        load_scenario(f)
    d["plant"]["faults"] = [{"t": 1.0, "stuck": "pitch", "for": 2.0}]
    f.write_text(yaml.safe_dump(d))
    with pytest.raises(ScenarioError, match="for"):
        load_scenario(f)


def test_plant_faults_over_nodes_equal_the_in_process_run_and_are_scored(tmp_path):
    """A rotor gain loss and a stuck encoder inside a short lockstep run: the nodes apply
    them exactly as the in-process loop does, and the recovery is reported."""
    from test_nodes_lockstep import Loop, _in_process

    from mmtla_control.runner import rows_for, run_scheme
    from mmtla_control.scenario import load_scenario
    from trms_sim import make_plant

    scn_file = scenario_variant(
        "trms_faults", tmp_path, name="trms_faults_short", horizon=0.4,
        plant={"changes": [{"t": 0.1, "scale": {"kt": 0.7}}],
               "faults": [{"t": 0.15, "stuck": "pitch", "duration": 0.1}]})
    steps = 400
    loop = Loop("mmtla", steps, 150 + os.getpid() % 5, scenario=str(scn_file))
    try:
        loop.start()
        loop.spin_until(steps, timeout=120)
    finally:
        codes = loop.close()
    assert all(c == 0 for c in codes.values()), codes
    ref = _in_process("mmtla", steps, str(scn_file))
    # the same step functions on the same doubles (messages carry them bit for bit); as for
    # the golden files, 1e-9 leaves room only for a reordered floating-point sum
    np.testing.assert_allclose(loop.u(), ref, rtol=0, atol=1e-9)
    scn = load_scenario(scn_file)
    rows = rows_for(scn, [run_scheme(scn, scn.schemes[0], make_plant=make_plant)])
    rec = rows[0]["extra"]["recovery"]
    assert [r["event"] for r in rec] == ["scale kt x0.7", "pitch encoder stuck",
                                         "pitch encoder free again"]
    assert all(r["peak_error"] is not None and r["peak_error"] >= 0 for r in rec)
    record_fault("plant", "30 % tail-rotor gain loss + pitch encoder stuck 0.1 s (nodes)",
                 "run continues, equals in-process to 1e-9, recovery reported", "0")


class LoneEKF:
    """An EKF node process fed by hand: publishers of ``encoders`` and ``cmd``, and what
    it answers (``est``: steps of its estimates, ``diag``: its /diagnostics values)."""

    def __init__(self, domain: int, ns: str, params: dict[str, str] | None = None) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rosproc import NodeProcesses
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from mmtla_control.nodes.executors import make_executor
        from mmtla_control.nodes.topics import lockstep_qos, record_qos

        self.rclpy, self.ns = rclpy, ns
        self.procs = NodeProcesses(domain, ns, {"scenario": "trms_step"})
        self.procs.start("ekf", "mmtla-ekf", params)
        os.environ.update({k: v for k, v in ros_env(domain).items() if k.startswith("ROS_")})
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("lone_ekf_test", namespace=ns, context=self.ctx)
        self.ex = make_executor("single", context=self.ctx)
        self.ex.add_node(self.node)
        self.est: list[int] = []
        self.diag: dict[str, str] = {}
        self.node.create_subscription(Float64MultiArray, "state_estimate",
                                      lambda m: self.est.append(int(m.data[0])), record_qos())
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.enc = self.node.create_publisher(JointState, "encoders", lockstep_qos())
        self.cmd = self.node.create_publisher(Float64MultiArray, "cmd", lockstep_qos())

    def _on_diag(self, m) -> None:
        for st in m.status:
            if st.name.endswith("/ekf"):
                self.diag.update({kv.key: kv.value for kv in st.values})

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.02)

    def wait_matched(self, timeout: float = 60.0) -> None:
        """Until the EKF and this node have matched both streams in DDS, from both sides
        (the EKF's own count on its /diagnostics, ``sub:<topic>``, and this node's
        writers'), not only in the graph: a stream matched later than the other arrives
        later as a burst (transient-local history), out of step with the other."""
        def ready() -> bool:
            return all(pub.get_subscription_count() >= 1
                       and int(self.diag.get(f"sub:{self.ns}/{topic}", 0)) >= 1
                       for topic, pub in (("encoders", self.enc), ("cmd", self.cmd)))

        deadline = time.monotonic() + timeout
        while not ready():
            assert time.monotonic() < deadline, f"EKF not matched in {timeout} s: {self.diag}"
            self.spin(0.1)

    def wait_estimates(self, n: int, timeout: float = 60.0) -> None:
        """Until ``n`` estimates have come (a bound, not a pace)."""
        deadline = time.monotonic() + timeout
        while len(self.est) < n and time.monotonic() < deadline:
            self.ex.spin_once(timeout_sec=0.02)

    def sample(self, t: float, pitch: float = 0.01) -> None:
        from mmtla_control import messages as msgs

        self.enc.publish(msgs.joint_state(("pitch", "yaw"), [pitch, 0.02], t))

    def command(self, k: int) -> None:
        from mmtla_control import messages as msgs

        self.cmd.publish(msgs.pack([("step", [k]), ("u", [0.5, 0.2]), ("saturated", [0.0])]))

    def close(self) -> dict[str, int]:
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)
        return self.procs.stop()


def test_the_ekf_rejects_stale_duplicate_and_off_grid_stamps_and_counts_them():
    """Encoder messages out of order, repeated or off the control grid, into a running
    EKF node: only in-order samples give estimates; the rest is counted on /diagnostics."""
    pytest.importorskip("rclpy")
    e = LoneEKF(143 + os.getpid() % 12, "/st")
    try:
        e.wait_matched()
        dt = 1e-3
        e.sample(0.0)
        e.command(0)
        e.sample(1 * dt)
        e.spin(0.5)
        e.sample(0.0)  # out of order (older than the current step)
        e.sample(1 * dt)  # duplicate of the current step
        e.sample(1.5 * dt)  # between two samples of the grid
        e.command(1)
        e.sample(2 * dt)
        e.spin(2.5)  # at least one diagnostics period
    finally:
        codes = e.close()
    assert e.est == [0, 1, 2], e.est  # only the in-order samples were used
    assert int(e.diag["stale"]) == 2 and int(e.diag["rejected"]) == 1, e.diag
    assert codes["ekf"] == 0
    record_fault("message", "encoder stamps: older, duplicate, off the grid (EKF)",
                 "rejected and counted (stale 2, rejected 1); estimates only in order", "0")


@pytest.mark.parametrize("victim", ["controller", "ekf_controller"])
def test_realtime_loop_with_a_killed_controller_gets_zero_volts_within_the_timeout(
        tmp_path, victim):
    """The five-node loop on the wall clock (200 Hz): SIGKILL to the controller, and the
    plant's watchdog applies zero volts within its timeout (plus a period) of the last
    command it received, on the plant's own clock. ``ekf_controller``: the EKF and the
    controller in one process (``--compose path``), killed together.

    The bound is on what the plant measured at the trip (``watchdog_last_gap_ms``, no
    command for this long, less ``watchdog_last_tick_late_ms``, how late that tick was
    against the grid): a tick on time trips within timeout + one period (+ the 0.1
    period a tick may come early and still be its step's); a tick a loaded machine
    delays trips as much later, which is the machine's doing, not the watchdog's. The
    delay seen by this observer from the kill is recorded, not asserted (it adds the
    observer's and the delivery's lag)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray
    from test_nodes_lockstep import Loop

    from mmtla_control import messages as msgs
    from mmtla_control.nodes.topics import record_qos

    dt = 0.005
    scn = scenario_variant("trms_step", tmp_path, name="trms_step_rt", horizon=8.0,
                           control_period=dt)
    timeout = 0.05
    loop = Loop("mmtla", 1600, 146 + os.getpid() % 9, scenario=str(scn),
                plant_params={"mode": "realtime", "watchdog_timeout": str(timeout)},
                compose=victim == "ekf_controller")
    applied = []
    plant_status: list[dict[str, str]] = []
    loop.node.create_subscription(
        Float64MultiArray, "debug/applied",
        lambda m: applied.append((time.monotonic(), msgs.unpack(
            m, [("step", 1), ("u", 2), ("watchdog", 1)]))), record_qos())

    def on_status(msg) -> None:
        plant_status.extend({kv.key: kv.value for kv in st.values} for st in msg.status
                            if st.name == loop.ns + "/plant")

    loop.node.create_subscription(DiagnosticArray, "/diagnostics", on_status, 50)
    try:
        loop.start()
        loop.spin_until(300, timeout=60)
        t_kill = time.monotonic()
        loop.procs.procs[victim].kill()
        # until the plant has reported its trip on /diagnostics (once a second) and this
        # observer has the zero-volt periods (a loaded observer may take a while)
        end = t_kill + 60.0
        before = [f for t, f in applied if t < t_kill]
        # trips before the kill (a host that held the loop up for 10 periods: counted and
        # reported, not this test's subject): the kill's is the next one
        flags = [f["watchdog"][0] > 0.5 for f in before]
        earlier = sum(b and not a for a, b in zip([False, *flags], flags))
        while time.monotonic() < end and not (
                any(t >= t_kill and f["watchdog"][0] > 0.5 for t, f in applied[-20:])
                and any(int(s.get("watchdog_trips", 0)) > earlier for s in plant_status)):
            loop.ex.spin_once(timeout_sec=0.01)
        for _ in range(20):  # a few more periods of zero volts
            loop.ex.spin_once(timeout_sec=0.01)
    finally:
        loop.close()
    tripped = [(t, f) for t, f in applied if t >= t_kill and f["watchdog"][0] > 0.5]
    # running normally when killed: commands came in the last periods before the kill
    assert before and not any(flags[-10:]), (
        "watchdog active just before the kill at steps",
        [int(f["step"][0]) for f in before[-50:] if f["watchdog"][0] > 0.5], plant_status[-1:])
    assert tripped, "the watchdog never tripped"
    assert all(np.all(f["u"] == 0.0) for _, f in tripped)
    trip = next(s for s in plant_status if int(s["watchdog_trips"]) > earlier)
    assert int(trip["watchdog_trips"]) == earlier + 1, trip
    gap = float(trip["watchdog_last_gap_ms"]) * 1e-3
    late = float(trip["watchdog_last_tick_late_ms"]) * 1e-3
    assert gap > timeout, trip  # no trip before the timeout
    assert gap - late <= timeout + 1.1 * dt + 1e-4, trip  # the first tick after it
    delay = tripped[0][0] - t_kill
    record_fault("process", f"SIGKILL to the {victim.replace('_', ' + ')} process, real "
                 "time at 200 Hz",
                 f"watchdog: zero volts {gap * 1e3:.0f} ms after the last command (timeout "
                 f"{timeout * 1e3:.0f} ms; tick {late * 1e3:.1f} ms late), seen "
                 f"{delay * 1e3:.0f} ms after the kill" + (
                     f" ({earlier} trip(s) before the kill: the host held the loop up)"
                     if earlier else ""), "-")


@pytest.mark.parametrize("max_lag", [0, 2])
def test_in_real_time_the_ekf_goes_on_without_a_lost_command(max_lag):
    """Command 2 never comes: in lockstep (max_lag_steps 0) the EKF waits for it; with
    max_lag_steps 2 it predicts with the held command once sample 4 is there."""
    pytest.importorskip("rclpy")
    e = LoneEKF(130 + max_lag + 3 * (os.getpid() % 3), "/lag",
                {"max_lag_steps": str(max_lag)})
    # the estimates each sample makes possible (estimate k needs sample k and command
    # k - 1; command 2 never comes, and with max_lag_steps 2 sample 4 releases step 3)
    due = {0: {0: 1, 1: 2, 2: 3}, 2: {0: 1, 1: 2, 2: 3, 4: 5, 5: 6}}[max_lag]
    try:
        e.wait_matched()
        for k in range(6):
            e.sample(k * 1e-3, pitch=0.01 * k)
            if k != 2:
                e.command(k)
            if k in due:  # the next sample only once this one has been used
                e.wait_estimates(due[k])
        e.spin(2.5)  # nothing more comes (lockstep), and the diagnostics report the count
    finally:
        codes = e.close()
    assert codes["ekf"] == 0
    if max_lag == 0:
        assert e.est == [0, 1, 2], e.est  # lockstep: waits for command 2
        assert int(e.diag["skipped"]) == 0
    else:
        assert e.est == [0, 1, 2, 3, 4, 5], e.est
        assert int(e.diag["skipped"]) == 1, e.diag
        record_fault("message", "a command lost in real time (EKF, max_lag_steps 2)",
                     "held the last command for that step, went on; counted (skipped 1)",
                     "0")
