"""Step sequencing: two message streams of different publishers applied in the lockstep
order A(0), B(0), A(1), B(1), ... whatever their order of arrival (:class:`StepSequencer`),
or, in real time, newest sample first (:class:`LatestSequencer`). ROS-free.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["RESUME_AFTER", "RESUME_AFTER_B", "LatestSequencer", "StepSequencer"]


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


class LatestSequencer:
    """Real time: the newest A wins; the steps it skipped are advanced over, never waited for.

    The same two streams as :class:`StepSequencer` (A(k): the sample or estimate of step
    k; B(k): the command of step k, which advances the node from step k to k + 1), but a
    node that falls behind does not work through a backlog. The state is a step ``k``
    and a phase: ``"a"`` waiting for A(k), ``"b"`` having applied A(k), waiting for B(k).

    * A(j) newer than the current step: the node first advances over the steps k ..
      j - 1 with ``on_b(i, payload, final)``, each with its own B(i) if that arrived,
      else the newest command known (held, as the plant holds it), then applies A(j).
      Every step whose A never came counts in ``skipped`` (the samples predicted over),
      every advance with a held command in ``held``; ``final`` is True on the last
      advance of a catch-up only (a node publishes then, not for every step).
    * B(k) in phase ``"b"``: applied at once, ``final`` True. B of a step already
      advanced over comes too late (``late``; it is still the newest command known if
      none newer came). B of a step ahead of the node waits for its A (bounded:
      only B of the steps k .. k + ``keep`` - 1 are kept).
    * A older than the current step, or A(k) again: ``stale``.

    ``on_a(k, payload)`` and ``on_b(k, payload, final)``; ``payload`` of ``on_b`` is
    None only before any command has come (the node applies its zero command).
    """

    def __init__(self, on_a: Callable[[int, Any], None],
                 on_b: Callable[[int, Any, bool], None], keep: int = 8) -> None:
        self.on_a, self.on_b = on_a, on_b
        self.k: int | None = None  # joins at the first A
        self.phase = "a"
        self.b: dict[int, Any] = {}
        self.keep = int(keep)
        self.newest_b: tuple[int, Any] | None = None  # (step, payload): held command
        self.stale = 0
        self.skipped = 0
        self.held = 0
        self.late = 0

    def _advance_to(self, j: int) -> None:
        """Advance over the steps k .. j - 1 (without their A where it never came)."""
        assert self.k is not None
        while self.k < j:
            if self.phase == "a":
                self.skipped += 1  # A(k) never came: advanced over without it
            u = self.b.pop(self.k, None)
            if u is None:
                self.held += 1
                u = None if self.newest_b is None else self.newest_b[1]
            self.on_b(self.k, u, self.k == j - 1)
            self.k += 1
            self.phase = "a"
        for i in [i for i in self.b if i < j]:
            del self.b[i]

    def push_a(self, k: int, payload: Any) -> None:
        if self.k is None:
            self.k = k
        if k < self.k or (k == self.k and self.phase == "b"):
            self.stale += 1
            return
        self._advance_to(k)
        self.on_a(k, payload)
        self.phase = "b"
        if k in self.b:  # its command came first
            self._apply_b(self.b.pop(k))

    def push_b(self, k: int, payload: Any) -> None:
        if self.newest_b is None or k > self.newest_b[0]:
            self.newest_b = (k, payload)
        if self.k is None or k > self.k or (k == self.k and self.phase == "a"):
            if self.k is None or k < self.k + self.keep:
                self.b[k] = payload
                for i in sorted(self.b)[:-self.keep]:
                    del self.b[i]
            return
        if k < self.k:
            self.late += 1
            return
        self._apply_b(payload)

    def _apply_b(self, payload: Any) -> None:
        assert self.k is not None
        self.on_b(self.k, payload, True)
        self.k += 1
        self.phase = "a"
