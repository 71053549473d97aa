"""Shared node plumbing: the ``main()`` skeleton, QoS, declared parameters, graph waits."""

from __future__ import annotations

import argparse
import faulthandler
import gc
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from . import trace

__all__ = ["TOPICS", "MatchingWatch", "Param", "WithoutEventHandlers", "declare",
           "lockstep_qos", "run"]

#: Relative topic names (under the plant's namespace) of the lockstep loop.
TOPICS = {
    "encoders": "encoders",
    "true_state": "debug/true_state",
    "state_estimate": "state_estimate",
    "bank_models": "bank/models",
    "theta_s": "theta_s",
    "cmd": "cmd",
    "reference": "reference",
}

#: The loop's own subscriptions of each loop topic (the graph shows at least these
#: before a run starts; recorders and observers come on top).
LOOP_SUBSCRIBERS = {"encoders": 1, "state_estimate": 2, "bank/models": 1, "theta_s": 1,
                    "cmd": 3}

#: The loop's node names (under the plant's namespace).
LOOP_NODES = ("plant", "ekf", "estimator_bank", "second_level_weights", "controller")


def lockstep_qos() -> Any:
    """Reliable, keep-last 1000, transient-local: a lockstep message is never dropped,
    and a subscriber that matches late (a recorder, a test) still gets the first ones."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


@dataclass(frozen=True)
class Param:
    """One row of a node's parameter table."""

    name: str
    default: Any
    description: str
    read_only: bool = False
    low: float | None = None
    high: float | None = None


def declare(node: Any, table: Sequence[Param]) -> dict[str, Any]:
    """Declare a parameter table with descriptors; return the current values."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    values = {}
    for p in table:
        d = ParameterDescriptor(description=p.description, read_only=p.read_only)
        if p.low is not None and isinstance(p.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=p.low, to_value=p.high,
                                                         step=0.0)]
        elif p.low is not None and isinstance(p.default, int) and not isinstance(p.default, bool):
            d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=1)]
        node.declare_parameter(p.name, p.default, d)
        values[p.name] = node.get_parameter(p.name).value
    return values


#: The executor the nodes spin in unless ``MMTLA_EXECUTOR`` says otherwise: rclpy's
#: EventsExecutor measured faster than the SingleThreadedExecutor on the lockstep loop
#: (``scripts/bench_nodes.py --executor single|events``, README "Benchmarks").
DEFAULT_EXECUTOR = "events"
EXECUTORS = ("single", "events")


def make_executor(kind: str | None = None, context: Any = None) -> Any:
    """An rclpy executor by name (``MMTLA_EXECUTOR``: ``single`` or ``events``)."""
    kind = kind or os.environ.get("MMTLA_EXECUTOR", "") or DEFAULT_EXECUTOR
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    raise SystemExit(f"MMTLA_EXECUTOR must be one of {EXECUTORS}, got {kind!r}")


def checked(name: str, fn: Callable[[], Any]) -> Any:
    """Run a start-up validation of parameter ``name``; a ValueError names the parameter."""
    try:
        return fn()
    except ValueError as exc:
        raise ValueError(f"parameter {name}: {exc}") from None


def require_structure(vals: dict[str, Any], **actual: int) -> None:
    """Structural read-only parameters (N, p) must agree with the scenario's models."""
    for name, want in actual.items():
        if int(vals[name]) != int(want):
            raise ValueError(f"parameter {name} = {vals[name]} disagrees with the scenario, "
                             f"whose model list gives {name} = {want}")


#: Seconds a node may take to stop after SIGINT / SIGTERM before it exits regardless.
SHUTDOWN_GRACE = 5.0
#: Seconds the spin loop may go without coming back before the node is ended as hung
#: (``MMTLA_LIVENESS`` overrides it).
LIVENESS = 30.0


