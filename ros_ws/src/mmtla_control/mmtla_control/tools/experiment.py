"""``mmtla-experiment``: run a MIMO scenario over ROS 2 nodes, record a bag, score it.

Example::

    mmtla-experiment --plant trms --scenario trms_step --scheme compare --out out/exp

For each scheme it writes a params file per node, starts the plant, EKF,
estimator-bank, weights and controller nodes as separate processes (in real time the
plant, the EKF and the controller as three nodes of one, ``--compose rig``; ``--compose``
the EKF and the controller alone) under the namespace
``/<plant>_<scheme>``, waits for the graph (every link matched, the
``start`` service up: no fixed sleep), starts the lockstep run, records every
topic into ``DIR/<scheme>/bag`` (MCAP; ``--storage sqlite3``), stops the nodes
with SIGINT and checks their exit codes, then scores from the bag:
``metrics.json`` (the ``mmtla-sim`` row format), ``report.md`` and PNG plots.
A node that dies is named; the others are stopped, the bag is closed, and the
exit code is non-zero. DDS stays on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE
=LOCALHOST``) unless the caller set it otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ..core.metrics import METRIC_KEYS
from . import param_queries
from .interrupts import STOP

__all__ = ["COMPOSED", "COMPOSITIONS", "RIG", "LiveChange", "add_compose_options",
           "composition", "live_changes_section", "main", "parse_live_change",
           "run_experiment"]

EXECUTABLES = {"trms": "trms-plant", "heli": "heli-plant"}
NODES = (("ekf", "mmtla-ekf"), ("estimator_bank", "mmtla-bank"),
         ("second_level_weights", "mmtla-weights"), ("controller", "mmtla-controller"))
#: ``--compose path``: the process that runs the EKF and the controller as two nodes of
#: one executor (:mod:`..nodes.ekf_controller`), its executable, and the nodes it holds.
COMPOSED = ("ekf_controller", "mmtla-ekf-controller", ("ekf", "controller"))
#: ``--compose rig``: the process that runs the plant, the EKF and the controller as
#: three nodes of one executor (:mod:`..nodes.plant_loop`), by plant.
RIG = {plant: ("plant_loop", f"{exe}-loop", ("plant", "ekf", "controller"))
       for plant, exe in EXECUTABLES.items()}
#: The arrangements of a run's nodes in processes (``--compose``): five processes, the
#: EKF and the controller in one (``path``), the plant with them (``rig``).
COMPOSITIONS = ("none", "path", "rig")


def composition(mode: str, compose: bool | str | None = None) -> str:
    """The arrangement of :data:`COMPOSITIONS` a run of ``mode`` uses: ``compose`` as
    given (True: ``path``, False: ``none``), or when not told (None) ``rig`` in real time,
    where sample and command are handed on by calls (no delivery between a sample and its
    command, docs/realtime.md), and five processes in lockstep (the same bag either way)."""
    if compose is None:
        return "rig" if mode == "realtime" else "none"
    if isinstance(compose, bool):
        return "path" if compose else "none"
    if compose not in COMPOSITIONS:
        raise ValueError(f"compose: expected one of {', '.join(COMPOSITIONS)}, got "
                         f"{compose!r}")
    return compose


def add_compose_options(ap: argparse.ArgumentParser) -> None:
    """``--compose [path|rig]`` and ``--no-compose`` (:data:`COMPOSITIONS`, resolved by
    :func:`composition`), for ``mmtla-experiment`` and ``scripts/bench_realtime.py``."""
    ap.add_argument("--compose", nargs="?", const="path", choices=COMPOSITIONS[1:],
                    default=None,
                    help="several nodes in one process: 'path' (the value when none is "
                         "given) the EKF and the controller (ekf_controller), one process "
                         "wake-up fewer between a sample and its command; 'rig' the plant "
                         "with them (plant_loop, as ros2_control runs the hardware and its "
                         "controllers): no delivery between a sample and its command. "
                         "Lockstep records the same bag either way; a kill of such a "
                         "process stops all it holds. Default: rig with --mode "
                         "realtime, five processes in lockstep")
    ap.add_argument("--no-compose", dest="compose", action="store_const", const="none",
                    help="five processes, also in real time")


def processes(plant: str, compose: bool | str = False) -> list[tuple[str, str, tuple[str, ...]]]:
    """The node processes of one run, in start order: ``(process name, executable,
    the nodes it holds)``; ``compose`` as for :func:`composition` (``path``: the EKF and
    the controller share one, ``rig``: the plant, the EKF and the controller)."""
    how = composition("lockstep", compose)
    together = {"none": None, "path": COMPOSED, "rig": RIG[plant]}[how]
    out = []
    for node, exe in (("plant", EXECUTABLES[plant]), *NODES):
        if together is not None and node in together[2]:
            if node == together[2][0]:
                out.append(together)
            continue
        out.append((node, exe, (node,)))
    return out


class SpaceError(RuntimeError):
    """The output's file system cannot hold the run's bag (refused before starting)."""


class ExperimentError(RuntimeError):
    """A run that failed (a node died, the graph never became ready, a timeout)."""


class ParamsError(ExperimentError):
    """Node parameters a node refused at start-up or does not have (exit code 2)."""


#: Parameters the orchestrator sets itself (from its own options) in every params file.
_OWN = {"scenario": "--scenario", "scheme": "--scheme", "horizon_steps": "--horizon",
        "mode": "--mode", "fidelity": "--fidelity",
        "use_sim_time": "on for the loop nodes in lockstep, off in real time (--mode)"}


def load_overrides(path: str | Path) -> dict[str, dict[str, Any]]:
    """Node parameters from a YAML file for every scheme's nodes.

    The file maps node names (``plant``, ``ekf``, ``estimator_bank``,
    ``second_level_weights``, ``controller``) to parameters, nested mappings standing
    for dotted names, or ``{ros__parameters: {...}}`` as in a ROS params file (node names
    may be fully qualified, as ``mmtla-tune dump`` writes them)::

        controller:
          gains_yaw: [30.0, 60.0, 30.0]
          reference: {pitch: {value: 0.3}}      # reference.pitch.value
        second_level_weights: {gamma: 500.0}

    Raises ``ValueError`` naming what is wrong; the values themselves are checked by
    the nodes at start-up (a bad one stops the run before it starts, named).
    """
    names = ["plant", *(n for n, _ in NODES)]
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"--params {path}: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"--params {path}: expected a mapping of node names {names}")
    out: dict[str, dict[str, Any]] = {}

    def flat(prefix: str, value: Any, into: dict[str, Any]) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                flat(f"{prefix}.{k}" if prefix else str(k), v, into)
        else:
            into[prefix] = value

    for key, params in data.items():
        node = str(key).rsplit("/", 1)[-1]  # '/trms_mmtla/controller' (a dump) too
        if node not in names:
            raise ValueError(f"--params {path}: unknown node {key!r}; expected one of {names}"
                             " (or fully qualified, /<namespace>/<node>)")
        if node in out:
            raise ValueError(f"--params {path}: node {node!r} given twice")
        if isinstance(params, dict) and set(params) == {"ros__parameters"}:
            params = params["ros__parameters"]
        if not isinstance(params, dict):
            raise ValueError(f"--params {path}: {node}: expected a mapping of parameters")
        out[node] = {}
        flat("", params, out[node])
        for name in out[node]:
            if name in _OWN:
                raise ValueError(f"--params {path}: {node}.{name} is set by the orchestrator"
                                 f" ({_OWN[name]})")
    return out


def _bin(name: str) -> str:
    from .ament import executable

    return executable(name)  # from the colcon install when started from one, else the venv


def _check_declared(rnode: Any, ex: Any, ns: str, overrides: dict[str, dict[str, Any]],
                    timeout: float = 60.0) -> None:
    """Every overridden parameter must be one the node declares (ROS ignores the others:
    a misspelt name would otherwise change nothing, silently)."""
    from rclpy.parameter_client import AsyncParameterClient

    for node, params in overrides.items():
        client = AsyncParameterClient(rnode, f"{ns}/{node}")
        declared = set(_ask(lambda: ex.spin_once(timeout_sec=0.05), client,
                            lambda cl: cl.list_parameters(), f"{ns}/{node}",
                            timeout=timeout).result.names)
        unknown = sorted(set(params) - declared)
        if unknown:
            raise ParamsError(f"{node} has no parameter(s) {unknown}: misspelt, or not of "
                              f"this scenario (mmtla-tune {ns}/{node} --list)")


@dataclass(frozen=True)
class LiveChange:
    """A scripted live change: set ``node``'s ``name`` to ``value`` once the run has
    reached step ``step`` (as ``mmtla-tune set`` would by hand; the node applies it from
    the next step it computes, and the bag records that step)."""

    step: int
    node: str
    name: str
    value: Any


def parse_live_change(step: str, node: str, name: str, value: str) -> LiveChange:
    """``--set STEP NODE NAME VALUE`` (VALUE as YAML); ValueError naming what is wrong."""
    names = ["plant", *(n for n, _ in NODES)]
    try:
        k = int(step)
    except ValueError:
        raise ValueError(f"--set: step {step!r} is not an integer") from None
    if k < 1:
        raise ValueError(f"--set: step must be >= 1 (step 0 is the start: use --params), "
                         f"got {k}")
    if node not in names:
        raise ValueError(f"--set: unknown node {node!r}; expected one of {names}")
    try:
        v = yaml.safe_load(value)
    except yaml.YAMLError as exc:
        raise ValueError(f"--set: value {value!r} of {node}.{name} is not YAML: {exc}") from None
    return LiveChange(k, node, name, v)


def _wait(spin: Any, fut: Any, what: str, timeout: float = 30.0) -> Any:
    """:func:`.param_queries.wait` with the orchestrator's deadline and error."""
    return param_queries.wait(spin, fut, what, timeout, error=ExperimentError)


