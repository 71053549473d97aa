#!/usr/bin/env python3
"""Soak benchmark: a long lockstep TRMS run over the five node processes; prints figures.

Runs ``--sim-seconds`` of simulated time (default 3600 s = 3.6 million 1 ms steps) and
every ``--every`` steps prints the loop rate of the last interval and the resident
memory (VmRSS) of each node, then the start / end figures and the growth. The pass
criterion printed at the end: resident memory of every node grows by less than
``--rss-bound`` MB from the first sample to the last, and the rate of the last
interval is at least half that of the first.

Usage: ``python scripts/bench_soak.py [--sim-seconds 3600] [--every 30000]
[--control-period 0.001] [--rt-priority 10]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sim-seconds", type=float, default=3600.0)
    ap.add_argument("--every", type=int, default=30000, help="steps between samples")
    ap.add_argument("--rss-bound", type=float, default=20.0, help="allowed growth (MB)")
    ap.add_argument("--control-period", type=float, default=1e-3,
                    help="control period of the run (s); the TRMS step scenario otherwise")
    ap.add_argument("--rt-priority", type=int, default=0,
                    help="run the node processes under SCHED_FIFO at this priority (root)")
    args = ap.parse_args()
    if args.rt_priority:
        os.environ["MMTLA_RT_PRIORITY"] = str(args.rt_priority)
        # this process counts the commands: at normal priority it would starve behind the
        # SCHED_FIFO nodes and sample late
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
    import tempfile

    from rosproc import scenario_variant
    from test_nodes_lockstep import Loop  # the integration tests' harness

    from mmtla_control.nodes.executors import DEFAULT_EXECUTOR

    tmp = tempfile.TemporaryDirectory()
    scn = scenario_variant("trms_step", tmp.name, name="trms_step_soak",
                           horizon=float(args.sim_seconds),
                           control_period=float(args.control_period))
    steps = int(round(args.sim_seconds / args.control_period))
    kind = os.environ.get("MMTLA_EXECUTOR") or DEFAULT_EXECUTOR
    print(f"{os.cpu_count()} cores; soak: {steps} lockstep steps ({args.sim_seconds:g} s "
          f"simulated at {args.control_period * 1e3:g} ms) of the five-node TRMS loop, "
          f"mmtla N = 4, {kind} executor"
          + (f", SCHED_FIFO priority {args.rt_priority}" if args.rt_priority else ""))
    loop = Loop("mmtla", steps, 90 + os.getpid() % 40, scenario=str(scn))
    loop.store = False  # count the commands only: the harness stays flat too
    samples = []
    try:
        loop.start()
        names = list(loop.procs.procs)
        t0 = time.perf_counter()
        last_t, last_n = t0, loop.n_cmds
        print(f"{'steps':>9s} {'wall s':>8s} {'steps/s':>8s} " +
              " ".join(f"{n + ' MB':>12s}" for n in names))
        target = args.every
        while target <= steps:
            loop.spin_until(target, timeout=3600)
            now, n = time.perf_counter(), loop.n_cmds
            rate = (n - last_n) / (now - last_t)
            mem = {nm: rss_mb(p.pid) for nm, p in loop.procs.procs.items()}
            samples.append((n, now - t0, rate, mem))
            print(f"{n:9d} {now - t0:8.1f} {rate:8.0f} " +
                  " ".join(f"{mem[nm]:12.1f}" for nm in names), flush=True)
            last_t, last_n = now, n
            target += args.every
    finally:
        codes = loop.close()
    if len(samples) < 2:
        sys.exit("too short for a soak figure: raise --sim-seconds or lower --every")
    first, last = samples[0], samples[-1]
    growth = {nm: last[3][nm] - first[3][nm] for nm in first[3]}
    print("resident memory first -> last sample (MB): " +
          ", ".join(f"{nm} {first[3][nm]:.1f} -> {last[3][nm]:.1f} ({growth[nm]:+.1f})"
                    for nm in growth))
    print(f"loop rate first / last interval: {first[2]:.0f} / {last[2]:.0f} steps/s; "
          f"exit codes {codes}")
    ok = all(g < args.rss_bound for g in growth.values()) and last[2] >= 0.5 * first[2]
    print(f"soak {'PASSED' if ok else 'FAILED'}: memory growth < {args.rss_bound:g} MB per "
          "node and the rate held at least half its first value")


if __name__ == "__main__":
    main()
