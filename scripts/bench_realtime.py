#!/usr/bin/env python3
"""Real-time benchmark of the five-node TRMS loop; prints figures (not a timed test).

The plant runs on the wall clock (``mode: realtime``) at ``--rate`` Hz holding the last
command; the EKF, bank (N = 4), weights and controller nodes follow it. The plant
measures, for every sample, the time from publishing the encoder angles to the arrival
of the command computed from them (p50 / p99 / max), and counts the periods whose
command had not arrived when the next tick came (missed periods). Targets at 200 Hz:
p99 under 2 ms, misses under 0.1 %. This process follows only the plant's
``/diagnostics`` unless ``--watch cmd``. The real-time configuration that meets them on
two cores: ``--cpus 0:1 --cpu-dma-latency 0`` (the path on CPU 0, the bank and weights on
CPU 1, idle CPUs polling; the README's table has the figures with and without).

Usage: ``python scripts/bench_realtime.py [--seconds 60] [--rate 200]
[--executor events|single] [--cpus 0:1] [--cpu-dma-latency 0] [--hops]``
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from rosproc import add_process_options, process_settings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=200.0)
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
    ap.add_argument("--hops", action="store_true",
                    help="trace every node (MMTLA_TRACE_DIR) and print where the latency "
                         "goes, hop by hop, and what caused each missed period")
    ap.add_argument("--trace-dir", default=None, metavar="DIR",
                    help="with --hops: keep the nodes' traces in DIR (default: a temporary "
                         "directory)")
    args = ap.parse_args()
    node_env, settings = process_settings(ap, args)
    if args.executor:
        os.environ["MMTLA_EXECUTOR"] = args.executor
    if args.rt_priority:
        os.environ["MMTLA_RT_PRIORITY"] = str(args.rt_priority)
    from rosproc import scenario_variant
    from test_nodes_lockstep import Loop  # the integration tests' harness

    from mmtla_control.nodes.executors import DEFAULT_EXECUTOR

    steps = int(round(args.seconds * args.rate))
    kind = os.environ.get("MMTLA_EXECUTOR") or DEFAULT_EXECUTOR
    print(f"{os.cpu_count()} cores; five-node TRMS loop (mmtla, N = 4) in real time at "
          f"{args.rate:g} Hz for {args.seconds:g} s ({steps} periods, {kind} executor; the first "
          f"{args.warmup:g} s left out of the statistics"
          + (f"; SCHED_FIFO priority {args.rt_priority}" if args.rt_priority else "")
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
                    node_env=node_env)
        try:
            loop.start()
            deadline = time.monotonic() + args.seconds + 30.0
            while loop.n_cmds < steps - 1 and time.monotonic() < deadline:
                loop.spin_until(steps, timeout=1.0)
            time.sleep(0.5)  # the plant's last tick and its summary line
        finally:
            codes = loop.close()
        log = loop.procs.output("plant")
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
    print(f"latency sample -> command: p50 {float(vals['latency_p50_ms']):.3f} ms, "
          f"p99 {float(vals['latency_p99_ms']):.3f} ms, max {float(vals['latency_max_ms']):.3f}"
          f" ms (target p99 < 2 ms) over {vals['commands_timed']} commands")
    print(f"missed periods: {missed} of {periods} = {100.0 * missed / max(periods, 1):.3f} % "
          f"(target < 0.1 %); " + (f"commands received by the observer {len(loop.cmds)}; "
                                   if args.watch == "cmd" else "")
          + f"exit codes {codes}")
    if args.hops:
        print_hops(traces, 1.0 / args.rate, int(round(args.warmup * args.rate)), missed)
    for name, text in failed_logs.items():
        print(f"--- {name} exited with {codes[name]}; the end of its log:\n{text}")


def print_hops(traces: dict, dt: float, first: int, missed_by_plant: int) -> None:
    from mmtla_control.nodes import trace

    path = trace.critical_path(traces)
    print("where the latency goes (ms, from the nodes' traces):")
    print(f"  {'hop':30s} {'p50':>7s} {'p99':>7s} {'max':>8s}")
    for hop, p50, p99, mx in trace.hop_table(path, first):
        print(f"  {hop:30s} {p50:7.3f} {p99:7.3f} {mx:8.3f}")
    m = trace.attribute_misses(path, dt, first)
    hops = ", ".join(f"{h} {n}" for h, n in m["slow_by_hop"].items() if n)
    print(f"missed periods from the traces: {m['missed']} (the plant counted "
          f"{missed_by_plant}): {m['slow_loop']} with a latency over one period"
          + (f" (longest hop: {hops})" if hops else "")
          + f", {m['late_sample']} answered within a period of a sample that went out late")


if __name__ == "__main__":
    main()