def _ask(spin: Any, client: Any, call: Any, what: str, timeout: float = 60.0,
         resend: float = 2.0) -> Any:
    """:func:`.param_queries.ask` with the orchestrator's deadline and error."""
    return param_queries.ask(spin, client, call, what, timeout, resend, error=ExperimentError)


class _LiveSetter:
    """Sends the scripted live changes, each once the run has reached its step, and
    checks that each node accepted its change (a refused one fails the run, named)."""

    def __init__(self, node: Any, ns: str, live: list[LiveChange]) -> None:
        from rclpy.parameter_client import AsyncParameterClient

        self.ns, self.todo = ns, list(live)
        self.sent: list[tuple[LiveChange, Any]] = []
        self.clients = {c.node: AsyncParameterClient(node, f"{ns}/{c.node}") for c in live}

    def prepare(self, spin: Any) -> None:
        """Before the start: each change's parameter described (which also proves its node's
        parameter services answer, so the change can be sent when its step comes), and an
        integer given for a floating-point parameter made a float (as ``mmtla-tune set``
        sends it)."""
        from rcl_interfaces.msg import ParameterType

        for i, c in enumerate(self.todo):
            d = _ask(spin, self.clients[c.node],
                     lambda cl, c=c: cl.describe_parameters([c.name]),
                     f"{self.ns}/{c.node}").descriptors[0]
            if (isinstance(c.value, int) and not isinstance(c.value, bool)
                    and d.type == ParameterType.PARAMETER_DOUBLE):
                self.todo[i] = LiveChange(c.step, c.node, c.name, float(c.value))

    def poll(self, step: int) -> None:
        from .tune import parameter_of

        while self.todo and step >= self.todo[0].step:
            c = self.todo.pop(0)
            self.sent.append((c, self.clients[c.node].set_parameters(
                [parameter_of(c.name, c.value)])))
        for c, fut in self.sent:
            if fut.done():
                r = fut.result().results[0]
                if not r.successful:
                    raise ParamsError(f"{self.ns}/{c.node} refused the live change "
                                      f"{c.name} = {c.value!r}: {r.reason}")

    def finish(self, spin: Any) -> None:
        if self.todo:
            raise ExperimentError(f"the run ended before the live change(s) at steps "
                                  f"{[c.step for c in self.todo]}")
        for c, fut in self.sent:
            _wait(spin, fut, f"live change {c.node}.{c.name}")
        self.poll(0)


