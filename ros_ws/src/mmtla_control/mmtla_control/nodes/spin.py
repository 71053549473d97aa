"""The node main loop: process settings, ``rclpy.init`` with the node's own SIGINT /
SIGTERM handling, the spin loop with its liveness watchdog, and the exit code the
orchestrator reads (0 stopped, 2 not started, 1 hung or failed).
"""

from __future__ import annotations

import ctypes
import faulthandler
import gc
import inspect
import linecache
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from ..tools.interrupts import STOP
from . import trace
from .executors import make_executor
from .process import apply_settings

__all__ = ["LIVENESS", "SHUTDOWN_GRACE", "run", "warm_logging"]


#: Seconds a node may take to stop after SIGINT / SIGTERM before it exits regardless.
SHUTDOWN_GRACE = 5.0
#: Seconds the spin loop may go without coming back before the node is ended as hung
#: (``MMTLA_LIVENESS`` overrides it).
LIVENESS = 30.0


def _bounded_shutdown(prog: str, grace: float = SHUTDOWN_GRACE, code: int = 1) -> None:
    """From now on, end the process with ``code`` after ``grace`` seconds whatever rclpy
    is doing.

    Only the teardown after an error still destroys the node and the rclpy context (a
    stop that was asked for ends with :func:`_exit_now`): if that has not finished
    ``grace`` seconds later, a watcher thread says so and exits.
    """
    def watch() -> None:
        time.sleep(grace)
        # os.write, not print: no lock of sys.stderr that a stuck main thread may hold
        os.write(2, f"{prog}: did not shut down within {grace:g} s; exiting\n".encode())
        os._exit(code)

    threading.Thread(target=watch, name="shutdown-guard", daemon=True).start()


