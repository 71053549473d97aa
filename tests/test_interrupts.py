"""The orchestrator's stop signals (``tools/interrupts.py``), in this process: held over
a critical section and raised after it, and noted when Python swallows the raise."""

import os
import signal
import sys

import pytest

from mmtla_control.tools.interrupts import StopSignals


@pytest.fixture
def stop():
    """A fresh :class:`StopSignals` installed here; pytest's handlers restored after."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    s = StopSignals()
    s.install()
    try:
        yield s
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def test_a_signal_outside_a_hold_raises_at_once(stop):
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        sum(range(10))
    assert stop.received == [signal.SIGINT] and not stop.terminated


def test_a_signal_inside_nested_holds_is_raised_at_the_last_release(stop):
    done = []
    with pytest.raises(KeyboardInterrupt):
        with stop.holding():
            with stop.holding():
                os.kill(os.getpid(), signal.SIGTERM)
                done.append("inner")
            done.append("outer")  # the inner release does not raise: still held
    assert done == ["inner", "outer"]
    assert stop.terminated and stop.held == 0 and not stop.pending


def test_a_clean_up_hold_drops_the_signal_but_check_still_sees_it(stop):
    with stop.holding(raise_pending=False):
        os.kill(os.getpid(), signal.SIGTERM)
        sum(range(10))
    assert stop.held == 0 and not stop.pending and stop.received == [signal.SIGTERM]
    with pytest.raises(KeyboardInterrupt):
        stop.check()


def test_a_raise_python_swallowed_in_a_finalizer_is_caught_by_check(stop, monkeypatch):
    """A signal handled while a ``__del__`` runs: Python prints the KeyboardInterrupt as
    "Exception ignored" and drops it; the loop's :meth:`check` raises it again."""
    class Finalized:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            sum(range(10))  # the handler runs here

    swallowed = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: swallowed.append(u.exc_type))
    Finalized()
    assert stop.received == [signal.SIGTERM]  # handled, and its raise swallowed
    assert swallowed == [KeyboardInterrupt]
    with pytest.raises(KeyboardInterrupt):
        stop.check()


def test_check_does_nothing_without_a_signal_or_while_held(stop):
    stop.check()
    with stop.holding():
        os.kill(os.getpid(), signal.SIGTERM)
        sum(range(10))
        stop.check()  # held: the release raises it, not check
        stop.pending = False  # (taken back: this test is about check alone)
    stop.received.clear()
    stop.check()
