"""The machine's own floor: one Python thread (a process of its own, no ROS) sleeping to a
grid, as the real-time plant's timer does, measured at the same time as the loop.

Its wake-up lateness (how long after each grid point it ran) and the grid points it woke
a period or more late for (each a period it would have missed) are what the host gives
a Python process at that moment; the benchmark and the recovery test compare the loop
with them.
"""

from __future__ import annotations

import json
import subprocess
import sys

__all__ = ["REFERENCE", "read_reference", "start_reference"]

#: argv: period, seconds. Prints one JSON line: periods, missed, wake-up percentiles
#: (ms), and ``gaps``: ``[monotonic time, lateness s]`` of each wake-up a period or more
#: late (the first 10000).
REFERENCE = r"""
import json, sys, time
dt, seconds = float(sys.argv[1]), float(sys.argv[2])
late, gaps, missed, j = [], [], 0, 0
t0 = time.monotonic() + dt
n = int(round(seconds / dt))
while j < n:
    target = t0 + j * dt
    now = time.monotonic()
    if target > now:
        time.sleep(target - now)
        now = time.monotonic()
    lag = now - target
    late.append(lag)
    gone = int(lag / dt)  # grid points passed before it woke: each a missed period
    if gone and len(gaps) < 10000:
        gaps.append([now, lag])
    missed += gone
    j += gone + 1
late.sort()
pick = lambda q: 1e3 * late[min(len(late) - 1, int(q * len(late)))]
print(json.dumps({"periods": j, "missed": missed, "wake_p50_ms": pick(0.5),
                  "wake_p99_ms": pick(0.99), "wake_max_ms": 1e3 * late[-1],
                  "gaps": gaps}))
"""


def start_reference(dt: float, seconds: float) -> subprocess.Popen:
    """The reference thread, sleeping to a ``dt`` grid for ``seconds`` from now."""
    return subprocess.Popen([sys.executable, "-c", REFERENCE, str(dt), str(seconds)],
                            stdout=subprocess.PIPE, text=True)


def read_reference(p: subprocess.Popen, timeout: float = 120.0) -> dict:
    """Its figures, once it has run its time."""
    out, _ = p.communicate(timeout=timeout)
    return json.loads(out)