def _dump_tunables(node: Any, spin: Any, ns: str) -> str:
    """The loop nodes' tunable parameters now, as ``mmtla-tune dump`` writes them."""
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    from .tune import NOT_DUMPED, dump_document

    values: dict[str, dict[str, Any]] = {}
    for name in ("plant", *(n for n, _ in NODES)):
        target = f"{ns}/{name}"
        client = AsyncParameterClient(node, target)
        names = [n for n in _ask(spin, client, lambda cl: cl.list_parameters(),
                                 target).result.names if n not in NOT_DUMPED]
        desc = _ask(spin, client, lambda cl: cl.describe_parameters(names),
                    target).descriptors
        names = [d.name for d in desc if not d.read_only]
        got = (_ask(spin, client, lambda cl: cl.get_parameters(names), target).values
               if names else [])
        values[target] = {n: parameter_value_to_python(v) for n, v in zip(names, got)}
    return dump_document(values)


def _last_line(log: Path) -> str:
    """The last non-empty line of a node's log (why it did not start)."""
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines()
                 if ln.strip() and not ln.startswith("# started: ")]
    except OSError:
        return "(no log)"
    return lines[-1].strip() if lines else "(empty log)"


def run_experiment(scenario: str, scheme: str, out: Path, fidelity: str = "thesis",
                   horizon: float | None = None, storage: str = "mcap",
                   progress: bool = True, timeout: float = 600.0,
                   overrides: dict[str, dict[str, Any]] | None = None,
                   live: list[LiveChange] | None = None,
                   mode: str = "lockstep",
                   compose: bool | str | None = None) -> dict[str, Any]:
    """One scheme over ROS nodes; returns ``{"rows", "bag", "codes"}``.

    ``mode="realtime"``: the plant on the wall clock (its ``mode: realtime``) and the loop
    nodes in real-time mode (the newest sample wins), on the wall clock rather than the
    plant's ``/clock``. The run then depends on timing: a missed period holds the last
    command, and the score is of the voltages the plant applied (``debug/applied``).
    The rows' ``extra.realtime`` holds the plant's latency figures and the accounting
    of every missed period by cause (:mod:`.experiment_realtime`), and the result's
    ``"realtime"`` the same with the nodes' skip counters.

    ``compose`` (:func:`composition`): ``"path"`` (or True): the EKF and the controller
    run as two nodes of one process (:data:`COMPOSED`; its log ``ekf_controller.log``),
    the rest as before: in lockstep the same bag as with separate processes, in real
    time one process wake-up fewer between a sample and its command, the EKF handing
    each estimate to the controller by a call (lower latency and fewer missed periods,
    docs/realtime.md). ``"rig"``: the plant joins them (:data:`RIG`, ``plant_loop.log``),
    sample and command handed on by calls as well. ``"none"`` (or False): five
    processes. None (the default): ``rig`` in real time, five processes in lockstep.
    The rows' ``extra.processes`` lists the processes and the nodes each held when
    composed.

    ``overrides`` (:func:`load_overrides`) go into the nodes' params files; ``live``
    changes are set while the run goes on, each once the run has reached its step. With
    either, or with a ``horizon`` other than the scenario's, the rows carry no thesis
    figures (the settings are no longer the thesis's). The rows list every live change
    the bag recorded (``extra.live_changes``), and the nodes' tunable parameters at the
    end of the run are written to ``DIR/<scheme>/params/tuned.yaml`` (a params file for
    ``--params``).
    """
    import rclpy
    from rclpy.context import Context
    from std_srvs.srv import Trigger

    from ..nodes.executors import make_executor
    from ..nodes.matching import loop_watch
    from ..nodes.start_service import call_start
    from ..nodes.topics import LOOP_SUBSCRIBERS
    from ..scenario import load_scenario, resolve_scenario
    from .recorder import Recorder
    from .score import bag_recovery, live_changes, read_bag, score_bag

    path = resolve_scenario(scenario)
    scn = load_scenario(path)
    if scheme not in {s.name for s in scn.schemes}:
        raise ExperimentError(f"scheme {scheme!r} is not in {scenario}")
    if mode not in ("lockstep", "realtime"):
        raise ValueError(f"mode: expected 'lockstep' or 'realtime', got {mode!r}")
    realtime = mode == "realtime"
    compose = composition(mode, compose)
    dt = scn.control_period
    K = int(round((horizon or scn.horizon) / dt))
    ns = f"/{scn.plant}_{scheme}"
    run_dir = out / scheme
    if run_dir.exists() and any(run_dir.iterdir()):
        raise ExperimentError(f"{run_dir} exists and is not empty: choose another --out")
    _check_space(out, scn, scheme, K)
    (run_dir / "params").mkdir(parents=True, exist_ok=True)
    # in lockstep the loop nodes run on sim time: the plant's /clock (the plant is the
    # clock); in real time on the wall clock, as the plant's timer
    common = {"scenario": str(path), "scheme": scheme, "use_sim_time": not realtime,
              **({"mode": "realtime"} if realtime else {})}
    files = {}
    plant_extra = {"fidelity": fidelity, "horizon_steps": K,
                   **({"mode": "realtime"} if realtime else {})}
    for node, extra in (("plant", plant_extra),
                        *((n, {"horizon_steps": K} if n == "estimator_bank" else {})
                          for n, _ in NODES)):
        params = {**common, **extra} if node != "plant" else {"scenario": str(path), **extra}
        params.update((overrides or {}).get(node, {}))
        f = run_dir / "params" / f"{node}.yaml"
        f.write_text(yaml.safe_dump({f"{ns}/{node}": {"ros__parameters": params}}))
        files[node] = f
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(40 + os.getpid() % 50))
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs = {}
    codes: dict[str, int] = {}
    failure = None
    ctx = Context()
    rnode = rec = None
    bag = run_dir / "bag"
    started = processes(scn.plant, compose)
    held = {name: list(members) for name, _, members in started}  # for the rows too
    try:  # from the first process on: whatever happens, the clean-up below stops them
        for name, exe, members in started:
            logs[name] = open(run_dir / f"{name}.log", "wb")
            cmd = [_bin(exe), "--ros-args", "-r", f"__ns:={ns}", "-r", f"/clock:={ns}/clock"]
            for node in members:  # each entry names its node: both apply in a composed one
                cmd += ["--params-file", str(files[node])]
            logs[name].write(f"# started: {' '.join(cmd)}\n".encode())
            logs[name].flush()
            # whole, then registered: a stop inside Popen (after its fork) would leave
            # the child running unknown to the clean-up (seen in the start-up test)
            with STOP.holding():
                procs[name] = subprocess.Popen(cmd, env=env, stdout=logs[name],
                                               stderr=subprocess.STDOUT)
        rclpy.init(context=ctx)
        rnode = rclpy.create_node("mmtla_recorder", namespace=ns, context=ctx)
        ex = make_executor(context=ctx)
        ex.add_node(rnode)
        rec = Recorder(rnode, ns, bag, dt, storage)

        def dead() -> list[str]:
            return [n for n, p in procs.items() if p.poll() is not None]

        client = rnode.create_client(Trigger, "start")
        # ready: the graph shows the loop's subscriptions (and the recorder's own), and
        # every node's publishers and subscriptions have matched all of them in DDS
        watch = loop_watch(rnode, ns, {t: 1 for t in LOOP_SUBSCRIBERS})
        deadline = time.monotonic() + 60.0
        while True:
            if dead():
                # the others may be refusing theirs too: wait until each has exited or is
                # up (its first /diagnostics: past its parameter checks), at most 60 s
                settle = time.monotonic() + 60.0

                def undecided() -> list[str]:
                    return [n for n, p in procs.items() if p.poll() is None and any(
                        f"{ns}/{m}" not in watch.status for m in held[n])]

                while time.monotonic() < settle and undecided():
                    ex.spin_once(timeout_sec=0.05)
                for f in logs.values():
                    f.flush()
                why = "; ".join(f"{n}: {_last_line(run_dir / f'{n}.log')}" for n in dead())
                refused = all(procs[n].returncode == 2 for n in dead())  # parameters
                raise (ParamsError if refused else ExperimentError)(
                    f"node(s) {dead()} exited during start-up: {why} (logs in {run_dir})")
            ex.spin_once(timeout_sec=0.05)
            STOP.check()  # a stop whose KeyboardInterrupt Python swallowed (interrupts.py)
            if client.service_is_ready() and not watch.missing():
                break
            if time.monotonic() > deadline:
                raise ExperimentError("the node graph did not become ready within 60 s: "
                                      + ("; ".join(watch.missing())
                                         or "the plant's start service not seen"))
        live = sorted(live or [], key=lambda c: c.step)
        scripted: dict[str, dict[str, Any]] = {}
        for c in live:
            scripted.setdefault(c.node, {})[c.name] = c.value
        _check_declared(rnode, ex, ns, overrides or {})
        _check_declared(rnode, ex, ns, scripted)
        setter = _LiveSetter(rnode, ns, live)
        setter.prepare(lambda: ex.spin_once(timeout_sec=0.05))
        try:
            call_start(client, lambda: ex.spin_once(timeout_sec=0.05),
                       lambda: rec.counts["encoders"] > 0)
        except (TimeoutError, RuntimeError) as exc:
            raise ExperimentError(str(exc)) from None
        print(f"[mmtla-experiment] {scn.name}/{scheme}: running {K} steps under {ns}"
              + (f" in real time ({1.0 / dt:g} Hz)" if realtime else ""), flush=True)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=K, desc=f"{scn.name}/{scheme}", unit="step", leave=False,
                       mininterval=0.5, disable=not sys.stderr.isatty())
        deadline = time.monotonic() + timeout

        def done() -> int:
            # lockstep: the commands recorded; real time: the periods the plant applied
            # (a skipped step has no command, but every period has its applied voltage)
            return (rec.steps.get("debug/applied", -1) + 1 if realtime
                    else rec.counts["cmd"])

        last = 0
        while done() < K:
            ex.spin_once(timeout_sec=0.05)
            STOP.check()
            setter.poll(done())
            if bar is not None and done() > last:
                bar.update(done() - last)
                last = done()
            if rec.error is not None:
                raise ExperimentError(
                    f"recording stopped at step {done()} of {K}: "
                    f"{rec.error.strerror or rec.error}; the bag in {run_dir / 'bag'} holds "
                    "the steps before that only")
            if dead():
                raise ExperimentError(f"node(s) {dead()} died at step {done()}")
            if time.monotonic() > deadline:
                raise ExperimentError(f"timed out at step {done()} of {K}")
        if bar is not None:
            bar.close()
        # the last step's other messages (reference, ...) may still be in flight; in
        # real time only the plant's samples and applied voltages have one every step (a
        # late tick sends the samples it owes without their debug/true_state)
        complete = (("encoders", "debug/applied") if realtime
                    else tuple(rec.counts))
        tail = time.monotonic() + 5.0
        while min(rec.counts[t] for t in complete) < K and time.monotonic() < tail:
            ex.spin_once(timeout_sec=0.05)
        short = {t: rec.counts[t] for t in complete if rec.counts[t] < K}
        if short:
            raise ExperimentError(f"messages missing from the recording: {short} of {K}")
        if realtime:
            nodes_status = _final_status(watch, ex, ns)
        setter.finish(lambda: ex.spin_once(timeout_sec=0.05))
        (run_dir / "params" / "tuned.yaml").write_text(
            _dump_tunables(rnode, lambda: ex.spin_once(timeout_sec=0.05), ns))
    except (ExperimentError, KeyboardInterrupt) as exc:
        failure = exc
    finally:
        # the clean-up runs whole: a stop signal meanwhile (a second Ctrl-C) ends the run
        # after it, so no node is left running and the bag is closed (interrupts.py)
        STOP.hold()
        signals = len(STOP.received)
        try:
            try:
                if rec is not None:
                    rec.close()  # the bag is closed and readable whatever happened
            except OSError as exc:  # the index or metadata did not fit either
                if failure is None:
                    failure = ExperimentError(f"closing the bag failed: {exc.strerror or exc}; "
                                              f"{run_dir / 'bag'} is incomplete")
            if rnode is not None:
                rnode.destroy_node()
            rclpy.try_shutdown(context=ctx)
            for p in procs.values():
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            for n, p in procs.items():
                try:
                    codes[n] = p.wait(10.0)
                except subprocess.TimeoutExpired:
                    p.kill()
                    codes[n] = -9
            for f in logs.values():
                f.close()
        finally:
            STOP.release(raise_pending=False)
        if len(STOP.received) > signals and failure is None:
            failure = KeyboardInterrupt()
    if failure is not None:
        raise failure
    bad = {n: c for n, c in codes.items() if c != 0}
    if bad:
        raise ExperimentError(f"node(s) exited with non-zero codes {bad} (see {run_dir}/*.log)")
    rt: dict[str, Any] = {}
    if realtime:
        from .experiment_realtime import accounting, parse_summary

        plant_log = run_dir / f"{next(n for n, m in held.items() if 'plant' in m)}.log"
        summary = parse_summary(plant_log.read_text(errors="replace"))
        if summary is None:
            raise ExperimentError(f"no real-time summary in {plant_log}")
        rt = {"summary": summary, "nodes": nodes_status,
              "accounting": accounting(summary, nodes_status),
              "processes": held}
    metrics = score_bag(bag, band=scn.band, outputs=scn.outputs)
    _, changes = live_changes(read_bag(bag), dt)
    # jump-aware rows: the second level's counters, as in process (extra.counters)
    spec = next(s for s in scn.schemes if s.name == scheme)
    jump = ({} if spec.jump_aware is None else
            {"counters": jump_counters(bag, f"{ns}/second_level_weights")})
    rows = []
    for o in scn.outputs:
        # the thesis's figures only for the thesis's settings: fidelity, node parameters
        # and horizon (its ISE and IAE are sums over its whole run)
        th = ((scn.thesis.get(scheme) or {}).get(o)
              if fidelity == "thesis" and not overrides and not changes and not realtime
              and K == round(scn.horizon / dt) else None)
        rows.append({"table": scn.table, "case": scn.case, "scenario": scn.name,
                     "scheme": scheme, "label": next(s.label for s in scn.schemes
                                                     if s.name == scheme),
                     "output": o, "fidelity": fidelity,
                     "metrics": {k: metrics[o][k] for k in METRIC_KEYS}, "thesis": th,
                     "extra": {"bag": str(bag), "steps": K, "counts": dict(rec.counts),
                               "live_changes": changes, **bag_recovery(bag, scn, o),
                               **({"processes": held} if compose != "none" else {}),
                               **jump,
                               **({"mode": "realtime", "realtime": {
                                   "summary": rt["summary"], "accounting": rt["accounting"]}}
                                  if realtime else {})}})
    (run_dir / "metrics.json").write_text(json.dumps(rows, indent=1))
    return {"rows": rows, "bag": bag, "codes": codes, **({"realtime": rt} if realtime else {})}