def _exit_now(code: int) -> None:
    """End the process with ``code`` now: flush Python's and C's output streams, then
    ``os._exit`` without tearing down the node, the executor or the DDS participant.

    Why not the ordered teardown (``remove_node``, ``destroy_node``, ``try_shutdown``):
    with the EventsExecutor, ``remove_node`` only queues an update for a next spin that
    never comes, so the executor keeps every subscription, service and timer registered
    (their handles held "in use"); ``destroy_node`` then defers their destruction, and
    the executor's destructor, run when :func:`run` returns, unregisters the middleware
    callbacks and finally destroys the DDS readers, all in C++ with the GIL held, after
    the context was shut down and while the peers' DDS threads are still talking to this
    participant. The rare CI hangs fit a block in that sequence: the main thread in a C
    call holding the GIL, so that the Python guard thread could not run, and
    faulthandler's watchdog ending the node with code 1 (the colcon experiment's EKF; a
    fault test's restarted weights node). ``scripts/stress_nodes.py`` catches such hangs
    with gdb; it did not reproduce one in the runs made (docs/benchmarks.md), so this is
    the cause the code supports, not one observed. Nothing in that teardown is needed
    once a stop was asked for: the loop's messages are delivered before the orchestrator
    or a test sends SIGINT (it waits until it has recorded every step), the trace and
    profile dumps are written before this call, and the kernel frees the sockets; the
    peers drop this participant's endpoints after the DDS lease instead of at once, as
    for a node that was killed, which the loop already handles (``test_faults``).
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken pipe: nothing more to say
            pass
    try:
        ctypes.CDLL(None).fflush(None)  # C stdio too (rcutils' console logging)
    except (OSError, AttributeError):
        pass
    os._exit(code)


def warm_logging(node: Node) -> None:
    """Pay at start-up what the node's first log message would cost mid-run.

    rclpy's logger finds its caller with ``inspect.getframeinfo``, whose first call in a
    process maps every loaded module to its file (``inspect.getmodule``: one
    ``getabsfile`` per module, about a thousand here) and reads the caller's source
    (``linecache``): 18-42 ms on the 2-core VM. The first warning of a real-time run,
    the plant's watchdog trip after a stalled EKF or controller, stopped the plant's
    tick for that long (traced: samples 610-617 published together 42 ms late), so the
    first stall of a run took 6-34 periods to recover and the later ones 0. Done here
    for the modules loaded so far and the node's own source; a later call scans only
    the modules imported since.
    """
    inspect.getframeinfo(sys._getframe())
    sources = [getattr(sys.modules.get(m), "__file__", None)
               for m in ("rclpy.impl.rcutils_logger", "rclpy.logging")]
    for cls in type(node).__mro__:
        try:
            sources.append(inspect.getsourcefile(cls))
        except (TypeError, OSError):  # defined in C, or with no source file
            pass
    for source in filter(None, sources):
        linecache.getlines(source)


def run(make_node: Callable[[], Node] | Sequence[Callable[[], Node]],
        args: list[str] | None = None,
        connect: Callable[[list[Node]], None] | None = None) -> int:
    """The rclpy ``main()`` skeleton: init, build, spin, clean shutdown on SIGINT/SIGTERM.

    ``make_node()`` builds the node (a node class, as in ``main(args=None)`` of
    ``demo_nodes_py/topics/talker.py``); a sequence of them builds several nodes in this
    process, spun by one executor (manual composition, as ``manual_composition`` of
    ros2/demos' ``composition``: each node keeps its name, topics, parameters and
    ``/diagnostics``; the process's ``--ros-args`` apply to every one of them, a params
    file's entries to the node they name). ``args`` go to ``rclpy.init`` (None:
    ``sys.argv``), so ``--ros-args`` (remaps, params files) always works. Returns the
    exit code. A node whose parameters (command line or params file) or scenario are
    invalid is not started (nor are the others of its process): one line on stderr
    names the parameter and the reason, exit code 2. Any other exception propagates, so
    the process exits non-zero and the orchestrator sees the failure. A node stopped by
    SIGINT / SIGTERM (exit code 0) or not started (2) ends the process from here without
    tearing anything down (:func:`_exit_now` says why); ``MMTLA_TEARDOWN=destroy``
    restores the ordered teardown, to measure the hang it can meet
    (``scripts/stress_nodes.py --teardown``). ``connect(nodes)``, if given, wires the
    nodes of the process to each other once they are built (and traced) and before
    they spin (``ekf_controller``'s in-process hand-off).
    """
    args = sys.argv if args is None else args
    apply_settings()  # before rclpy.init: the DDS threads inherit them
    # SIGINT / SIGTERM are this function's alone (rclpy installs no handler), through
    # the orchestrator's StopSignals (``tools/interrupts.py``), installed even if this
    # process was started with SIGINT ignored (a shell does that to a command started
    # with & without job control). A signal is noted before anything is raised: during
    # start-up a KeyboardInterrupt (start-up stops at once; one that Python swallows,
    # raised while a finalizer runs, is still seen: a node given SIGTERM during start-up
    # spun on in CI before); while spinning the loop holds the signals and looks at them
    # between its 0.1 s slices. So neither a KeyboardInterrupt inside a message callback
    # nor rclpy's own handler, which shuts the context down while the executor may still
    # run callbacks that publish, can make the executor log a FATAL callback exception
    # (both seen at a Ctrl-C of a real-time loop).
    outcome: int | None = None  # the exit code once decided (None: an error propagates)
    STOP.install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    prog = os.path.basename(args[0]) if args else "node"
    prof_dir = os.environ.get("MMTLA_PROFILE_DIR")  # developer aid: cProfile per node
    profiler = None
    makers = [make_node] if callable(make_node) else list(make_node)
    nodes: list[Node] = []
    tracers: list[trace.Tracer] = []  # developer aid: MMTLA_TRACE_DIR, per-hop timing
    try:
        executor = make_executor()
        for make in makers:
            try:
                nodes.append(make())
            except (ParameterException, ValueError, OSError) as exc:
                name = getattr(make, "NODE_NAME", getattr(make, "__name__", make))
                which = f"{name}: " if len(makers) > 1 else ""  # which node of the process
                print(f"{prog}: not started: {which}{exc}", file=sys.stderr, flush=True)
                outcome = 2
                return outcome
        for node in nodes:
            tracer = trace.tracer_from_env()
            if tracer is not None:
                tracer.install(node)
                tracers.append(tracer)
        if connect is not None:
            connect(nodes)
        for node in nodes:
            executor.add_node(node)
            warm_logging(node)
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
        STOP.hold()  # never released: the process ends from the finally clause
        while rclpy.ok() and not STOP.received:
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
        outcome = 0
    except (KeyboardInterrupt, ExternalShutdownException):
        outcome = 0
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
        # the C watchdog ends the process (code 1, tracebacks) if what follows blocks
        faulthandler.dump_traceback_later(SHUTDOWN_GRACE + 3.0, exit=True)
        if profiler is not None and nodes:
            profiler.disable()
            profiler.dump_stats(os.path.join(
                prof_dir, "+".join(n.get_name() for n in nodes) + ".prof"))
        for node, tracer in zip(nodes, tracers):
            trace.dump_from_env(tracer, node.get_name())
        if outcome is not None and os.environ.get("MMTLA_TEARDOWN", "") != "destroy":
            _exit_now(outcome)  # stopped as asked, or not started: no teardown (above)
        # an error (or MMTLA_TEARDOWN=destroy, kept to measure the hang this avoids with
        # scripts/stress_nodes.py): tear down in order, the traceback printed after it,
        # the Python guard ending the process after SHUTDOWN_GRACE if that hangs
        _bounded_shutdown(prog, code=1 if outcome is None else outcome)
        for node in nodes:
            try:
                executor.remove_node(node)
            except Exception as exc:  # teardown goes on regardless
                print(f"{prog}: removing the node from the executor: {exc}",
                      file=sys.stderr, flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0  # not reached: the finally clause exits or an error propagates
