"""Parameter service calls with deadlines: the orchestrator's and ``mmtla-tune``'s.

Over the standard parameter services of a node (``rclpy.parameter_client``):

- :func:`ask` for queries (list, describe, get), asked again until answered;
- :func:`wait` for a call that must be sent once (set), its future waited for.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

__all__ = ["ask", "wait"]


def ask(spin: Callable[[], Any], client: Any, call: Callable[[Any], Any], what: str,
        timeout: float, resend: float = 2.0,
        error: type[Exception] = TimeoutError) -> Any:
    """The answer to a parameter query (``call(client)`` returns its future), asked once
    ``client``'s services have matched and asked again every ``resend`` s without one.

    Only for queries (list, describe, get): asking twice changes nothing. A request sent
    before the service has matched is dropped, and one sent just after can be answered
    into a reply channel that has not matched yet (ros2/rclpy#1181), so neither a fresh
    client nor a single request can be trusted to get an answer. Raises ``error``,
    naming ``what``, after ``timeout`` s.
    """
    deadline = time.monotonic() + timeout
    while not client.services_are_ready():
        if time.monotonic() > deadline:
            raise error(f"{what}: its parameter services were not found within "
                        f"{timeout:g} s")
        spin()
    futs = [call(client)]
    asked = time.monotonic()
    while True:
        for fut in futs:
            if fut.done():
                return fut.result()
        now = time.monotonic()
        if now > deadline:
            raise error(f"{what}: no answer within {timeout:g} s ({len(futs)} request(s))")
        if now - asked > resend:
            futs.append(call(client))
            asked = now
        spin()


def wait(spin: Callable[[], Any], fut: Any, what: str, timeout: float,
         error: type[Exception] = TimeoutError) -> Any:
    """The result of ``fut`` (a call sent once, such as a set), spinning until it is done;
    ``error`` naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not fut.done():
        spin()
        if time.monotonic() > deadline:
            raise error(f"{what}: no answer within {timeout:g} s")
    return fut.result()
