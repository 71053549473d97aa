#!/usr/bin/env python3
"""Real-time benchmark of the five-node TRMS loop against the machine's own floor.

The plant runs on the wall clock (``mode: realtime``) at ``--rate`` Hz holding the last
command; the EKF, bank (N = 4), weights and controller nodes follow it, in real-time
mode too (newest sample wins; ``--mode lockstep``: the nodes keep the lockstep rules,
every sample in order, as before that mode existed). The plant measures, for every
sample, the time from publishing the encoder angles to the arrival of the command
computed from them (p50 / p99 / max), and counts the periods whose command had not
arrived when the next tick came (missed periods), by cause.

In the same run a reference process (one Python thread, no ROS) sleeps to the same grid
(``time.sleep`` to each grid point): its wake-up lateness and its rate of wake-ups more
than one period late are the machine's floor at that moment; the loop's figures are
printed beside them and as ratios. Targets: p99 latency <= 4 x the reference's p99
wake-up, missed periods <= 3 x the reference's rate. ``--busy N``: N more processes
each keep a core busy for the run (a noisy host). The real-time configuration:
``--cpus 0:1 --cpu-dma-latency 0`` (the path on CPU 0, the bank and weights on CPU 1,
idle CPUs polling; docs/realtime.md has the figures). The plant, the EKF and the
controller run as three nodes of one process (``plant_loop``: sample and command handed
on by calls, as ros2_control runs hardware and controllers in one loop), as
``mmtla-experiment --mode realtime`` runs them; ``--compose path``: the EKF and the
controller in one (``ekf_controller``), the plant in its own; ``--no-compose``: five
processes. This process follows only
``/diagnostics`` unless ``--watch cmd``. It prints every missed period by cause (the
accounting of ``mmtla-experiment --mode realtime``), the p99 latency by minute, with
``--hops`` where the latency goes and where each lost command was lost (the traces
paired by step), each node's CPU time per period and the host's steal time over the
measured window (``/proc/<pid>/stat``, ``/proc/stat``), and last the run's row of the
table in docs/realtime.md.

Usage: ``python scripts/bench_realtime.py [--seconds 60] [--rate 200] [--busy 1]
[--mode realtime|lockstep] [--executor events|single] [--cpus 0:1]
[--cpu-dma-latency 0] [--no-compose | --compose path] [--hops]``
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from floor import read_reference, start_reference
from rosproc import add_process_options, process_settings


def main() -> None:
    from mmtla_control.tools.experiment import add_compose_options, composition

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--mode", choices=["realtime", "lockstep"], default="realtime",
                    help="the loop nodes' mode (the plant is real time either way)")
    ap.add_argument("--busy", type=int, default=0, metavar="N",
                    help="N processes each keeping a core busy during the run")
    ap.add_argument("--executor", choices=["single", "events"], default=None)
    ap.add_argument("--rt-priority", type=int, default=0,
                    help="run the node processes under SCHED_FIFO at this priority (root)")
    ap.add_argument("--warmup", type=float, default=1.0,
                    help="seconds at the start left out of the statistics (discovery, first "
                         "calls into each node)")
    ap.add_argument("--watch", choices=["diagnostics", "cmd"], default="diagnostics",
                    help="what this process subscribes to: the plant's /diagnostics only "
                         "(default: no sixth process woken by every command), or also "
                         "every command (as the integration tests do)")
    add_process_options(ap)
    add_compose_options(ap)  # as mmtla-experiment's
    ap.add_argument("--hops", action="store_true",
                    help="trace every node (MMTLA_TRACE_DIR) and print where the latency "
                         "goes, hop by hop, and what caused each missed period")
    ap.add_argument("--trace-dir", default=None, metavar="DIR",
                    help="with --hops: keep the nodes' traces in DIR (default: a temporary "
                         "directory)")
    args = ap.parse_args()
    args.compose = composition(args.mode, args.compose)
    node_env, settings = process_settings(ap, args)
    if args.executor:
        os.environ["MMTLA_EXECUTOR"] = args.executor
    if args.rt_priority:
        os.environ["MMTLA_RT_PRIORITY"] = str(args.rt_priority)
    from rosproc import scenario_variant
    from test_nodes_lockstep import Loop  # the integration tests' harness

    from mmtla_control.nodes.executors import DEFAULT_EXECUTOR
    from mmtla_control.tools.interrupts import STOP

    STOP.install()  # SIGTERM as SIGINT: the clean-up below stops the node processes

    steps = int(round(args.seconds * args.rate))
    kind = os.environ.get("MMTLA_EXECUTOR") or DEFAULT_EXECUTOR
    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"{os.cpu_count()} cores, load average {load} at the start; five-node TRMS loop "
          f"(mmtla, N = 4) in real time at {args.rate:g} Hz for {args.seconds:g} s ({steps} "
          f"periods, nodes in {args.mode} mode, {kind} executor; the first "
          f"{args.warmup:g} s left out of the statistics"
          + (f"; SCHED_FIFO priority {args.rt_priority}" if args.rt_priority else "")
          + (f"; {args.busy} busy process(es)" if args.busy else "")
          + {"path": "; EKF and controller composed in one process",
             "rig": "; plant, EKF and controller composed in one process",
             "none": "; EKF and controller in processes of their own"}[args.compose]
          + settings + ")")
    with tempfile.TemporaryDirectory() as tmp:
        if args.hops:
            os.environ["MMTLA_TRACE_DIR"] = args.trace_dir or os.path.join(tmp, "trace")
            os.makedirs(os.environ["MMTLA_TRACE_DIR"], exist_ok=True)
        scn = scenario_variant("trms_step", tmp, name="trms_step_realtime",
                               horizon=float(args.seconds), control_period=1.0 / args.rate)
        loop = Loop("mmtla", steps, 90 + os.getpid() % 40, scenario=str(scn),
                    plant_params={"mode": "realtime", "watchdog_timeout": "0.05",
                                  "stats_warmup": str(args.warmup)}, watch=args.watch,
                    node_params={n: {"mode": args.mode}
                                 for n in ("ekf", "bank", "weights", "controller")},
                    node_env=node_env, compose=args.compose)
        status = watch_diagnostics(loop)
        busy: list[subprocess.Popen] = []
        ref = None
        usage: dict[str, tuple] = {}
        sampler: threading.Thread | None = None
        try:
            loop.start()
            # CPU time of every node and the host's steal over the measured window: from
            # the end of the warm-up to half a second before the last period
            pids = {n: p.pid for n, p in loop.procs.procs.items()}
            sampler = threading.Thread(target=sample_usage, daemon=True, args=(
                pids, time.monotonic() + args.warmup,
                time.monotonic() + max(args.warmup + 1.0, args.seconds - 0.5), usage))
            sampler.start()
            busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                    for _ in range(args.busy)]
            # the floor, measured while the loop runs
            ref = start_reference(1.0 / args.rate, max(1.0, args.seconds - args.warmup - 1.0))
            deadline = time.monotonic() + args.seconds + 30.0
            while loop.n_cmds < steps - 1 and time.monotonic() < deadline:
                loop.spin_until(steps, timeout=1.0)
            settle = time.monotonic() + 2.5  # the nodes' last /diagnostics (every 1 s)
            while time.monotonic() < settle:
                loop.ex.spin_once(timeout_sec=0.05)
        finally:
            for p in busy:
                p.kill()
                p.wait()
            if sampler is not None:
                sampler.join(timeout=1.0)  # done unless the run ended early
            reference = read_reference(ref) if ref else None
            codes = loop.close()
        log = loop.procs.output(next(n for n in loop.procs.procs if n.startswith("plant")))
        # a node that did not exit cleanly: its last words, printed at the end
        failed_logs = {n: loop.procs.output(n)[-3000:] for n, c in codes.items() if c != 0}
        if args.hops:
            from mmtla_control.nodes import trace

            traces = trace.load_traces(os.environ["MMTLA_TRACE_DIR"])
    m = re.search(r"realtime summary: (.*)", log)
    if not m:
        sys.exit(f"no summary from the plant (exit codes {codes}):\n{log[-2000:]}")
    vals = dict(kv.split("=") for kv in m.group(1).split())
    periods = int(vals["periods"])
    missed = int(vals["missed_periods"])
    p99 = float(vals["latency_p99_ms"])
    rate = missed / max(periods, 1)
    print(f"latency sample -> command: p50 {float(vals['latency_p50_ms']):.3f} ms, "
          f"p99 {p99:.3f} ms, max {float(vals['latency_max_ms']):.3f}"
          f" ms over {vals['commands_timed']} commands; the plant's tick late by p99 "
          f"{float(vals.get('tick_late_p99_ms', 'nan')):.3f} ms")
    print(f"missed periods: {missed} of {periods} = {100.0 * rate:.3f} %; "
          + (f"commands received by the observer {len(loop.cmds)}; "
             if args.watch == "cmd" else "") + f"exit codes {codes}")
    grid99 = float(vals.get("grid_latency_p99_ms", "nan"))
    print(f"grid point -> command (the tick's lateness and the latency): p50 "
          f"{float(vals.get('grid_latency_p50_ms', 'nan')):.3f} ms, p99 {grid99:.3f} ms, max "
          f"{float(vals.get('grid_latency_max_ms', 'nan')):.3f} ms")
    if "latency_p99_by_window_ms" in vals:
        print(f"p99 latency by minute (ms): {vals['latency_p99_by_window_ms']}")
    if reference:
        r_rate = reference["missed"] / max(reference["periods"], 1)
        print(f"reference thread (the floor, same grid, same time): wake-up p50 "
              f"{reference['wake_p50_ms']:.3f} ms, p99 {reference['wake_p99_ms']:.3f} ms, max "
              f"{reference['wake_max_ms']:.3f} ms; woke a period or more late for "
              f"{reference['missed']} of {reference['periods']} = {100.0 * r_rate:.3f} %")
        ratio_p99 = p99 / reference["wake_p99_ms"] if reference["wake_p99_ms"] > 0 else np.inf
        ratio_miss = rate / r_rate if r_rate > 0 else (0.0 if missed == 0 else np.inf)
        print(f"ratios loop / floor: p99 {ratio_p99:.2f} (target <= 4), missed periods "
              f"{ratio_miss:.2f}" + (" (the floor missed none)" if r_rate == 0 else "")
              + f" (target <= 3); from the grid point, p99 "
              f"{grid99 / reference['wake_p99_ms']:.2f}")
    print_accounting(vals, status, loop.ns, float(vals["u_max_abs"]), str(scn_limit(args)))
    cpu_cells = print_usage(usage, 1.0 / args.rate)
    if reference:
        # one row of the docs' table (docs/realtime.md), the command's options first
        opts = " ".join(a for a in sys.argv[1:] if a not in ("--hops",)) or "(defaults)"
        print(f"table row: | `{opts}` | {load.split()[0]} | "
              f"{float(vals['latency_p50_ms']):.2f} / {p99:.2f} / "
              f"{float(vals['latency_max_ms']):.1f} | {100.0 * rate:.3g} % | "
              f"{reference['wake_p99_ms']:.2f} | {100.0 * r_rate:.3g} % | {ratio_p99:.2f} | "
              f"{ratio_miss:.2f} | {cpu_cells} |")
    if args.hops:
        print_hops(traces, 1.0 / args.rate, int(round(args.warmup * args.rate)), missed)
    for name, text in failed_logs.items():
        print(f"--- {name} exited with {codes[name]}; the end of its log:\n{text}")


#: The nodes in the order of the table's CPU column (the sample-to-command path first).
USAGE_ORDER = ("plant", "ekf", "controller", "bank", "weights")


def cpu_ticks(pid: int) -> int | None:
    """utime + stime of a process in clock ticks (``/proc/<pid>/stat`` fields 14 and 15),
    None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            text = f.read()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()  # after "pid (comm) "
    return int(fields[11]) + int(fields[12])