def _final_status(watch: Any, ex: Any, ns: str, timeout: float = 5.0) -> dict[str, dict[str, str]]:
    """Real time: every loop node's ``/diagnostics`` values once the run is over (each
    node's first status after the plant's last period; at most ``timeout`` s), by node
    name: the skip counters of the whole run."""
    from ..nodes.topics import LOOP_NODES

    names = [f"{ns}/{n}" for n in LOOP_NODES]
    before = {n: watch.status.get(n) for n in names}
    deadline = time.monotonic() + timeout
    while (time.monotonic() < deadline
           and any(watch.status.get(n) is before[n] for n in names)):
        ex.spin_once(timeout_sec=0.05)
    return {n.rsplit("/", 1)[-1]: dict(watch.status.get(n) or {}) for n in names}


#: The jump-aware counters of the second level's ``/diagnostics`` (``weights_node``).
JUMP_COUNTERS = ("detections", "reseedings", "pruned", "added")


def jump_counters(bag: Path, node: str) -> dict[str, Any]:
    """The jump-aware counters at the end of a run, from the last ``/diagnostics`` of the
    second level (``node``, fully qualified) in the bag: ``detections``, ``reseedings``,
    ``pruned``, ``added`` and ``detection_times`` (s). The node publishes its report
    whenever they change, so the last one recorded holds the run's final counts; the
    counters only grow, so the largest report is the last one."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    best: dict[str, Any] = {**dict.fromkeys(JUMP_COUNTERS, 0), "detection_times": []}
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as rd:
        for conn, _, raw in rd.messages([c for c in rd.connections
                                         if c.topic == "/diagnostics"]):
            for st in rd.deserialize(raw, conn.msgtype).status:
                kv = {v.key: v.value for v in st.values}
                if st.name != node or "detections" not in kv:
                    continue
                got = {k: int(kv[k]) for k in JUMP_COUNTERS}
                got["detection_times"] = json.loads(kv["detection_times"])
                if sum(got[k] for k in JUMP_COUNTERS) >= sum(best[k] for k in JUMP_COUNTERS):
                    best = got
    return best


def live_changes_section(rows: list[dict[str, Any]]) -> list[str]:
    """The report's lines on the live changes of each scheme's run (from its bag), with
    the command that scores the run segment by segment."""
    lines: list[str] = []
    seen = set()
    for r in rows:
        changes = (r.get("extra") or {}).get("live_changes") or []
        if r["scheme"] in seen or not changes:
            continue
        seen.add(r["scheme"])
        lines += [f"## Live changes, {r['scheme']}", "",
                  "| step | t [s] | node | parameter | old | new |", "|---|---|---|---|---|---|"]
        lines += [f"| {c['step']} | {c['t']:g} | {c['node']} | {c['parameter']} | "
                  f"{c['old']!r} | {c['new']!r} |" for c in changes]
        lines += ["", f"Segment by segment: `mmtla-score {r['extra']['bag']} --segments`; "
                  f"the settings at the end: `{Path(r['extra']['bag']).parent}/params/"
                  "tuned.yaml` (for `--params`).", ""]
    return lines


def _plot(bag: Path, out: Path, outputs: tuple[str, ...]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .score import read_bag

    b = read_bag(bag)
    fig, ax = plt.subplots(len(outputs) + 1, 1, figsize=(9, 7), sharex=True)
    m = len(outputs)
    yd = b["reference"]["data"][:, 1:].reshape(len(b["reference"]["t"]), m, -1)
    for i, o in enumerate(outputs):
        ax[i].plot(b["reference"]["t"], yd[:, i, 0], "k--", label="reference")
        ax[i].plot(b["encoders"]["t"], b["encoders"]["data"][:, i], label=o)
        ax[i].legend(fontsize=8)
    ax[-1].plot(b["cmd"]["t"], b["cmd"]["data"][:, 1:1 + m])
    ax[-1].set_ylabel("commands [V]")
    ax[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _check_space(out: Path, scn: Any, scheme: str, K: int) -> None:
    """Refuse to start a run whose bag would not fit on the output's file system."""
    import shutil

    from ..runner import build_parts
    from .recorder import bag_bytes_estimate

    spec = next(s for s in scn.schemes if s.name == scheme)
    parts = build_parts(scn, spec)
    bank, m = parts.scheme.bank, len(scn.outputs)
    n, p, N = bank.n, bank.p, bank.N
    floats = (2 * m + (1 + n + p) + (1 + n) + (1 + N * p) + (1 + N * n) + (1 + p + N)
              + (2 + m) + (1 + m * (parts.order + 1)) + (2 + m))
    need = bag_bytes_estimate(K, floats)
    free = shutil.disk_usage(out).free
    if free < need:
        raise SpaceError(
            f"not enough space for the bag of {scheme}: about {need / 1e6:.1f} MB needed "
            f"for {K} steps, {free / 1e6:.1f} MB free on {out}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="mmtla-experiment", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plant", choices=sorted(EXECUTABLES), required=True)
    ap.add_argument("--scenario", required=True, help="MIMO scenario file or shipped name")
    ap.add_argument("--scheme", default="compare", help="mmtla | single | compare")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--fidelity", choices=["thesis", "lab"], default="thesis")
    ap.add_argument("--horizon", type=float, help="override the scenario horizon (s)")
    ap.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep",
                    help="lockstep (default: every step in order, exact and repeatable) or "
                         "realtime: the plant on the wall clock at the control rate and the "
                         "loop nodes in real-time mode (the newest sample wins); the scores "
                         "then depend on timing, and the report prints the missed periods "
                         "by cause (docs/realtime.md)")
    add_compose_options(ap)
    ap.add_argument("--params", metavar="FILE",
                    help="YAML of node parameters for every scheme's nodes, e.g. "
                         "'controller: {reference: {pitch: {value: 0.3}}}' (see "
                         "load_overrides); the table then shows no thesis figures")
    ap.add_argument("--set", nargs=4, action="append", default=[],
                    metavar=("STEP", "NODE", "NAME", "VALUE"),
                    help="a scripted live change: set NODE's parameter NAME to VALUE (YAML) "
                         "once the run has reached STEP, as mmtla-tune set would by hand "
                         "(repeatable; e.g. --set 5000 controller gains_yaw '[30, 60, 30]')")
    args = ap.parse_args(argv)
    # SIGTERM stops the run as cleanly as SIGINT, and SIGINT stops it even when this
    # process was started with SIGINT ignored (as a shell does for a command started with
    # & without job control, and so Python); neither lands inside a bag write
    STOP.install()
    from ..scenario import ScenarioError, load_scenario, resolve_scenario
    from .sim_cli import format_table

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        print(f"mmtla-experiment: cannot write to {out}: {exc.strerror}", file=sys.stderr)
        return 2
    try:
        scn = load_scenario(resolve_scenario(args.scenario))
        if scn.plant != args.plant:
            raise ScenarioError(f"{args.scenario} is a {scn.plant} scenario, not {args.plant}")
        schemes = [s.name for s in scn.schemes] if args.scheme == "compare" else [args.scheme]
        try:
            overrides = load_overrides(args.params) if args.params else {}
            live = [parse_live_change(*a) for a in args.set]
        except ValueError as exc:
            raise ParamsError(str(exc)) from None
        rows: list[dict[str, Any]] = []
        realtime: dict[str, dict[str, Any]] = {}
        for sch in schemes:
            res = run_experiment(args.scenario, sch, out, args.fidelity, args.horizon,
                                 args.storage, not args.no_progress, overrides=overrides,
                                 live=live, mode=args.mode, compose=args.compose)
            rows.extend(res["rows"])
            if "realtime" in res:
                realtime[sch] = res["realtime"]
            _plot(res["bag"], out / sch / "tracking.png", scn.outputs)
    except (ScenarioError, SpaceError, ParamsError) as exc:  # bad input: nothing ran
        what = {ScenarioError: "scenario error: ", ParamsError: "parameters refused: "}
        print(f"mmtla-experiment: {what.get(type(exc), '')}{exc}", file=sys.stderr)
        return 2
    except ExperimentError as exc:
        print(f"mmtla-experiment: failed: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("mmtla-experiment: interrupted; nodes stopped, bag closed", file=sys.stderr)
        return 143 if STOP.terminated else 130
    (out / "metrics.json").write_text(json.dumps(rows, indent=1))
    lines = [f"# {scn.title}", "", f"Fidelity `{args.fidelity}`; bags under `{out}/<scheme>/bag`.",
             ""]
    if overrides:
        lines += [f"Node parameters from `{args.params}` (so no thesis figures): "
                  + ", ".join(f"{n}.{k} = {v!r}" for n, kv in overrides.items()
                              for k, v in kv.items()), ""]
    for o in scn.outputs:
        text = format_table([r for r in rows if r["output"] == o], f"{scn.name}: {o}")
        print(text)
        print()
        lines += ["```", text, "```", ""]
    lines += live_changes_section(rows)
    if realtime:
        from .experiment_realtime import accounting_lines

        lines += ["## Real time", "",
                  "The loop ran in real time (`--mode realtime`): the plant on the wall clock, "
                  "the nodes taking the newest sample, so these scores depend on the timing of "
                  "the run (a missed period holds the last command) and differ from run to "
                  "run; they are scored with the voltages the plant applied. No thesis "
                  "figures are shown.", ""]
        for sch, rt in realtime.items():
            sm = rt["summary"]
            text = [f"{sch}: latency sample -> command p50 {sm.get('latency_p50_ms')} ms, "
                    f"p99 {sm.get('latency_p99_ms')} ms, max {sm.get('latency_max_ms')} ms; "
                    f"largest command applied {sm.get('u_max_abs')} V",
                    "processes: " + ", ".join(
                        n + (f" ({' + '.join(m)})" if m != [n] else "")
                        for n, m in rt["processes"].items()),
                    *accounting_lines(rt["accounting"], rt["nodes"])]
            print("\n".join(text))
            print()
            lines += ["```", *text, "```", ""]
    (out / "report.md").write_text("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
