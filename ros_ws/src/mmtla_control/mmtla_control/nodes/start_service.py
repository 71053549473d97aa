"""The client side of the plant's ``start`` service (std_srvs/Trigger), with retry.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from std_srvs.srv import Trigger

__all__ = ["call_start"]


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