def _bounded_shutdown(prog: str, grace: float = SHUTDOWN_GRACE) -> None:
    """From now on, end the process after ``grace`` seconds whatever rclpy is doing.

    Called when the node stops (signal, shutdown, error): if tearing down the node and
    the rclpy context has not finished ``grace`` seconds later, a watcher thread says
    so and exits (code 0: the stop was asked for). Guards against a rare hang of the
    experimental EventsExecutor's teardown seen under heavy load.
    """
    import threading

    def watch() -> None:
        time.sleep(grace)
        # os.write, not print: no lock of sys.stderr that a stuck main thread may hold
        os.write(2, f"{prog}: did not shut down within {grace:g} s; exiting\n".encode())
        os._exit(0)

    threading.Thread(target=watch, name="shutdown-guard", daemon=True).start()


def _env_int(name: str, low: int, high: int) -> int | None:
    """An integer setting from the environment (unset or empty: None); else exit, saying why."""
    raw = os.environ.get(name, "")
    if not raw:
        return None
    try:
        value = int(raw)
        if not low <= value <= high:
            raise ValueError
    except ValueError:
        raise SystemExit(f"{name} must be an integer {low}-{high}, got {raw!r}") from None
    return value


def set_rt_priority() -> None:
    """``MMTLA_RT_PRIORITY=N`` (1-99): run this process under SCHED_FIFO at priority N.

    For the real-time mode on a lab machine (needs root or CAP_SYS_NICE); without the
    permission the node says so on stderr and runs at normal priority.
    """
    prio = _env_int("MMTLA_RT_PRIORITY", 1, 99)
    if prio is None:
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except (PermissionError, OSError) as exc:
        print(f"MMTLA_RT_PRIORITY={prio}: not permitted ({exc}); normal priority",
              file=sys.stderr, flush=True)


def _every_thread(apply: Callable[[int], None]) -> None:
    """``apply(tid)`` to every thread of this process now (one that ended meanwhile, or
    refuses, is left)."""
    for tid in os.listdir("/proc/self/task"):
        try:
            apply(int(tid))
        except (ProcessLookupError, PermissionError):
            pass


def set_nice() -> None:
    """``MMTLA_NICE=N`` (1-19): lower this process's CPU priority by N (no privilege).

    For the nodes off the sample-to-command path in real time (the bank and the second
    level prepare the *next* step): at normal priority they then yield the two cores to
    the plant, the EKF and the controller whenever those wake (``bench_realtime.py
    --nice-second-level``). Applied before ``rclpy.init`` so that the DDS threads
    inherit it.
    """
    n = _env_int("MMTLA_NICE", 1, 19)
    if n is None:
        return
    target = min(19, os.getpriority(os.PRIO_PROCESS, 0) + n)
    # niceness is per thread on Linux: the threads already there (numpy's BLAS pool)
    # as well; the DDS threads created later inherit it from the main thread
    _every_thread(lambda tid: os.setpriority(os.PRIO_PROCESS, tid, target))


def parse_cpus(raw: str, allowed: set[int] | None = None) -> set[int]:
    """A CPU list in ``taskset -c`` form (``"0"``, ``"0,2"``, ``"1-3"``) as a set.

    ValueError with the reason if it is malformed, empty, or names a CPU this process
    may not run on (``allowed``, default ``os.sched_getaffinity(0)``).
    """
    allowed = set(os.sched_getaffinity(0)) if allowed is None else allowed
    cpus: set[int] = set()
    for part in raw.replace(" ", "").split(","):
        lo, sep, hi = part.partition("-")
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise ValueError(f"expected CPU numbers like 0 or 0,2 or 1-3, got {raw!r}")
        a, b = int(lo), int(hi) if sep else int(lo)
        if b < a:
            raise ValueError(f"range {part!r} runs backwards")
        cpus.update(range(a, b + 1))
    if not cpus <= allowed:
        raise ValueError(f"CPU {sorted(cpus - allowed)} not available (this process may "
                         f"run on {sorted(allowed)})")
    return cpus


