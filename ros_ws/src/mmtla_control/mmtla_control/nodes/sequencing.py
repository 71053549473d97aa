"""Step sequencing: two message streams of different publishers applied in the lockstep
order A(0), B(0), A(1), B(1), ... whatever their order of arrival. ROS-free.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["RESUME_AFTER", "RESUME_AFTER_B", "StepSequencer"]


#: Later A messages that show the A stream has resumed past a step it will never send
#: (waiting for A(k): one publisher's messages arrive in order), and, waiting for B(k),
#: how many later A messages show that B(k) will not come either (the two streams are
#: different topics, so B(k) may merely be late by a few steps).
RESUME_AFTER = 3
RESUME_AFTER_B = 50


class StepSequencer:
    """Apply two message streams in the lockstep order A(0), B(0), A(1), B(1), ...

    Messages of different publishers can arrive in any order (and a replayed bag
    stamps A(k) and B(k) alike); each one waits here until it is its turn.
    ``on_a(k, payload)`` and ``on_b(k, payload)`` are called in order. With
    ``first=None`` the sequence joins at the step of the first A message (a node
    restarted mid-run: the transient-local history it receives starts wherever the
    publishers' history does); earlier B messages count as stale, and while joining a
    B message that is missing although later ones are there (evicted from the history)
    is skipped and counted in ``skipped``. Such a node also follows a restart of the
    node *upstream*: when A(k) is missing while ``RESUME_AFTER`` later A messages are
    here (the restarted publisher joined its own inputs at a later step, so A(k) will
    never come), the sequence resumes at the earliest of them, the steps between counted
    in ``skipped``; likewise when B(k) is missing while ``RESUME_AFTER_B`` later A
    messages are here. Messages of one publisher arrive in order, so in an undisturbed
    run A(k + 1) is never here before A(k).

    ``max_lag`` > 0 (real time): when B(k) is still missing while A(k + max_lag) is
    already here, the sequence does not wait for it: ``on_b(k, None)`` lets the node
    substitute (hold the last command) and the step is counted in ``skipped``. With
    0 (lockstep) it always waits.
    """

    def __init__(self, on_a: Callable[[int, Any], None], on_b: Callable[[int, Any], None],
                 first: int | None = 0, max_lag: int = 0) -> None:
        self.on_a, self.on_b = on_a, on_b
        self.k = first
        self.phase = "a"
        self.a: dict[int, Any] = {}
        self.b: dict[int, Any] = {}
        self.stale = 0
        self.skipped = 0
        self.rejoins = first is None
        self.max_lag = int(max_lag)

    def _join(self, k: int) -> None:
        """Go on from A(k): earlier B messages are stale."""
        self.k, self.phase = k, "a"
        old = [j for j in self.b if j < k]
        for j in old:
            del self.b[j]
        self.stale += len(old)

    def push_a(self, k: int, payload: Any) -> None:
        if self.k is None:  # join here
            self._join(k)
        if k < self.k or (k == self.k and self.phase == "b"):
            self.stale += 1
            return
        self.a[k] = payload
        self._drain()

    def push_b(self, k: int, payload: Any) -> None:
        if self.k is not None and k < self.k:
            self.stale += 1
            return
        self.b[k] = payload
        if self.k is not None:
            self._drain()

    def _drain(self) -> None:
        while True:
            if self.phase == "a" and self.k in self.a:
                self.on_a(self.k, self.a.pop(self.k))
                self.phase = "b"
            elif self.phase == "b" and self.k in self.b:
                self.on_b(self.k, self.b.pop(self.k))
                self.phase = "a"
                self.k += 1
            elif (self.phase == "b" and self.rejoins and self.b
                  and min(self.b) > self.k and self.k + 1 in self.a):
                self.skipped += 1  # B(k) never comes (evicted history): go on with A(k+1)
                self.phase = "a"
                self.k += 1
            elif (self.rejoins and self.a and min(self.a) > self.k and (
                    (self.phase == "a" and len(self.a) >= RESUME_AFTER)
                    or (self.phase == "b" and self.k not in self.b
                        and len(self.a) >= RESUME_AFTER_B))):
                j = min(self.a)  # the upstream node restarted and resumed at step j
                self.skipped += j - self.k
                self._join(j)
            elif (self.phase == "b" and self.max_lag > 0 and self.k not in self.b
                  and self.k + self.max_lag in self.a):
                self.skipped += 1  # real time: B(k) is too late, hold the last one
                self.on_b(self.k, None)
                self.phase = "a"
                self.k += 1
            else:
                return
