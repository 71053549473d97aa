"""colcon and ``ros2 run``: the workspace builds with colcon, every executable resolves
through the ament index as ``ros2 run`` resolves it and starts, and a lockstep experiment
runs from the sourced install (its nodes started from there, not from the venv)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosproc import ros_env

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).parent / "colcon"
PACKAGES = ("mmtla_control", "trms_sim", "heli_sim")

if not COLCON.exists():
    if os.environ.get("CI"):  # CI installs it through requirements.txt: missing is a failure
        pytest.fail(f"colcon is not installed beside {sys.executable} (requirements.txt)",
                    pytrace=False)
    pytest.skip(f"colcon is not installed beside {sys.executable} (make venv installs it)",
                allow_module_level=True)
pytest.importorskip("rclpy")


def _sourced_env(install: Path) -> dict[str, str]:
    """The environment after ``source install/setup.bash`` (what a user's shell has)."""
    out = subprocess.run(["bash", "-c", f'. "{install}/setup.bash" && env -0'],
                         capture_output=True, check=True, timeout=60).stdout
    env = dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    return env


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """``colcon build --symlink-install`` of ros_ws into a temporary directory."""
    base = tmp_path_factory.mktemp("colcon")
    proc = subprocess.run(
        [str(COLCON), "--log-base", str(base / "log"), "build", "--symlink-install",
         "--base-paths", str(ROOT / "ros_ws" / "src"), "--build-base", str(base / "build"),
         "--install-base", str(base / "install")],
        cwd=base, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for pkg in PACKAGES:
        assert f"Finished <<< {pkg}" in proc.stdout, proc.stdout
    install = base / "install"
    return install, _sourced_env(install)


def _entry_points(pkg: str) -> dict[str, str]:
    """``name -> module:function`` of a package's console scripts (its setup.py)."""
    text = (ROOT / "ros_ws" / "src" / pkg / "setup.py").read_text()
    return dict(re.findall(r'"([\w-]+) = ([\w.]+:\w+)"', text))


def _documented_ros2_run() -> set[tuple[str, str]]:
    """Every ``ros2 run PKG EXE`` the user guide and the docs spell out, and the node
    table's ``PKG EXE`` pairs (its `ros2 run` column)."""
    found = set()
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("**/*.md"))]:
        text = doc.read_text()
        found |= set(re.findall(r"ros2 run ([a-z_]+) ([a-z][\w-]*)", text))
        found |= {(p, e) for p, e in re.findall(r"`(\w+) ([\w-]+)`", text) if p in PACKAGES}
    return found


def test_every_documented_ros2_run_executable_is_a_console_script():
    documented = _documented_ros2_run()
    assert documented, "the docs name no `ros2 run` executable"
    for pkg, exe in documented:
        assert exe in _entry_points(pkg), f"`ros2 run {pkg} {exe}` is documented, not built"


def test_colcon_install_resolves_every_executable_as_ros2_run_does(ws):
    from mmtla_control.tools.ament import find_executable, package_prefix

    install, env = ws
    prefixes = [Path(p) for p in env["AMENT_PREFIX_PATH"].split(os.pathsep) if p]
    for pkg in PACKAGES:
        assert package_prefix(pkg, prefixes) == install / pkg  # the ament index marker
        for exe in _entry_points(pkg):
            path = find_executable(pkg, exe, prefixes)
            assert path == install / pkg / "lib" / pkg / exe
            first = path.read_text().splitlines()[0]
            assert first == f"#!{sys.executable}", first  # colcon's interpreter, with rclpy
    # the sourced environment imports the packages from the colcon tree
    where = subprocess.run(
        [sys.executable, "-c", "import mmtla_control, trms_sim, heli_sim as h;"
         "print(mmtla_control.__file__, trms_sim.__file__, h.__file__)"],
        env=env, capture_output=True, text=True, timeout=60, check=True).stdout.split()
    assert all(w.startswith(str(install.parent / "build")) for w in where), where


#: The tools, started with --help (and mmtla-sim list, which loads every scenario).
TOOLS = ("mmtla-sim", "mmtla-tune", "mmtla-experiment", "mmtla-score", "mmtla-replay",
         "mmtla-start")