def set_cpus() -> None:
    """``MMTLA_CPUS=LIST`` (``taskset -c`` form): run every thread of this node on those CPUs.

    For the real-time mode: the sample-to-command path (plant, EKF, controller) on one
    core and the bank and second level, which prepare the *next* step, on the other
    (``bench_realtime.py --cpus 0:1``). Applied to the threads already there and before
    ``rclpy.init``, so that the DDS threads created later inherit it. A bad list stops
    the node with the reason.
    """
    raw = os.environ.get("MMTLA_CPUS", "")
    if not raw:
        return
    try:
        cpus = parse_cpus(raw)
    except ValueError as exc:
        raise SystemExit(f"MMTLA_CPUS: {exc}") from None
    _every_thread(lambda tid: os.sched_setaffinity(tid, cpus))  # per thread on Linux


#: The PM QoS request of ``MMTLA_CPU_DMA_LATENCY`` (an open file), held until exit.
_CPU_LATENCY_REQUEST: int | None = None


def hold_cpu_latency(path: str = "/dev/cpu_dma_latency") -> None:
    """``MMTLA_CPU_DMA_LATENCY=US`` (0-10000): keep the CPUs out of idle states slower to
    leave than US microseconds while this process runs (Linux PM QoS, as ``cyclictest``
    does).

    For the real-time mode: an idle CPU of a virtual machine halts, and each control
    step then starts on a cold vCPU (measured here: publishing a message after 5 ms idle
    took 54 us, 6 us with the request held; ``bench_realtime.py --cpu-dma-latency 0``).
    The request covers the whole machine, costs the power of CPUs that poll instead of
    sleeping, and ends when the process exits (the kernel drops it with the file). Needs
    root (the file is 0600); without the permission the node says so on stderr and
    runs without it.
    """
    global _CPU_LATENCY_REQUEST
    us = _env_int("MMTLA_CPU_DMA_LATENCY", 0, 10_000)
    if us is None or _CPU_LATENCY_REQUEST is not None:
        return
    import struct

    try:
        fd = os.open(path, os.O_WRONLY)
        os.write(fd, struct.pack("i", us))
    except OSError as exc:
        print(f"MMTLA_CPU_DMA_LATENCY={us}: not available ({exc}); the CPUs may idle "
              "deeply", file=sys.stderr, flush=True)
        return
    _CPU_LATENCY_REQUEST = fd