def host_ticks() -> tuple[int, int | None]:
    """The host's CPU time and its steal (clock ticks, ``/proc/stat`` ``cpu`` line, the
    8th value; None where the kernel has no steal column)."""
    with open("/proc/stat") as f:
        vals = [int(v) for v in f.readline().split()[1:]]
    # guest and guest_nice (9th, 10th) are already counted in user and nice
    return sum(vals[:8]), (vals[7] if len(vals) >= 8 else None)


def sample_usage(pids: dict[str, int], t_from: float, t_to: float, out: dict) -> None:
    """Fill ``out`` with the CPU ticks of every pid and of the host at ``t_from`` and
    ``t_to`` (monotonic seconds) and the window's wall seconds between the readings."""
    def read() -> tuple[float, dict[str, int | None], tuple[int, int | None]]:
        return time.monotonic(), {n: cpu_ticks(p) for n, p in pids.items()}, host_ticks()

    time.sleep(max(0.0, t_from - time.monotonic()))
    first = read()
    time.sleep(max(0.0, t_to - time.monotonic()))
    out["first"], out["last"] = first, read()


def print_usage(usage: dict, dt: float) -> str:
    """Print each node's CPU time per period and the host's steal over the window; the
    table's cells (``plant / ekf / controller / bank / weights`` ms, steal ms (%)); with
    ``--compose`` the process holding the EKF and the controller has one figure, in the
    EKF cell (``rig``: the process holding the plant too, in the plant cell)."""
    from mmtla_control.tools.experiment import COMPOSED, RIG

    rig = RIG["trms"][0]
    composed = rig if rig in usage.get("first", (0, {}))[1] else COMPOSED[0]
    if "last" not in usage:
        print("CPU per period: not measured (the run ended before the window did)")
        return "- | -"
    (t0, c0, (h0, s0)), (t1, c1, (h1, s1)) = usage["first"], usage["last"]
    hz = os.sysconf("SC_CLK_TCK")
    periods = (t1 - t0) / dt
    per: dict[str, float] = {}
    for name in c0:
        if c0[name] is not None and c1[name] is not None:
            per[name] = 1e3 * (c1[name] - c0[name]) / hz / periods
    order = USAGE_ORDER[:2] + (composed,) + USAGE_ORDER[2:]
    names = [n for n in order if n in per] + [n for n in per if n not in order]
    print(f"CPU time per period over {t1 - t0:.1f} s ({periods:.0f} periods; /proc/<pid>/"
          f"stat, {1e3 / hz:g} ms ticks): " + ", ".join(
              f"{n} {per[n]:.3f} ms ({100.0 * per[n] * 1e-3 / dt:.1f} % of a core)"
              for n in names) + f"; the path (plant, EKF, controller) "
          f"{sum(per.get(n, 0.0) for n in (*USAGE_ORDER[:3], composed)):.3f} ms")
    if s0 is None or s1 is None:
        steal = "not reported"
        print("host steal time: not reported (no steal column in /proc/stat)")
    else:
        ms = 1e3 * (s1 - s0) / hz
        pct = 100.0 * (s1 - s0) / max(h1 - h0, 1)
        steal = f"{ms:.0f} ms ({pct:.2g} %)"
        print(f"host steal time over the window: {ms:.0f} ms of {1e3 * (h1 - h0) / hz:.0f} "
              f"ms of CPU time = {pct:.2g} % (the hypervisor ran something else on this "
              "host's CPUs then)")
    cell = "plant" if composed == rig else "ekf"  # one process for several nodes: its
    held = ("plant", "ekf", "controller") if composed == rig else ("ekf", "controller")
    if composed in per:  # figure in the cell of the first
        per = {**per, cell: per[composed]}
    return " / ".join(f"{per[n]:.3f}" if n in per else
                      (f"(in {cell})" if n in held[1:] and composed in per else "-")
                      for n in USAGE_ORDER) + f" | {steal}"


