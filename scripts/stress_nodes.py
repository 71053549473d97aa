#!/usr/bin/env python3
"""Start and stop the five-node loop many times and catch a node that hangs; prints figures.

Each cycle runs a short lockstep experiment of the TRMS loop (plant, EKF, bank, weights,
controller as processes, as the integration tests start them), on every second cycle
kills one node mid-run with SIGKILL and restarts it (as the fault tests do) and waits
until the restarted node publishes its first ``/diagnostics``, then stops every node
with SIGINT. A node that has not exited ``--hang-after`` seconds after SIGINT, or that
does not come up within ``--up-within`` seconds, is a hang: ``gdb -p PID -batch -ex
"thread apply all bt"`` is attached at once and its C backtraces of every thread are
saved to ``--out``, with the node's own output (which ends with faulthandler's Python
tracebacks when its watchdog fires). ``--busy`` (default on) keeps one core busy with
another process for the whole run, as a shared CI machine does.

The nodes get ``MMTLA_LIVENESS=120`` so that a stuck spin loop is caught here, with gdb,
before its watchdog ends it; a stuck teardown is caught ``--hang-after`` seconds after
SIGINT, before the teardown watchdog (``SHUTDOWN_GRACE + 3`` s) fires.

Usage: ``python scripts/stress_nodes.py [--cycles 50] [--steps 300] [--out stress-out]``
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

VICTIMS = ("weights", "bank")  # the loop goes on degraded without either (test_faults)
#: the loop of the cycle under way (its node processes are killed if this driver is stopped)
LIVE: list = []
EXES = {"weights": "mmtla-weights", "bank": "mmtla-bank", "ekf": "mmtla-ekf"}
#: the node name each victim's /diagnostics status carries
NAMES = {"weights": "second_level_weights", "bank": "estimator_bank", "ekf": "ekf"}


def backtraces(pid: int) -> str:
    """gdb's C backtraces of every thread of ``pid`` (or why they could not be taken)."""
    try:
        r = subprocess.run(["gdb", "-p", str(pid), "-batch", "-ex", "info threads",
                            "-ex", "thread apply all bt"],
                           capture_output=True, text=True, timeout=120)
        return r.stdout + r.stderr
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"gdb failed: {exc}"


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system) of process ``pid`` so far, s (0 if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def save_hang(out: Path, cycle: int, name: str, proc, what: str) -> Path:
    """Attach gdb to a hung node, then collect its output once it ends (or kill it).

    The node's CPU use over one second is noted first: a node still compiling or
    working (a slow start on a loaded machine) uses CPU, a deadlocked one none."""
    c0 = cpu_seconds(proc.pid)
    time.sleep(1.0)
    busy = cpu_seconds(proc.pid) - c0
    what += f"; {busy:.2f} s CPU in the last 1 s ({'busy' if busy > 0.05 else 'idle'})"
    bt = backtraces(proc.pid)
    try:
        code = proc.wait(20)  # the node's own watchdog ends it, tracebacks on stderr
    except subprocess.TimeoutExpired:
        proc.kill()
        code = proc.wait()
    text = proc.stdout.read().decode(errors="replace") if proc.stdout else ""
    f = out / f"hang-{cycle:04d}-{name}.txt"
    f.write_text(f"cycle {cycle}: {name} (pid {proc.pid}) {what}; exit code {code}\n\n"
                 f"== gdb: thread apply all bt ==\n{bt}\n\n== node output ==\n{text}\n")
    return f


def first_diagnostics(loop, name: str) -> list[float]:
    """A cell set to the monotonic time at which ``/<ns>/<name>`` first publishes
    ``/diagnostics`` after this call (empty until then)."""
    from diagnostic_msgs.msg import DiagnosticArray

    seen: list[float] = []

    def on_diag(m) -> None:
        if not seen and any(st.name.endswith(f"/{name}") for st in m.status):
            seen.append(time.monotonic())

    loop.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    return seen


def cycle_once(i: int, args, out: Path) -> tuple[list[Path], dict[str, int], float]:
    """One start / (kill, restart) / stop cycle; the hangs it saw, the exit codes and how
    long the nodes took to exit after SIGINT (the slowest)."""
    import rclpy
    from test_nodes_lockstep import Loop

    hangs: list[Path] = []
    loop = Loop("mmtla", args.steps, args.domain)
    LIVE.append(loop)
    victim = VICTIMS[(i // 2) % len(VICTIMS)] if args.restart and i % 2 else None
    try:
        try:
            loop.start()
        except BaseException as exc:  # start-up never finished: which node is stuck?
            for n, p in loop.procs.procs.items():
                if p.poll() is None:
                    hangs.append(save_hang(out, i, n, p, f"start-up did not finish: {exc}"))
            return hangs, {}, 0.0
        if victim:
            loop.spin_until(args.steps // 3, timeout=120)
            loop.procs.procs[victim].kill()
            loop.procs.procs[victim].wait(10)
            k = loop.n_cmds
            loop.spin_until(k + 50, timeout=120, allow_dead=(victim,))
            up = first_diagnostics(loop, NAMES[victim])
            loop.procs.start(victim, EXES[victim],
                             {"horizon_steps": str(args.steps)} if victim == "bank" else None)
            deadline = time.monotonic() + args.up_within
            while not up and time.monotonic() < deadline:
                loop.ex.spin_once(timeout_sec=0.05)
            if not up:
                p = loop.procs.procs[victim]
                hangs.append(save_hang(out, i, victim, p, "restarted, did not come up within "
                                       f"{args.up_within:g} s"))
        if not hangs:
            loop.spin_until(args.steps, timeout=120)
    finally:
        loop.node.destroy_node()
        rclpy.try_shutdown(context=loop.ctx)
    procs = {n: p for n, p in loop.procs.procs.items() if p.poll() is None}
    t0 = time.monotonic()
    for p in procs.values():
        p.send_signal(signal.SIGINT)
    while any(p.poll() is None for p in procs.values()) and \
            time.monotonic() - t0 < args.hang_after:
        time.sleep(0.02)
    slowest = time.monotonic() - t0
    codes = {}
    for n, p in procs.items():
        if p.poll() is None:
            hangs.append(save_hang(out, i, n, p, f"not exited {args.hang_after:g} s after "
                                   "SIGINT"))
        codes[n] = p.wait()
        if any(h.name.endswith(f"-{n}.txt") for h in hangs):
            continue
        text = p.stdout.read().decode(errors="replace") if p.stdout else ""
        # the shutdown guard's exit (code 0 after SHUTDOWN_GRACE) is a hang too
        if codes[n] != 0 or "did not shut down within" in text:
            f = out / f"exit-{i:04d}-{n}.txt"
            f.write_text(f"cycle {i}: {n} exit code {codes[n]}\n{text}")
            hangs.append(f)
    return hangs, codes, slowest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycles", type=int, default=50)
    ap.add_argument("--steps", type=int, default=300, help="lockstep steps per cycle")
    ap.add_argument("--hang-after", type=float, default=4.0, metavar="S",
                    help="a node not exited S s after SIGINT is hung (below the 5 s guard)")
    ap.add_argument("--up-within", type=float, default=90.0, metavar="S",
                    help="a restarted node without /diagnostics within S s is hung")
    ap.add_argument("--no-restart", dest="restart", action="store_false",
                    help="no node killed and restarted on odd cycles")
    ap.add_argument("--no-busy", dest="busy", action="store_false",
                    help="no busy-loop process keeping one core busy")
    ap.add_argument("--teardown", choices=["exit", "destroy"], default="exit",
                    help="how a node stopped by SIGINT ends: exit (the default: flush, "
                         "os._exit) or destroy (the ordered teardown of node, executor and "
                         "context; MMTLA_TEARDOWN=destroy)")
    ap.add_argument("--out", type=Path, default=Path("stress-out"))
    ap.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID (default: by pid)")
    args = ap.parse_args()
    args.domain = args.domain if args.domain is not None else 180 + os.getpid() % 40
    args.out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("MMTLA_LIVENESS", "120")  # the node processes inherit it
    os.environ["MMTLA_TEARDOWN"] = args.teardown
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(3))  # run the clean-up below
    busy = (subprocess.Popen([sys.executable, "-c", "while True: pass"]) if args.busy
            else None)
    print(f"{os.cpu_count()} cores; {args.cycles} cycles of {args.steps} lockstep steps, "
          f"{'a node killed and restarted every second cycle, ' if args.restart else ''}"
          f"{'one core kept busy, ' if busy else ''}domain {args.domain}, "
          f"teardown {args.teardown}; "
          f"hang: not exited {args.hang_after:g} s after SIGINT", flush=True)
    found: list[Path] = []
    slow: list[float] = []
    t_start = time.monotonic()
    try:
        for i in range(args.cycles):
            try:
                hangs, codes, slowest = cycle_once(i, args, args.out)
            except AssertionError as exc:  # a node died mid-run (Loop.spin_until)
                f = args.out / f"died-{i:04d}.txt"
                f.write_text(f"cycle {i}: {exc}\n")
                hangs, codes, slowest = [f], {}, 0.0
                for p in LIVE[-1].procs.procs.values():
                    if p.poll() is None:
                        p.kill()
            found += hangs
            slow.append(slowest)
            print(f"cycle {i:4d}: slowest exit {slowest:5.2f} s, codes "
                  f"{sorted(set(codes.values()))}"
                  + "".join(f"\n  HANG -> {h}" for h in hangs), flush=True)
    finally:
        for loop in LIVE[-1:]:
            for p in loop.procs.procs.values():
                if p.poll() is None:
                    p.kill()
        if busy is not None:
            busy.kill()
            busy.wait()
    n = len(slow)
    slow.sort()
    print(f"{n} cycles in {time.monotonic() - t_start:.0f} s; {len(found)} hang(s) or non-zero "
          f"exit(s); exit after SIGINT: median {slow[n // 2]:.2f} s, max {slow[-1]:.2f} s"
          if n else "no cycle ran")
    sys.exit(1 if found else 0)


if __name__ == "__main__":
    main()
