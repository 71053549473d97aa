"""SIGINT and SIGTERM as a clean stop of an orchestrator, never inside a bag write.

Python's SIGINT handler (and a SIGTERM handler that raises) raises ``KeyboardInterrupt``
at whatever bytecode the main thread runs next. Inside rosbags' ``Writer.write`` that
can be after the MCAP writer counted a message in its statistics and message index and
before it wrote the record, so the closed bag's summary names a time range (and an
index entry) that no message has: Foxglove and the ``mcap`` readers then disagree with
the messages. :data:`STOP` holds the interrupt while a write (or the close, or the
clean-up after a stop) runs and raises it right after, so every message is written
whole or not at all; the same for each node process started (a stop inside ``Popen``,
after its fork, would leave a child the clean-up does not know). Python drops a
``KeyboardInterrupt`` raised while a finalizer runs, so loops also call
:meth:`StopSignals.check`.

The node processes use the same handler (``nodes/spin.py``): a signal during start-up
raises ``KeyboardInterrupt``; the spin loop holds the signals for its whole run and
stops between two 0.1 s slices once :attr:`StopSignals.received` names one.

A process that never calls :meth:`StopSignals.install` keeps Python's own handlers; the
holds are then a counter nobody reads.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["STOP", "StopSignals"]


class StopSignals:
    """SIGINT and SIGTERM raise ``KeyboardInterrupt`` in the main thread, except while
    :meth:`holding` (or between :meth:`hold` and :meth:`release`), where they are noted
    and raised at the release."""

    def __init__(self) -> None:
        #: the signals received, in order (SIGTERM gives exit code 143, SIGINT 130)
        self.received: list[int] = []
        #: how many holds are open (the hot path increments it directly)
        self.held = 0
        #: a signal arrived while held: raise it at the last release
        self.pending = False

    def install(self) -> None:
        """Handle SIGINT and SIGTERM in this process (the main thread only: Python runs
        signal handlers there). SIGINT is handled even when the process was started with
        it ignored (as a shell starts a command with ``&`` without job control)."""
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.received.append(signum)
        if self.held:
            self.pending = True
            return
        raise KeyboardInterrupt

    def hold(self) -> None:
        self.held += 1

    def release(self, raise_pending: bool = True) -> None:
        """Close one hold; at the last, raise the signal that arrived meanwhile (unless
        ``raise_pending`` is false: a clean-up already stopping drops it)."""
        self.held -= 1
        if not self.held and self.pending:
            self.pending = False
            if raise_pending:
                raise KeyboardInterrupt

    @contextmanager
    def holding(self, raise_pending: bool = True) -> Iterator[None]:
        """Run the block whole; a stop signal meanwhile is raised after it."""
        self.hold()
        try:
            yield
        finally:
            self.release(raise_pending)

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if a stop signal came and is not held: a loop's
        second chance when the handler's own raise was swallowed (Python prints and
        drops an exception raised while a finalizer, ``__del__`` or a weakref callback,
        runs)."""
        if self.received and not self.held:
            raise KeyboardInterrupt

    @property
    def terminated(self) -> bool:
        """Whether a SIGTERM was received (the exit code is then 143, else 130)."""
        return signal.SIGTERM in self.received


#: the process's stop signals (one per process, as signal handlers are)
STOP = StopSignals()