def test_every_tool_starts_from_the_colcon_install(ws):
    from mmtla_control.tools.ament import find_executable

    install, env = ws
    for exe in TOOLS:
        path = find_executable("mmtla_control", exe, [install / "mmtla_control"])
        proc = subprocess.run([str(path), "--help"], env=env, capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 0 and proc.stdout.startswith("usage:"), (exe, proc.stderr)
    listed = subprocess.run([str(install / "mmtla_control/lib/mmtla_control/mmtla-sim"),
                             "list"], env=env, capture_output=True, text=True, timeout=120)
    assert listed.returncode == 0, listed.stderr  # every shipped scenario loads from there
    assert {"case_3_1", "trms_step", "heli_square"} <= {
        ln.split()[0] for ln in listed.stdout.splitlines() if ln.strip()}


def test_every_node_starts_from_the_colcon_install_and_stops_on_sigint(ws):
    """Each node executable (the ``ros2 run`` name and the venv alias), started by its
    resolved path under a namespace of its own: up once its /diagnostics arrives (the
    node is spinning), then SIGINT and exit code 0."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from mmtla_control.tools.ament import find_executable

    install, env = ws
    prefixes = [install / p for p in PACKAGES]
    scenario = {"trms_sim": "trms_step", "heli_sim": "heli_square"}
    tools = set(TOOLS)
    nodes = [(pkg, exe) for pkg in PACKAGES for exe in _entry_points(pkg) if exe not in tools]
    # the four loop nodes, ekf_controller and the two plants and two plant_loops, each
    # under its ros2 run name and its venv alias
    assert len(nodes) == 18, nodes
    domain = 90 + os.getpid() % 10
    run_env = {**env, **{k: v for k, v in ros_env(domain).items() if k.startswith("ROS_")},
               "PYTHONUNBUFFERED": "1"}
    procs = {}
    ctx = Context()
    os.environ.update({k: run_env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE",
                                               "ROS_DOMAIN_ID")})
    rclpy.init(context=ctx)
    node = rclpy.create_node("colcon_watch", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    seen: set[str] = set()
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: seen.update(st.name for st in m.status), 100)
    try:
        for i, (pkg, exe) in enumerate(nodes):
            ns = f"/colcon_{i}"
            params = ["-p", f"scenario:={scenario.get(pkg, 'trms_step')}"]
            if pkg == "mmtla_control":
                params += ["-p", "scheme:=mmtla"]
            procs[ns] = (pkg, exe, subprocess.Popen(
                [str(find_executable(pkg, exe, prefixes)), "--ros-args", "-r", f"__ns:={ns}",
                 *params], env=run_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            up = {ns for ns in procs if any(s.startswith(ns + "/") for s in seen)}
            dead = [ns for ns, (_, _, p) in procs.items() if p.poll() is not None]
            if len(up) == len(procs) or dead:
                break
            ex.spin_once(timeout_sec=0.1)
        assert not dead, {procs[ns][:2]: procs[ns][2].communicate()[0][-2000:] for ns in dead}
        silent = [procs[n][:2] for n in procs if n not in up]
        assert not silent, f"no /diagnostics from {silent}"
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for _, _, p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        codes = {}
        for _, (pkg, exe, p) in procs.items():
            try:
                codes[(pkg, exe)] = p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                codes[(pkg, exe)] = -9
    assert all(c == 0 for c in codes.values()), codes


def test_lockstep_experiment_runs_from_the_sourced_colcon_install(ws, tmp_path):
    """``ros2 run mmtla_control mmtla-experiment``: the orchestrator and its five nodes
    come from the install (each node's log names the command it was started with) and
    the run scores like the in-process one."""
    from test_experiment import HORIZON, _in_process_metrics

    from mmtla_control.tools.ament import find_executable
    from mmtla_control.tools.score import score_bag

    install, env = ws
    prefixes = [Path(p) for p in env["AMENT_PREFIX_PATH"].split(os.pathsep) if p]
    out = tmp_path / "exp"
    run_env = {**env, **{k: v for k, v in ros_env(88).items() if k.startswith("ROS_")}}
    proc = subprocess.run(
        [str(find_executable("mmtla_control", "mmtla-experiment", prefixes)), "--plant", "trms",
         "--scenario", "trms_step", "--scheme", "mmtla", "--out", str(out),
         "--horizon", str(HORIZON), "--no-progress"],
        env=run_env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    started = {"plant": ("trms_sim", "trms-plant"), "ekf": ("mmtla_control", "mmtla-ekf"),
               "estimator_bank": ("mmtla_control", "mmtla-bank"),
               "second_level_weights": ("mmtla_control", "mmtla-weights"),
               "controller": ("mmtla_control", "mmtla-controller")}
    for node, (pkg, exe) in started.items():
        first = (out / "mmtla" / f"{node}.log").read_text().splitlines()[0]
        assert first.startswith(f"# started: {install / pkg / 'lib' / pkg / exe} "), first
    ours, ref = score_bag(out / "mmtla" / "bag"), _in_process_metrics("mmtla")
    for o in ("pitch", "yaw"):
        for k in ("rmse", "ise", "iae"):
            assert ours[o][k] == pytest.approx(ref[o][k], rel=1e-9, abs=1e-12), (o, k)