def run(make_node: Callable[[list[str]], Any], argv: list[str] | None = None) -> int:
    """The rclpy ``main()`` skeleton: init, build, spin, clean shutdown on SIGINT/SIGTERM.

    A node whose parameters (command line or params file) or scenario are invalid is
    not started: one line on stderr names the parameter and the reason, exit code 2.
    Any other exception propagates, so the process exits non-zero and the
    orchestrator sees the failure.
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import Executor, ExternalShutdownException
    from rclpy.task import Future
    from rclpy.utilities import remove_ros_args

    args = sys.argv if argv is None else argv
    set_rt_priority()  # before rclpy.init: the DDS threads inherit the policy
    set_nice()
    set_cpus()
    hold_cpu_latency()
    # SIGINT / SIGTERM are this function's alone (rclpy installs no handler): before the
    # spin loop a KeyboardInterrupt (start-up stops at once); while spinning only a
    # request that the loop sees within its 0.1 s slice, after which the node is torn
    # down and the context shut down in order. Neither a KeyboardInterrupt raised inside
    # a message callback nor rclpy's own handler, which shuts the context down at the
    # signal while the executor may still be running callbacks that publish, can then
    # make the executor log a FATAL callback exception (both seen at a Ctrl-C of a
    # real-time loop). Installed even if this process was started with SIGINT ignored (a
    # shell does that to a command started with & without job control, and Python then
    # keeps it ignored).
    stop = {"spinning": False, "asked": False}

    def on_stop(signum: int, frame: Any) -> None:
        if not stop["spinning"]:
            raise KeyboardInterrupt
        stop["asked"] = True

    from rclpy.signals import SignalHandlerOptions

    signal.signal(signal.SIGINT, on_stop)
    signal.signal(signal.SIGTERM, on_stop)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    prog = os.path.basename(args[0]) if args else "node"
    prof_dir = os.environ.get("MMTLA_PROFILE_DIR")  # developer aid: cProfile per node
    profiler = None
    tracer = trace.tracer_from_env()  # developer aid: MMTLA_TRACE_DIR, per-hop timing
    node = None
    try:
        executor = make_executor()
        try:
            node = make_node(remove_ros_args(args)[1:])
        except (ParameterException, ValueError, OSError) as exc:
            print(f"{prog}: not started: {exc}", file=sys.stderr, flush=True)
            return 2
        if tracer is not None:
            tracer.install(node)
        executor.add_node(node)
        # Start-up (imports, scenario, compiled kernels) leaves a few hundred thousand
        # objects that the cyclic GC's full collections would scan again mid-run: one
        # of them took 70-380 ms in a 60 s real-time run (gc.callbacks, every node).
        # Collected once now and frozen out of later collections, a mid-run full
        # collection takes 0.2-2 ms.
        gc.collect()
        gc.freeze()
        if prof_dir:
            import cProfile

            profiler = cProfile.Profile()
            profiler.enable()
        # Spin in slices of 0.1 s rather than spin(): the EventsExecutor's spin() blocks
        # inside C++ and never lets Python's SIGINT / SIGTERM handlers run. A slice
        # handles every event that comes within it (a future that never completes),
        # so the Python loop runs ten times a second, not once per message.
        # (Measured: about 10 % more lockstep steps per second than spin_once per event.)
        # The SingleThreadedExecutor, a Python loop either way, keeps spin_once.
        # Liveness: every pass of the loop re-arms faulthandler's watchdog (a C thread
        # that needs no GIL); a main thread stuck for LIVENESS seconds, a deadlock
        # included, gets its Python tracebacks dumped to stderr and the process ends
        # with code 1 instead of hanging unseen.
        live = float(os.environ.get("MMTLA_LIVENESS", "") or LIVENESS)
        never = Future()
        spin = ((lambda: executor.spin_once(timeout_sec=0.1)) if isinstance(executor, Executor)
                else (lambda: executor.spin_until_future_complete(never, timeout_sec=0.1)))
        stop["spinning"] = True
        while rclpy.ok() and not stop["asked"]:
            faulthandler.dump_traceback_later(live, exit=True)
            try:
                spin()
            except RuntimeError:
                # SIGINT shuts the context down from rclpy's signal handler; one that
                # lands while the SingleThreadedExecutor builds its wait set surfaces
                # here as RCLError "context is not valid" (seen in CI): that is the
                # shutdown asked for, anything else is an error
                if rclpy.ok():
                    raise
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # stopping: no further SIGINT / SIGTERM (one SIGINT both shuts the rclpy context
        # down and leaves Python a KeyboardInterrupt to raise at some later bytecode:
        # seen raised in here, a traceback and exit code 1 after a clean run)
        while True:
            try:
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                signal.signal(signal.SIGTERM, signal.SIG_IGN)
                break
            except KeyboardInterrupt:  # the one pending, raised inside signal.signal (CI)
                pass
        # the Python guard exits cleanly after SHUTDOWN_GRACE; the C watchdog ends the
        # process (code 1, tracebacks) if even that cannot run
        faulthandler.dump_traceback_later(SHUTDOWN_GRACE + 3.0, exit=True)
        _bounded_shutdown(prog)
        if profiler is not None and node is not None:
            profiler.disable()
            profiler.dump_stats(os.path.join(prof_dir, f"{node.get_name()}.prof"))
        if node is not None:
            trace.dump_from_env(tracer, node.get_name())
            # the executor lets go of the node's entities first, so that no DDS listener
            # thread of the EventsExecutor calls into one while it is destroyed (a demo
            # run's controller hung 8 s in that teardown, the GIL held, and was ended
            # with code 1 by the watchdog)
            try:
                executor.remove_node(node)
            except Exception as exc:  # teardown goes on regardless
                print(f"{prog}: removing the node from the executor: {exc}",
                      file=sys.stderr, flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def parse(argv: list[str], description: str) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=description)
    return ap.parse_args(argv)


#: Real-time tolerance of the EKF, bank and weights nodes (read-only).
MAX_LAG = Param("max_lag_steps", 0, "real time: go on without the command of a step once "
                "the sample this many steps later is here, holding the last one (0: lockstep,"
                " always wait)", read_only=True, low=0, high=1000)

#: Parameters every loop node shares: which scenario and scheme it runs.
SCENARIO_PARAMS = (
    Param("scenario", "trms_step", "MIMO scenario file or shipped name", read_only=True),
    Param("scheme", "mmtla", "scheme of the scenario (mmtla | single)", read_only=True),
)


def load_parts(node: Any) -> tuple[Any, Any]:
    """The scenario and the core objects of the node's scheme (see ``runner.build_parts``)."""
    from ..compile import compile_all
    from ..runner import build_parts
    from ..scenario import load_scenario, resolve_scenario

    vals = declare(node, SCENARIO_PARAMS)
    scn = load_scenario(resolve_scenario(vals["scenario"]))
    specs = {s.name: s for s in scn.schemes}
    if vals["scheme"] not in specs:
        raise ValueError(f"parameter scheme: {vals['scheme']!r} is not one of {sorted(specs)}")
    parts = build_parts(scn, specs[vals["scheme"]])
    compile_all((scn.plant,))  # load the compiled kernels now, not at the first step
    return scn, parts