def watch_diagnostics(loop) -> dict[str, dict[str, str]]:
    """Every loop node's newest /diagnostics values, by node name (filled while spinning)."""
    from diagnostic_msgs.msg import DiagnosticArray

    status: dict[str, dict[str, str]] = {}

    def on_status(msg) -> None:
        for st in msg.status:
            if st.name.startswith(loop.ns + "/"):
                status[st.name[len(loop.ns) + 1:]] = {kv.key: kv.value for kv in st.values}

    loop.node.create_subscription(DiagnosticArray, "/diagnostics", on_status, 50)
    return status


def scn_limit(args) -> float:
    """The controller's command limit of the benchmark's scenario (volts)."""
    from mmtla_control.runner import build_parts
    from mmtla_control.scenario import load_scenario, resolve_scenario

    scn = load_scenario(resolve_scenario("trms_step"))
    spec = next(s for s in scn.schemes if s.name == "mmtla")
    return float(build_parts(scn, spec).controller.u_limit)


def print_accounting(vals: dict[str, str], status: dict[str, dict[str, str]], ns: str,
                     u_max: float, limit: str) -> None:
    """Every missed period of the run by its cause, from the plant's and the nodes'
    counters (``tools/experiment_realtime.py``, as ``mmtla-experiment --mode realtime``
    prints it): a command that came after its period, or one that never came (a gap in
    the command steps the plant received: a sample the EKF skipped, an estimate the
    controller skipped, or a command superseded in the plant's reader or lost); and
    what is left unaccounted for. Apart: the samples the plant itself sent a period or
    more late (its tick late)."""
    from mmtla_control.tools.experiment_realtime import accounting, accounting_lines

    print("\n".join(accounting_lines(accounting(vals, status), status)))
    print(f"largest command applied {u_max:.3f} V (the controller's limit {limit} V)")


