"""A small launch_testing stand-in: start node processes, wait for the graph, stop them.

Every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the test's own
``ROS_DOMAIN_ID``, so DDS traffic stays on loopback and tests do not see each other.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def scenario_variant(base: str, out_dir: str | Path, plant: dict | None = None,
                     **changes) -> Path:
    """A shipped scenario with top-level ``changes`` (and ``plant`` keys) written to
    ``out_dir/<name>.yaml``; a new ``control_period`` also sets the metrics' sampling rate."""
    import yaml

    from mmtla_control.scenario import resolve_scenario

    d = yaml.safe_load(Path(resolve_scenario(base)).read_text())
    d.update(changes)
    d["plant"].update(plant or {})
    if "control_period" in changes:
        d["metrics"]["rate_hz"] = 1.0 / float(changes["control_period"])
    f = Path(out_dir) / f"{d['name']}.yaml"
    f.write_text(yaml.safe_dump(d, sort_keys=False))
    return f


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONUNBUFFERED"] = "1"
    return env


#: The loop's nodes on the sample-to-command path, and those preparing the next step.
PATH_NODES = ("plant", "ekf", "controller")
SECOND_NODES = ("bank", "weights")


def add_process_options(ap) -> None:
    """The benchmarks' options for the node processes' CPU settings (argparse)."""
    ap.add_argument("--cpus", default=None, metavar="PATH:SECOND",
                    help="pin the sample-to-command path (plant, EKF, controller) to the CPUs "
                         "PATH and the bank and weights to SECOND, taskset -c lists (e.g. "
                         "0:1; MMTLA_CPUS per node; no privilege)")
    ap.add_argument("--cpu-dma-latency", type=int, default=None, metavar="US",
                    help="the plant holds a PM QoS request keeping the CPUs out of idle "
                         "states slower to leave than US microseconds (0: poll when idle) "
                         "for the run (MMTLA_CPU_DMA_LATENCY; root)")
    ap.add_argument("--nice-second-level", type=int, default=0, metavar="N",
                    help="run the bank and weights nodes, which prepare the next step off "
                         "the sample-to-command path, at nice N (MMTLA_NICE; no privilege)")


def process_settings(ap, args) -> tuple[dict[str, dict[str, str]], str]:
    """Per-node environment for :func:`add_process_options`'s options, and their
    description for the benchmark's header (``ap.error`` on a bad ``--cpus``)."""
    from mmtla_control.nodes.process import parse_cpus

    env: dict[str, dict[str, str]] = {n: {} for n in PATH_NODES + SECOND_NODES}
    said = []
    if args.nice_second_level:
        for n in SECOND_NODES:
            env[n]["MMTLA_NICE"] = str(args.nice_second_level)
        said.append(f"bank and weights at nice {args.nice_second_level}")
    if args.cpus:
        path_cpus, sep, second_cpus = args.cpus.partition(":")
        try:
            if not sep:
                raise ValueError("expected PATH:SECOND, e.g. 0:1")
            for names, cpus in ((PATH_NODES, path_cpus), (SECOND_NODES, second_cpus)):
                parse_cpus(cpus)
                for n in names:
                    env[n]["MMTLA_CPUS"] = cpus
        except ValueError as exc:
            ap.error(f"--cpus {args.cpus}: {exc}")
        said.append(f"plant, EKF, controller on CPU {path_cpus}, bank and weights on CPU "
                    f"{second_cpus}")
    if args.cpu_dma_latency is not None:
        env["plant"]["MMTLA_CPU_DMA_LATENCY"] = str(args.cpu_dma_latency)
        said.append(f"CPU idle exit latency <= {args.cpu_dma_latency} us")
    return {n: e for n, e in env.items() if e}, "".join("; " + s for s in said)


class NodeProcesses:
    """Start console-script nodes under a namespace; stop them with SIGINT."""

    def __init__(self, domain: int, namespace: str, params: dict[str, str]) -> None:
        self.domain = domain
        self.namespace = namespace
        self.params = params
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, exe: str, extra: dict[str, str] | None = None,
              env: dict[str, str] | None = None) -> None:
        args = [str(BIN / exe), "--ros-args", "-r", f"__ns:={self.namespace}"]
        for k, v in {**self.params, **(extra or {})}.items():
            args += ["-p", f"{k}:={v}"]
        self.procs[name] = subprocess.Popen(args, env={**ros_env(self.domain), **(env or {})},
                                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)

    def dead(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is not None]

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        codes = {}
        deadline = time.monotonic() + timeout
        for n, p in self.procs.items():
            try:
                codes[n] = p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                codes[n] = -9
        return codes

    def output(self, name: str) -> str:
        p = self.procs[name]
        if p.stdout is None:
            return ""
        try:
            return p.stdout.read().decode(errors="replace") if p.poll() is not None else ""
        except ValueError:
            return ""


#: Rows of the fault-injection table printed at the end of the test run (conftest):
#: ``(group, input or fault, outcome, messages lost before the fault point)``.
FAULTS: list[tuple[str, str, str, str]] = []


def record_fault(group: str, what: str, outcome: str, lost: str = "-") -> None:
    FAULTS.append((group, what, outcome, lost))