#: Later A messages that show the A stream has resumed past a step it will never send
#: (waiting for A(k): one publisher's messages arrive in order), and, waiting for B(k),
#: how many later A messages show that B(k) will not come either (the two streams are
#: different topics, so B(k) may merely be late by a few steps).
RESUME_AFTER = 3
RESUME_AFTER_B = 50


class StepSequencer:
    """Apply two message streams in the lockstep order A(0), B(0), A(1), B(1), ...

    Messages of different publishers can arrive in any order (and a replayed bag
    stamps A(k) and B(k) alike); each one waits here until it is its turn.
    ``on_a(k, payload)`` and ``on_b(k, payload)`` are called in order. With
    ``first=None`` the sequence joins at the step of the first A message (a node
    restarted mid-run: the transient-local history it receives starts wherever the
    publishers' history does); earlier B messages count as stale, and while joining a
    B message that is missing although later ones are there (evicted from the history)
    is skipped and counted in ``skipped``. Such a node also follows a restart of the
    node *upstream*: when A(k) is missing while ``RESUME_AFTER`` later A messages are
    here (the restarted publisher joined its own inputs at a later step, so A(k) will
    never come), the sequence resumes at the earliest of them, the steps between counted
    in ``skipped``; likewise when B(k) is missing while ``RESUME_AFTER_B`` later A
    messages are here. Messages of one publisher arrive in order, so in an undisturbed
    run A(k + 1) is never here before A(k).

    ``max_lag`` > 0 (real time): when B(k) is still missing while A(k + max_lag) is
    already here, the sequence does not wait for it: ``on_b(k, None)`` lets the node
    substitute (hold the last command) and the step is counted in ``skipped``. With
    0 (lockstep) it always waits.
    """

    def __init__(self, on_a: Callable[[int, Any], None], on_b: Callable[[int, Any], None],
                 first: int | None = 0, max_lag: int = 0) -> None:
        self.on_a, self.on_b = on_a, on_b
        self.k = first
        self.phase = "a"
        self.a: dict[int, Any] = {}
        self.b: dict[int, Any] = {}
        self.stale = 0
        self.skipped = 0
        self.rejoins = first is None
        self.max_lag = int(max_lag)

    def _join(self, k: int) -> None:
        """Go on from A(k): earlier B messages are stale."""
        self.k, self.phase = k, "a"
        old = [j for j in self.b if j < k]
        for j in old:
            del self.b[j]
        self.stale += len(old)

    def push_a(self, k: int, payload: Any) -> None:
        if self.k is None:  # join here
            self._join(k)
        if k < self.k or (k == self.k and self.phase == "b"):
            self.stale += 1
            return
        self.a[k] = payload
        self._drain()

    def push_b(self, k: int, payload: Any) -> None:
        if self.k is not None and k < self.k:
            self.stale += 1
            return
        self.b[k] = payload
        if self.k is not None:
            self._drain()

    def _drain(self) -> None:
        while True:
            if self.phase == "a" and self.k in self.a:
                self.on_a(self.k, self.a.pop(self.k))
                self.phase = "b"
            elif self.phase == "b" and self.k in self.b:
                self.on_b(self.k, self.b.pop(self.k))
                self.phase = "a"
                self.k += 1
            elif (self.phase == "b" and self.rejoins and self.b
                  and min(self.b) > self.k and self.k + 1 in self.a):
                self.skipped += 1  # B(k) never comes (evicted history): go on with A(k+1)
                self.phase = "a"
                self.k += 1
            elif (self.rejoins and self.a and min(self.a) > self.k and (
                    (self.phase == "a" and len(self.a) >= RESUME_AFTER)
                    or (self.phase == "b" and self.k not in self.b
                        and len(self.a) >= RESUME_AFTER_B))):
                j = min(self.a)  # the upstream node restarted and resumed at step j
                self.skipped += j - self.k
                self._join(j)
            elif (self.phase == "b" and self.max_lag > 0 and self.k not in self.b
                  and self.k + self.max_lag in self.a):
                self.skipped += 1  # real time: B(k) is too late, hold the last one
                self.on_b(self.k, None)
                self.phase = "a"
                self.k += 1
            else:
                return


