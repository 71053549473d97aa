"""The five-node TRMS loop in lockstep equals the in-process simulation."""

import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosproc import NodeProcesses, ros_env

rclpy = pytest.importorskip("rclpy")

STEPS = 300


def _in_process(scheme_name: str, steps: int, scenario: str = "trms_step") -> np.ndarray:
    from mmtla_control.core.loop import simulate_mimo
    from mmtla_control.runner import build_parts
    from mmtla_control.scenario import load_scenario, resolve_scenario

    scn = load_scenario(resolve_scenario(scenario))
    if scn.plant == "heli":
        from heli_sim import make_plant
    else:
        from trms_sim import make_plant
    spec = {s.name: s for s in scn.schemes}[scheme_name]
    parts = build_parts(scn, spec)
    res = simulate_mimo(make_plant(scn, "thesis"), parts.scheme, parts.controller,
                        parts.reference, parts.order, steps * scn.control_period,
                        scn.control_period, parts.observer, "nominal", parts.nominal,
                        record_every=1, freeze_when_saturated=scn.freeze_when_saturated,
                        outputs=parts.outputs)
    return res.u


class Loop:
    """The five loop nodes as processes plus an observer node in this process.

    The observer records every command (``watch="cmd"``), or, for a benchmark that
    must not load the loop, follows only the plant's ``/diagnostics`` (``watch=
    "diagnostics"``: ``n_cmds`` is then the plant's step, and ``plant_status`` its
    last status values, among them the lockstep rate it measured).
    """

    def __init__(self, scheme: str, steps: int, domain: int, scenario: str = "trms_step",
                 plant: str = "trms-plant", plant_params: dict[str, str] | None = None,
                 watch: str = "cmd", node_params: dict[str, dict[str, str]] | None = None,
                 record_reference: bool = False, sim_time: bool | None = None,
                 node_env: dict[str, dict[str, str]] | None = None,
                 compose: bool | str = False) -> None:
        from mmtla_control.tools.experiment import COMPOSED, RIG, composition

        how = composition("lockstep", compose)  # the orchestrator's arrangements
        self.domain, self.steps, self.ns = domain, steps, "/trms"
        os.environ.update({k: v for k, v in ros_env(domain).items() if k.startswith("ROS_")})
        self.procs = NodeProcesses(domain, self.ns, {"scenario": scenario, "scheme": scheme})
        node_params, node_env = node_params or {}, node_env or {}
        plant_params = {"horizon_steps": str(steps), **(plant_params or {})}
        loop = [("ekf", "mmtla-ekf"), ("bank", "mmtla-bank"), ("weights", "mmtla-weights"),
                ("controller", "mmtla-controller")]
        if how != "none":  # several nodes of one process
            # its -p options apply to every node it holds: they must not differ
            assert node_params.get("ekf") == node_params.get("controller"), node_params
            assert node_env.get("ekf") == node_env.get("controller"), node_env
            together = COMPOSED if how == "path" else RIG["trms"]
            loop = [together[:2], *loop[1:3]]
            node_params = {**node_params, together[0]: node_params.get("ekf", {})}
            node_env = {**node_env, together[0]: node_env.get("ekf", {})}
        if how == "rig":  # the plant's parameters too (each node reads its own)
            assert plant_params.get("mode") == "realtime", "the rig composition runs " \
                "in real time here (lockstep: mmtla-experiment --compose rig)"
            plant_env, path_env = node_env.get("plant") or {}, node_env[together[0]]
            assert all(path_env.get(k, v) == v for k, v in plant_env.items()), node_env
            node_env[together[0]] = {**path_env, **plant_env}  # e.g. the DMA latency
            node_params[together[0]] = {**plant_params, **node_params[together[0]]}
        else:
            self.procs.start("plant", plant, plant_params, env=node_env.get("plant"))
        for name, exe in loop:
            extra = {"horizon_steps": str(steps)} if name == "bank" else {}
            if sim_time is None:  # lockstep: on the plant's /clock as mmtla-experiment
                sim_time = (plant_params or {}).get("mode") != "realtime"  # runs them
            if sim_time:
                extra["use_sim_time"] = "true"
            self.procs.start(name, exe, {**extra, **node_params.get(name, {})},
                             env=node_env.get(name) or None)
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Float64MultiArray

        from mmtla_control.nodes.topics import record_qos

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("test_observer", namespace=self.ns, context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.cmds: dict[int, np.ndarray] = {}
        self.n_cmds = 0  # commands seen
        self.store = True  # keep every command (False: count only, for long runs)
        self.watch = watch
        self.refs: dict[int, np.ndarray] = {}  # step -> y_d and its derivatives, flat
        if record_reference:
            self.node.create_subscription(Float64MultiArray, "reference", self._on_ref,
                                          record_qos())
        self.plant_status: dict[str, str] = {}
        if watch == "cmd":
            self.node.create_subscription(Float64MultiArray, "cmd", self._on_cmd, record_qos())
        else:
            from diagnostic_msgs.msg import DiagnosticArray

            self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_ref(self, msg) -> None:
        self.refs[int(msg.data[0])] = np.asarray(msg.data[1:], dtype=float)

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name == f"{self.ns}/plant":
                self.plant_status = {kv.key: kv.value for kv in st.values}
                self.n_cmds = max(self.n_cmds, int(self.plant_status.get("step", -1)))

    def _on_cmd(self, msg) -> None:
        from mmtla_control import messages as msgs

        f = msgs.unpack(msg, [("step", 1), ("u", 2), ("saturated", 1)])
        self.n_cmds += 1
        if self.store:
            self.cmds[int(f["step"][0])] = f["u"].copy()

    def start(self) -> None:
        from std_srvs.srv import Trigger

        from mmtla_control.nodes.matching import loop_watch

        client = self.node.create_client(Trigger, "start")
        watch = loop_watch(self.node, self.ns, {"cmd": 1} if self.watch == "cmd" else {})
        # the wait ends when every node reports its matching; the bound only catches a
        # loop that never comes up: in the loaded CI pass (make test-load, load average
        # ~25) the first loop's five processes had not all published a status after 60 s
        # (importing, loading the compiled kernels), none had died
        bound = 240.0
        deadline = time.monotonic() + bound
        while time.monotonic() < deadline:
            assert not self.procs.dead(), f"node died during start-up: {self.procs.dead()}"
            self.ex.spin_once(timeout_sec=0.05)
            if client.service_is_ready() and not watch.missing():
                break
        else:
            pytest.fail(f"graph not ready within {bound:g} s: {watch.missing()}")
        from mmtla_control.nodes.start_service import call_start

        call_start(client, lambda: self.ex.spin_once(timeout_sec=0.05),
                   lambda: self.n_cmds > 0)

    def spin_until(self, n: int, timeout: float = 60.0, allow_dead: tuple[str, ...] = ()) -> None:
        deadline = time.monotonic() + timeout
        while self.n_cmds < n and time.monotonic() < deadline:
            dead = [d for d in self.procs.dead() if d not in allow_dead]
            assert not dead, f"node died: {dead}"
            self.ex.spin_once(timeout_sec=0.02)

    def close(self) -> dict[str, int]:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        return self.procs.stop()

    def u(self) -> np.ndarray:
        assert sorted(self.cmds) == list(range(self.steps)), \
            f"got {len(self.cmds)} of {self.steps} commands"
        return np.array([self.cmds[k] for k in range(self.steps)])


def _domain(offset: int) -> int:
    return 20 + 3 * (os.getpid() % 25) + offset


@pytest.mark.parametrize("scheme,executor", [("mmtla", "events"), ("single", "events"),
                                             ("mmtla", "single")])
def test_lockstep_five_node_loop_equals_in_process(scheme, executor, monkeypatch):
    monkeypatch.setenv("MMTLA_EXECUTOR", executor)  # the node processes inherit it
    loop = Loop(scheme, STEPS, _domain(0 if scheme == "mmtla" else 1) + (61 if executor ==
                                                                          "single" else 0))
    try:
        loop.start()
        loop.spin_until(STEPS)
    finally:
        codes = loop.close()
    assert all(c == 0 for c in codes.values()), (  # clean SIGINT shutdown; else say why
        codes, {n: loop.procs.output(n)[-3000:] for n, c in codes.items() if c != 0})
    # the same step functions on the same doubles (messages carry them bit for bit); as for
    # the golden files, 1e-9 leaves room only for a reordered floating-point sum
    np.testing.assert_allclose(loop.u(), _in_process(scheme, STEPS), rtol=0, atol=1e-9)


def test_ekf_and_controller_composed_in_one_process_equal_the_in_process_run():
    """``mmtla-ekf-controller``: the EKF and the controller as two nodes of one process,
    one executor. Four processes make the loop; both nodes report on /diagnostics under
    their own names, and the commands are the in-process run's to 1e-9, as with five."""
    from diagnostic_msgs.msg import DiagnosticArray

    loop = Loop("mmtla", STEPS, _domain(8) + 60, compose=True)
    seen: set[str] = set()
    loop.node.create_subscription(DiagnosticArray, "/diagnostics",
                                  lambda m: seen.update(st.name for st in m.status), 50)
    assert sorted(loop.procs.procs) == ["bank", "ekf_controller", "plant", "weights"]
    try:
        loop.start()
        loop.spin_until(STEPS)
        deadline = time.monotonic() + 10.0
        while not {"/trms/ekf", "/trms/controller"} <= seen and time.monotonic() < deadline:
            loop.ex.spin_once(timeout_sec=0.05)
    finally:
        codes = loop.close()
    assert all(c == 0 for c in codes.values()), (
        codes, {n: loop.procs.output(n)[-3000:] for n, c in codes.items() if c != 0})
    assert {"/trms/ekf", "/trms/controller"} <= seen, seen
    np.testing.assert_allclose(loop.u(), _in_process("mmtla", STEPS), rtol=0, atol=1e-9)


def test_a_composed_process_with_a_bad_parameter_starts_neither_node():
    """A parameter one of the two nodes refuses: the process exits with code 2 and one
    line naming that node (its ROS name), the parameter and the reason."""
    import subprocess

    p = subprocess.run([str(Path(sys.executable).parent / "mmtla-ekf-controller"),
                        "--ros-args", "-p", "scenario:=trms_step", "-p", "scheme:=mmtla",
                        "-p", "estimate_timeout:=-1.0"],
                       env=ros_env(_domain(8) + 61), capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2, p.stdout + p.stderr
    line = p.stderr.strip().splitlines()[-1]
    assert line.startswith("mmtla-ekf-controller: not started: controller: "), line
    assert "estimate_timeout" in line, line


class LiveSetter:
    """Live changes to the running controller through this observer's parameter client
    (milliseconds, where a ``mmtla-tune`` process takes about a second to start while a
    lockstep loop runs 1-2 thousand steps a second), and the steps at which the
    controller applied each, as it stamps them on ``parameter_changes``."""

    def __init__(self, loop: Loop, dt: float, node: str = "/trms/controller") -> None:
        from rcl_interfaces.msg import ParameterEvent
        from rclpy.parameter_client import AsyncParameterClient

        from mmtla_control.nodes.topics import record_qos

        self.loop, self.dt, self.name = loop, dt, node
        self.took_effect: dict[str, list[int]] = {}  # parameter -> steps applied at
        loop.node.create_subscription(ParameterEvent, "parameter_changes", self._on_change,
                                      record_qos())
        self.client = AsyncParameterClient(loop.node, node)

    def _on_change(self, ev) -> None:
        if ev.node == self.name:
            for prm in ev.changed_parameters:
                self.took_effect.setdefault(prm.name, []).append(
                    int(round((ev.stamp.sec + 1e-9 * ev.stamp.nanosec) / self.dt)))

    def wait_for_services(self) -> None:
        assert self.client.wait_for_services(timeout_sec=120.0), "no parameter services"

    def set_now(self, name: str, value):
        """Set ``name`` and wait for the node's answer (its ``SetParametersResult``)."""
        from mmtla_control.tools.tune import parameter_of

        fut = self.client.set_parameters([parameter_of(name, value)])
        deadline = time.monotonic() + 60.0
        while not fut.done() and time.monotonic() < deadline:
            self.loop.ex.spin_once(timeout_sec=0.01)
        assert fut.done(), f"{self.name} did not answer the change of {name}"
        return fut.result().results[0]

    def wait_traced(self, names: list[str], timeout: float = 10.0) -> None:
        """Spin until the trace has a step for each of ``names`` (its last events)."""
        deadline = time.monotonic() + timeout
        while (not all(n in self.took_effect for n in names)
               and time.monotonic() < deadline):
            self.loop.ex.spin_once(timeout_sec=0.01)


def test_live_tuning_rejects_bad_gains_and_applies_good_ones():
    """Gains set on the running controller: ``mmtla-tune`` with non-Hurwitz gains is
    refused with the reason (exit 1) and changes nothing; good gains take effect at a
    step the controller stamps on ``parameter_changes``: every command before it is the
    untuned run's, the response after it differs. The good change goes through this
    observer's parameter client, a few milliseconds after step 300: a lockstep loop runs
    1-2 thousand steps a second, so a change sent by a second ``mmtla-tune`` process
    (about a second to start, more under load) could land after the run's last step
    (seen once in CI). The command line's successful set is tested in test_tuning."""
    import subprocess

    steps, dt, good_gains = 4000, 1e-3, [30.0, 60.0, 30.0]
    loop = Loop("mmtla", steps, _domain(2))
    env = ros_env(loop.domain)
    tune = str(Path(sys.executable).parent / "mmtla-tune")
    live = LiveSetter(loop, dt)
    try:
        live.wait_for_services()
        loop.start()
        loop.spin_until(300)
        good = live.set_now("gains_yaw", good_gains)
        bad = subprocess.run([tune, "/trms/controller", "gains_yaw", "[1.0, -2.0, 3.0]"],
                             env=env, capture_output=True, text=True, timeout=60)
        got = subprocess.run([tune, "/trms/controller", "gains_yaw", "--get"],
                             env=env, capture_output=True, text=True, timeout=60)
        loop.spin_until(steps)
        live.wait_traced(["gains_yaw"])
    finally:
        codes = loop.close()
    assert good.successful, good.reason
    assert bad.returncode == 1 and "not Hurwitz" in bad.stderr, bad.stderr
    assert "[30.0, 60.0, 30.0]" in got.stdout, got.stdout  # the refused change left it
    assert all(c == 0 for c in codes.values()), codes
    assert list(live.took_effect) == ["gains_yaw"], live.took_effect
    (k,) = live.took_effect["gains_yaw"]  # the good change only, once
    assert 300 <= k < steps - 500, f"the change took effect at step {k} of {steps}"
    u, ref = loop.u(), _in_process("mmtla", steps)
    np.testing.assert_allclose(u[:k], ref[:k], rtol=0, atol=1e-9)  # before: identical
    assert np.max(np.abs(u[k:, 1] - ref[k:, 1])) > 1e-3  # after: a different response


def test_reference_settings_are_parameters_at_start_up_and_live():
    """reference.<output>.*: another type from the command line, live changes from the
    step the controller stamps on ``parameter_changes``, bad values and the read-only
    type refused by ``mmtla-tune`` with the reason. The good changes go through this
    observer's parameter client right after step 300 (a ``mmtla-tune`` process takes
    about a second to start, and the 6000-step lockstep run can end first: seen in CI);
    the refused ones through the tool, once the good ones are in."""
    import subprocess

    steps, dt = 6000, 1e-3
    loop = Loop("mmtla", steps, _domain(7) + 60, record_reference=True, node_params={
        "controller": {"reference.yaw.type": "sine", "reference.yaw.amp": "0.2",
                       "reference.yaw.omega": "0.5"}})
    env = ros_env(loop.domain)
    tune = str(Path(sys.executable).parent / "mmtla-tune")
    live = LiveSetter(loop, dt)

    def run(*args):
        return subprocess.run([tune, "/trms/controller", *args], env=env, capture_output=True,
                              text=True, timeout=60)

    try:
        live.wait_for_services()
        loop.start()
        loop.spin_until(300)
        good_pitch = live.set_now("reference.pitch.value", 0.3)
        good_amp = live.set_now("reference.yaw.amp", 1.0)
        bad_nan = run("reference.pitch.value", ".nan")
        bad_type = run("reference.yaw.type", "step")
        bad_omega = run("reference.yaw.omega", "[1.0]")
        loop.spin_until(steps)
        deadline = time.monotonic() + 10
        while len(loop.refs) < steps and time.monotonic() < deadline:
            loop.ex.spin_once(timeout_sec=0.05)
        live.wait_traced(["reference.pitch.value", "reference.yaw.amp"])
    finally:
        codes = loop.close()
    assert all(c == 0 for c in codes.values()), codes
    assert bad_nan.returncode == 1 and "reference.pitch.value" in bad_nan.stderr \
        and "finite" in bad_nan.stderr, bad_nan.stderr
    assert bad_type.returncode == 1, bad_type.stderr  # structural: read-only
    assert bad_omega.returncode == 1, bad_omega.stderr  # wrong type
    assert good_pitch.successful and good_amp.successful, (good_pitch.reason,
                                                           good_amp.reason)
    # each good change applied once, at a step of the run; the refused ones never
    took_effect = live.took_effect
    assert sorted(took_effect) == ["reference.pitch.value", "reference.yaw.amp"], took_effect
    (k_pitch,), (k_yaw,) = took_effect["reference.pitch.value"], took_effect["reference.yaw.amp"]
    assert 300 <= k_pitch <= k_yaw < steps, took_effect  # in call order
    assert sorted(loop.refs) == list(range(steps))
    yd = np.array([loop.refs[k] for k in range(steps)]).reshape(steps, 2, 4)
    t = np.arange(steps) * dt
    # pitch: the scenario's step 0.5, then 0.3 from the step the change took effect on
    switch = int(np.argmax(yd[:, 0, 0] < 0.4))
    assert switch == k_pitch, (k_pitch, switch)
    assert np.all(yd[:switch, 0, 0] == 0.5) and np.all(yd[switch:, 0, 0] == 0.3)
    assert np.all(yd[:, 0, 1:] == 0.0)
    # yaw: the sine set at start-up (value and derivatives), amplitude 1 after the change
    def misfit(a):  # worst deviation from the sine of amplitude a over y_d ... y_d'''
        return np.max(np.abs(np.stack([
            yd[:, 1, d] - a * 0.5**d * np.sin(0.5 * t + 0.5 * np.pi * d) for d in range(4)])),
            axis=0)

    after = misfit(1.0) < misfit(0.2)  # which amplitude each step used
    changed = int(np.argmax(after))
    assert after[-1] and np.all(after[changed:]) and not np.any(after[:changed])
    assert changed == k_yaw, (k_yaw, changed)
    amp = np.where(after, 1.0, 0.2)
    for d in range(4):
        want = amp * 0.5**d * np.sin(0.5 * t + 0.5 * np.pi * d)
        np.testing.assert_allclose(yd[:, 1, d], want, rtol=0, atol=1e-12)


def test_lockstep_helicopter_loop_equals_in_process():
    loop = Loop("mmtla", STEPS, _domain(3) + 60, scenario="heli_square", plant="heli-plant")
    try:
        loop.start()
        loop.spin_until(STEPS)
    finally:
        codes = loop.close()
    assert all(c == 0 for c in codes.values()), codes
    np.testing.assert_allclose(loop.u(), _in_process("mmtla", STEPS, "heli_square"),
                               rtol=0, atol=1e-9)


def test_every_node_reports_on_diagnostics():
    from diagnostic_msgs.msg import DiagnosticArray

    loop = Loop("mmtla", STEPS, _domain(4) + 60)
    seen: dict[str, object] = {}
    stamps: dict[str, float] = {}

    def on_diag(arr):
        for st in arr.status:
            if st.name.startswith("/trms/"):
                seen[st.name] = st
                if loop.n_cmds >= STEPS:  # the loop is over: sim time stands still
                    stamps[st.name] = arr.header.stamp.sec + 1e-9 * arr.header.stamp.nanosec

    loop.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    names = {f"/trms/{n}" for n in ("plant", "ekf", "estimator_bank", "second_level_weights",
                                    "controller")}
    try:
        loop.start()
        loop.spin_until(STEPS)
        deadline = time.monotonic() + 10.0
        while not names <= set(stamps) and time.monotonic() < deadline:
            loop.ex.spin_once(timeout_sec=0.05)
    finally:
        codes = loop.close()
    assert names <= set(seen), f"no diagnostics from {names - set(seen)}"
    # the loop nodes run on sim time (their stamps are the plant's /clock, not the wall
    # clock) and their diagnostics go on while it stands still (steady-clock timers)
    assert names <= set(stamps), f"no diagnostics after the run from {names - set(stamps)}"
    for n in names - {"/trms/plant"}:
        assert 0.0 <= stamps[n] <= STEPS * 1e-3, (n, stamps[n])
    ctl = seen["/trms/controller"]
    keys = {kv.key for kv in ctl.values}
    assert {"saturated", "near_singular", "min_sigma", "non_finite", "rejected"} <= keys
    assert ctl.level[0] in (0, 1) and ctl.message  # OK or WARN (saturation), with a reason
    assert all(c == 0 for c in codes.values()), codes


@pytest.mark.parametrize("executor", ["events", "single"])
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGINT, started with it ignored"])
def test_a_node_exits_cleanly_on_sigint_and_sigterm(sig, executor):
    """Also when started with SIGINT ignored (a shell does that to a command started
    with & without job control, and Python keeps it ignored): the orchestrator's SIGINT
    still stops it (rclpy's own handler and the one the node installs)."""
    import signal
    import subprocess

    env = ros_env(_domain(5) + 60)
    env["MMTLA_EXECUTOR"] = executor
    ignored = sig.endswith("ignored")
    p = subprocess.Popen([str(Path(sys.executable).parent / "mmtla-controller"), "--ros-args",
                          "-p", "scenario:=trms_step"], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT,
                         preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
                         if ignored else None)
    sig = sig.split(",")[0]
    # the node is spinning (its handlers installed) once its first /diagnostics is out;
    # a signal sent before would hit a process still importing, with SIGINT ignored
    _wait_for_diagnostics(env, "/controller", p)
    p.send_signal(getattr(signal, sig))
    assert p.wait(60) == 0
    # stopped at once, not ended by the shutdown guard after SHUTDOWN_GRACE (exit code 0
    # as well, which once hid a teardown that hung: spin._exit_now)
    out = p.stdout.read().decode(errors="replace")
    assert "did not shut down" not in out, out[-2000:]


def _wait_for_diagnostics(env: dict[str, str], name: str, p, timeout: float = 120.0) -> None:
    """Wait until the node ``name`` (started as process ``p``) publishes /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    os.environ.update({k: v for k, v in env.items() if k.startswith("ROS_")})
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("diagnostics_watch", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    seen: set[str] = set()
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: seen.update(st.name for st in m.status), 10)
    try:
        deadline = time.monotonic() + timeout
        while name not in seen:
            assert p.poll() is None, p.stdout.read()
            assert time.monotonic() < deadline, f"no /diagnostics from {name} in {timeout} s"
            ex.spin_once(timeout_sec=0.1)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_an_unknown_executor_is_refused_with_its_name():
    import subprocess

    env = ros_env(_domain(5) + 62)
    env["MMTLA_EXECUTOR"] = "multi"
    p = subprocess.run([str(Path(sys.executable).parent / "mmtla-bank")], env=env,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode != 0 and "MMTLA_EXECUTOR" in p.stderr and "'multi'" in p.stderr


@pytest.mark.parametrize("executor", ["events", "single"])
def test_a_node_whose_spin_loop_hangs_is_ended_with_its_traceback(executor, tmp_path):
    """The liveness watchdog: a callback that never returns (here: sleeps) ends the
    process with code 1 and the Python tracebacks on stderr, instead of a silent hang."""
    import subprocess

    script = tmp_path / "hung_node.py"
    script.write_text(
        "import sys, time\n"
        "from mmtla_control.nodes.spin import run\n"
        "def make():\n"
        "    import rclpy\n"
        "    node = rclpy.create_node('hung')\n"
        "    node.create_timer(0.2, lambda: time.sleep(60))  # a callback that hangs\n"
        "    return node\n"
        "sys.exit(run(make, sys.argv))\n")
    env = ros_env(_domain(5) + 63)
    env.update(MMTLA_EXECUTOR=executor, MMTLA_LIVENESS="1.5")
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, str(script)], env=env, capture_output=True,
                       text=True, timeout=60)
    took = time.monotonic() - t0
    assert p.returncode == 1, (p.returncode, p.stderr[-500:])
    assert "Timeout" in p.stderr and "hung_node.py" in p.stderr, p.stderr[-800:]
    assert took < 20.0, took


def test_a_stop_whose_interrupt_python_swallowed_still_stops_the_node(tmp_path):
    """SIGTERM while a finalizer runs during start-up (``gc.collect`` before spinning, an
    object's ``__del__``): the handler's KeyboardInterrupt is printed as "Exception
    ignored" and dropped by Python. The node must stop all the same, exit 0, instead of
    spinning on (seen in CI: a node given SIGTERM during start-up outlived 15 s)."""
    import subprocess

    script = tmp_path / "swallow_node.py"
    script.write_text(
        "import os, signal, sys\n"
        "from mmtla_control.nodes.spin import run\n"
        "class Finalized:\n"
        "    def __del__(self):\n"
        "        os.kill(os.getpid(), signal.SIGTERM)\n"
        "        sum(range(10))  # Python code: the handler runs here, inside __del__\n"
        "def make():\n"
        "    import rclpy\n"
        "    Finalized()  # dropped at once: its __del__ runs\n"
        "    print('past the finalizer', flush=True)\n"
        "    return rclpy.create_node('swallow')\n"
        "sys.exit(run(make, sys.argv))\n")
    p = subprocess.run([sys.executable, str(script)], env=ros_env(_domain(5) + 64),
                       capture_output=True, text=True, timeout=60)
    assert "past the finalizer" in p.stdout, (p.stdout, p.stderr[-800:])
    assert "Exception ignored" in p.stderr and "KeyboardInterrupt" in p.stderr, p.stderr
    assert p.returncode == 0, (p.returncode, p.stderr[-800:])


def test_tunable_parameters_reject_bad_values_with_a_reason():
    """Covariances, adaptation gain, weight gain: bad values rejected, node unchanged."""
    import subprocess

    loop = Loop("mmtla", 200, _domain(6) + 60)
    env = ros_env(loop.domain)
    tune = str(Path(sys.executable).parent / "mmtla-tune")

    def run(*args):
        # each call waits for the node's parameter services and answer (up to 60 s on a
        # loaded machine; the default 10 s ran out there and looked like a rejection)
        return subprocess.run([tune, *args, "--timeout", "60"], env=env, capture_output=True,
                              text=True, timeout=180)

    try:
        loop.start()
        loop.spin_until(200)
        bad_q = run("/trms/ekf", "Q", "[1.0, -1.0, 1.0, 1.0, 1.0, 1.0]")
        bad_q_size = run("/trms/ekf", "Q", "[1.0, 1.0]")
        good_r = run("/trms/ekf", "R", "[0.02, 0.02]")
        bad_gain = run("/trms/estimator_bank", "adaptation_gain", "-3.0")
        good_gain = run("/trms/estimator_bank", "adaptation_gain", "50.0")
        bad_w = run("/trms/second_level_weights", "gamma", "-1.0")
        read_only = run("/trms/estimator_bank", "N", "7")
        q_now = run("/trms/ekf", "Q", "--get")
        bad_lim = run("/trms/controller", "u_limit", "0.0")
        box = run("/trms/estimator_bank", "box_lower", "[0.0]")
        good_lim = run("/trms/controller", "u_limit", "0.5")
        bad_timeout = run("/trms/controller", "estimate_timeout", "-1.0")
        good_timeout = run("/trms/controller", "estimate_timeout", "2")  # int -> float
    finally:
        codes = loop.close()
    assert bad_lim.returncode == 1 and "u_limit" in bad_lim.stderr, bad_lim.stderr
    assert box.returncode == 1  # the box is structural: read-only
    assert good_lim.returncode == 0, good_lim.stderr
    assert bad_timeout.returncode == 1 and "estimate_timeout" in bad_timeout.stderr
    assert good_timeout.returncode == 0, good_timeout.stderr
    assert bad_q.returncode == 1 and "> 0" in bad_q.stderr, bad_q.stderr
    assert bad_q_size.returncode == 1 and "needs 6" in bad_q_size.stderr
    assert good_r.returncode == 0, good_r.stderr
    assert bad_gain.returncode == 1, bad_gain.stderr
    assert good_gain.returncode == 0, good_gain.stderr
    assert bad_w.returncode == 1, bad_w.stderr
    assert read_only.returncode == 1  # structural parameters are read-only
    assert "-1.0" not in q_now.stdout  # the rejected value left the node unchanged
    assert all(c == 0 for c in codes.values()), codes


@pytest.mark.parametrize("value,ok", [("7", True), ("0", False), ("x", False)])
def test_mmtla_nice_lowers_the_whole_process_or_refuses_a_bad_value(value, ok):
    """MMTLA_NICE (the bank / weights off the sample-to-command path in real time): every
    thread of the node, the DDS threads created by rclpy.init included, runs at that
    niceness; a bad value stops the node with the reason."""
    import subprocess

    env = {**ros_env(_domain(7) + 60), "MMTLA_NICE": value}
    p = subprocess.Popen([str(Path(sys.executable).parent / "mmtla-weights"), "--ros-args",
                          "-r", "__ns:=/nice"], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    try:
        if not ok:
            out, _ = p.communicate(timeout=30)
            assert p.returncode != 0 and "MMTLA_NICE must be an integer 1-19" in out
            return
        def dds_threads(tasks: list[str]) -> int:
            """Threads of the node's rclpy.init (DDS names them ``dds.*``)."""
            n = 0
            for tid in tasks:
                try:
                    n += Path(f"/proc/{p.pid}/task/{tid}/comm").read_text().startswith("dds.")
                except OSError:  # a thread that ended meanwhile
                    pass
            return n

        # wait for rclpy.init's DDS threads (the module imports, rclpy's included, come
        # before the node's main applies MMTLA_NICE, with threads of their own)
        deadline = time.monotonic() + 30
        tasks: list[str] = []
        while time.monotonic() < deadline and (len(tasks) < 3 or not dds_threads(tasks)):
            assert p.poll() is None, p.stdout.read() if p.stdout else ""
            tasks = os.listdir(f"/proc/{p.pid}/task")
            time.sleep(0.2)
        assert len(tasks) >= 3, tasks  # the main thread and DDS threads
        for tid in tasks:
            stat = Path(f"/proc/{p.pid}/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
            assert int(stat[16]) == 7, (tid, stat[16])  # field 19 of stat: nice
    finally:
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                out = p.communicate()[0]
                pytest.fail(f"the node did not stop within 15 s of SIGTERM: {out[-2000:]}")
