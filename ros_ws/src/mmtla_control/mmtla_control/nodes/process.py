"""Process settings of a node for the real-time mode, read from the environment before
``rclpy.init`` so that the DDS threads inherit them: ``MMTLA_RT_PRIORITY``,
``MMTLA_NICE``, ``MMTLA_CPUS``, ``MMTLA_CPU_DMA_LATENCY``. ROS-free.
"""

from __future__ import annotations

import os
import struct
import sys
from collections.abc import Callable

__all__ = ["apply_settings", "hold_cpu_latency", "parse_cpus", "set_cpus", "set_nice",
           "set_rt_priority"]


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
    try:
        fd = os.open(path, os.O_WRONLY)
        os.write(fd, struct.pack("i", us))
    except OSError as exc:
        print(f"MMTLA_CPU_DMA_LATENCY={us}: not available ({exc}); the CPUs may idle "
              "deeply", file=sys.stderr, flush=True)
        return
    _CPU_LATENCY_REQUEST = fd


def apply_settings() -> None:
    """Apply every process setting the environment asks for, in this order (a node calls
    it once, before ``rclpy.init``, so that the DDS threads inherit them)."""
    set_rt_priority()
    set_nice()
    set_cpus()
    hold_cpu_latency()