def unpack_cmd(node: Any, msg: bytes, m: int) -> dict[str, Any] | None:
    """The fields of a serialized ``cmd`` message (a ``raw=True`` subscription), or None
    (counted in ``node.rejected``, logged)."""
    from .. import messages as msgs

    try:
        return msgs.unpack_raw(msg, msgs.layout("cmd", u=m))
    except msgs.MessageError as exc:
        node.rejected += 1
        node.get_logger().warn(f"rejected command: {exc}")
        return None


def record_qos() -> Any:
    """For recorders and observers: reliable, keep-all, transient-local, so nothing is
    dropped while the recorder is busy (the writers keep the last 1000 for late joiners)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1000, history=HistoryPolicy.KEEP_ALL,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: Seconds after a node's start during which it publishes a change of its matching at once.
MATCH_WATCH = 10.0

#: Topics outside the loop (not in a plant's namespace), left out of the matching report.
GLOBAL_TOPICS = frozenset({"/diagnostics", "/parameter_events", "/rosout", "/clock"})


def matching(node: Any) -> dict[str, int]:
    """The DDS matching of a node's loop publishers and subscriptions.

    ``{"pub:<topic>": matched subscriptions, "sub:<topic>": matched publishers}`` as the
    node's own middleware sees them: a subscription that the rest of the graph already
    shows is not yet one that this publisher delivers to (seen: the EKF's first estimate
    matched to the bank but not to the controller, which got it 0.5-1.2 s later).
    """
    out = {}
    for pub in node.publishers:
        if pub.topic_name not in GLOBAL_TOPICS:
            out[f"pub:{pub.topic_name}"] = pub.get_subscription_count()
    for sub in node.subscriptions:
        if sub.topic_name not in GLOBAL_TOPICS:
            out[f"sub:{sub.topic_name}"] = sub.get_publisher_count()
    return out


class WithoutEventHandlers:
    """Mixin for the loop's rclpy nodes (``class _EKF(WithoutEventHandlers, Node)``):
    their publishers and subscriptions get no QoS event handlers.

    rclpy gives every publisher and subscription two by default (incompatible QoS,
    incompatible type), each a middleware listener; the node hangs that ended with the
    liveness watchdog's code 1 (a demo run's controller, a CI run's bank) were both in
    the teardown of one (``event_handler.__exit__`` under ``destroy_node``) while the
    peers were leaving too. What the incompatible-QoS warning told is now on
    ``/diagnostics``: a subscription whose publisher offers an incompatible QoS stays
    at ``sub:<topic>`` 0 with the publisher in the graph, and :class:`MatchingWatch`
    names it ("matched 0 of 1").
    """

    def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any,
                         **kw: Any) -> Any:
        from rclpy.event_handler import PublisherEventCallbacks

        kw.setdefault("event_callbacks", PublisherEventCallbacks(use_default_callbacks=False))
        return super().create_publisher(msg_type, topic, qos_profile, **kw)  # type: ignore[misc]

    def create_subscription(self, msg_type: Any, topic: str, callback: Any,
                            qos_profile: Any, **kw: Any) -> Any:
        from rclpy.event_handler import SubscriptionEventCallbacks

        kw.setdefault("event_callbacks",
                      SubscriptionEventCallbacks(use_default_callbacks=False))
        return super().create_subscription(  # type: ignore[misc]
            msg_type, topic, callback, qos_profile, **kw)


class MatchingWatch:
    """Graph readiness from the nodes' own matching, read from their ``/diagnostics``.

    ``missing()`` lists what is not ready yet: a topic of ``subscribers`` on which
    ``node`` (the orchestrator's) sees fewer subscriptions than required, a node with no
    status so far, a loop publisher that has matched fewer subscriptions than ``node``
    sees on its topic, or a subscription with fewer matched publishers than the graph
    shows (at least one). Empty: every message published from now on reaches every
    subscriber there is, the recorder included. :func:`loop_watch` builds the one of a
    plant's loop.
    """

    def __init__(self, node: Any, names: Sequence[str],
                 subscribers: dict[str, int] | None = None) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.node, self.names = node, list(names)
        self.subscribers = dict(subscribers or {})
        self.status: dict[str, dict[str, str]] = {}
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_status, 50)

    def _on_status(self, msg: Any) -> None:
        for st in msg.status:
            if st.name in self.names:
                self.status[st.name] = {kv.key: kv.value for kv in st.values}

    def missing(self) -> list[str]:
        out = []
        for topic, need in self.subscribers.items():
            have = self.node.count_subscribers(topic)
            if have < need:
                out.append(f"{topic}: the graph shows {have} of {need} subscriptions")
        for name in self.names:
            values = self.status.get(name)
            if values is None:
                out.append(f"{name}: no diagnostics yet")
                continue
            for key, value in values.items():
                kind, _, topic = key.partition(":")
                if kind == "pub":
                    need = self.node.count_subscribers(topic)
                elif kind == "sub":
                    need = max(1, self.node.count_publishers(topic))
                else:
                    continue
                if int(value) < need:
                    out.append(f"{name} {key}: matched {value} of {need}")
        return out


def loop_watch(node: Any, ns: str, own: dict[str, int] | None = None) -> MatchingWatch:
    """The readiness of the loop under ``ns``: its :data:`LOOP_NODES`, and the graph
    showing :data:`LOOP_SUBSCRIBERS` plus ``own`` (the orchestrator's own subscriptions,
    by topic) on each loop topic."""
    own = own or {}
    return MatchingWatch(node, [f"{ns}/{n}" for n in LOOP_NODES],
                         {f"{ns}/{t}": n + own.get(t, 0) for t, n in LOOP_SUBSCRIBERS.items()})


def add_diagnostics(node: Any, report: Callable[[], tuple[int, str, dict[str, Any]]],
                    period: float = 1.0) -> Any:
    """Publish ``/diagnostics`` (DiagnosticArray) every ``period`` seconds.

    ``report()`` returns ``(level, message, values)`` with level 0 OK, 1 WARN, 2 ERROR
    (``diagnostic_msgs/DiagnosticStatus``) and the counters as key-value pairs; the
    node's :func:`matching` is added to the values. For the first ``MATCH_WATCH`` seconds
    the matching is also checked ten times a second and a change published at once, so
    that an orchestrator waiting for the graph (:class:`MatchingWatch`) sees it without
    waiting for the next report. (Not through DDS "matched" event callbacks: they would
    add an event handler to every publisher and subscription, and rclpy's teardown of
    event handlers under the EventsExecutor is where a node once hung.)
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)

    def tick() -> None:
        level, message, values = report()
        st = DiagnosticStatus(level=bytes([int(level)]), name=node.get_fully_qualified_name(),
                              message=message, hardware_id="mmtla")
        st.values = [KeyValue(key=str(k), value=str(v))
                     for k, v in {**values, **matching(node)}.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = node.get_clock().now().to_msg()
        pub.publish(arr)

    seen = matching(node)
    until = time.monotonic() + MATCH_WATCH

    def watch() -> None:
        nonlocal seen
        now = matching(node)
        if now != seen:
            seen = now
            tick()
        if time.monotonic() > until:
            watcher.cancel()

    watcher = node.create_timer(0.1, watch, clock=steady_clock())
    return node.create_timer(period, tick, clock=steady_clock())


def steady_clock() -> Any:
    """The clock of every timer in the nodes: the monotonic wall clock, never sim time.

    Timers here are watchdogs and reporting (diagnostics, degraded mode, the real-time
    plant's period): with ``use_sim_time`` they must still fire while the simulation
    clock stands still, which is exactly when something is stuck.
    """
    from rclpy.clock import Clock, ClockType

    return Clock(clock_type=ClockType.STEADY_TIME)


def level_of(warn: bool, error: bool = False) -> tuple[int, str]:
    """Diagnostic level and word from two conditions."""
    if error:
        return 2, "ERROR"
    if warn:
        return 1, "WARN"
    return 0, "OK"


def add_tunables(node: Any, checks: dict[str, Callable[[Any], Callable[[], None]]]) -> None:
    """On-set callback for tunable parameters, all-or-nothing.

    ``checks[name](value)`` validates a new value and returns the action that applies
    it, or raises ``ValueError`` with the reason; if any check fails nothing changes
    and the reason is returned to the caller (``mmtla-tune``, ``ros2 param set``).
    Applied values take effect at the next control step.
    """
    from rcl_interfaces.msg import SetParametersResult

    def on_set(params: list[Any]) -> Any:
        actions = []
        for prm in params:
            if prm.name not in checks:
                continue
            try:
                actions.append(checks[prm.name](prm.value))
            except (ValueError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=f"{prm.name}: {exc}")
        for act in actions:
            act()
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)