def print_hops(traces: dict, dt: float, first: int, missed_by_plant: int) -> None:
    from mmtla_control.nodes import trace

    path = trace.critical_path(traces, dt)  # paired by step (real time skips steps)
    print("where the latency goes (ms, from the nodes' traces):")
    print(f"  {'hop':30s} {'p50':>7s} {'p99':>7s} {'max':>8s}")
    for hop, p50, p99, mx in trace.hop_table(path, first):
        print(f"  {hop:30s} {p50:7.3f} {p99:7.3f} {mx:8.3f}")
    m = trace.attribute_misses(path, dt, first)
    hops = ", ".join(f"{h} {n}" for h, n in m["slow_by_hop"].items() if n)
    print(f"missed periods from the traces: {m['missed']} (the plant counted "
          f"{missed_by_plant}): {m['slow_loop']} with a latency over one period"
          + (f" (longest hop: {hops})" if hops else "")
          + f", {m['late_sample']} answered within a period of a sample that went out late"
          + (f", {m['never']} never answered (" + ", ".join(
              f"{w}: {n}" for w, n in m["lost_at"].items() if n) + ")" if "never" in m else ""))
    if m["missed"]:
        # the bursts: missed periods in a row, with the sample's own lateness
        steps = np.asarray(m.get("step_of_index", m["steps"]))
        runs = np.split(steps, np.flatnonzero(np.diff(steps) > 1) + 1)
        print("missed periods in runs of 1, 2, 3+: "
              f"{sum(len(r) == 1 for r in runs)}, {sum(len(r) == 2 for r in runs)}, "
              f"{sum(len(r) >= 3 for r in runs)}; the longest hop of each slow one (step: hop ms)")
        hops = np.stack([path[h] for h in trace.HOPS])
        for j in m["steps"][:40]:
            lat = path["latency"][j]
            step = int(path["step"][j]) if "step" in path else j
            if np.isfinite(lat):
                i = int(np.nanargmax(hops[:, j]))
                print(f"  step {step}: latency {lat * 1e3:.2f} ms, {trace.HOPS[i]} "
                      f"{hops[i, j] * 1e3:.2f} ms")
            else:
                print(f"  step {step}: never answered, "
                      f"{trace.LOST_AT[int(path['lost_at'][j])]}")


if __name__ == "__main__":
    main()