def positive_float(v: Any, what: str = "value") -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and v < float("inf")):
        raise ValueError(f"{what} must be a finite number > 0, got {v!r}")
    return float(v)


def call_start(client: Any, spin_once: Callable[[], None], started: Callable[[], bool],
               timeout: float = 60.0, retry_after: float = 3.0) -> str:
    """Call the plant's ``start`` service until it answers or the loop is seen running.

    A service response can be lost when the server has not yet matched the client's
    response reader (a known discovery race), so an unanswered call is repeated;
    "already running" from a repeated call counts as started. Returns the plant's
    answer ("" if the loop was seen running first).
    Raises ``RuntimeError`` with the plant's reason if it refused, ``TimeoutError`` if
    nothing starts within ``timeout`` seconds.
    """
    from std_srvs.srv import Trigger

    deadline = time.monotonic() + timeout
    calls = 0
    while time.monotonic() < deadline:
        fut = client.call_async(Trigger.Request())
        calls += 1
        again = min(deadline, time.monotonic() + retry_after)
        while not fut.done() and time.monotonic() < again:
            spin_once()
            if started():
                return ""
        if fut.done():
            res = fut.result()
            if res.success or ("already running" in res.message and calls > 1):
                return res.message
            raise RuntimeError(f"start refused: {res.message}")
    raise TimeoutError(f"the plant did not start within {timeout:g} s")
