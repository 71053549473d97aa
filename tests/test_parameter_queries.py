"""The orchestrator's parameter queries get their answer although a request can be lost.

A request sent before a node's parameter services have matched is dropped, and one sent
just after can be answered into a reply channel not yet matched (ros2/rclpy#1181): in CI
the run's closing dump of the tuned parameters once waited 10 s for an answer that never
came. ``experiment._ask`` waits for the services, then asks again until one answer comes.
A set is sent once and only waited for (``experiment._wait``), also with a deadline.
"""

from __future__ import annotations

import re
import time

import pytest

from mmtla_control.tools.experiment import ExperimentError, _ask, _wait
from mmtla_control.tools.tune import _Client as TuneClient


class _Future:
    def __init__(self) -> None:
        self.value = None

    def done(self) -> bool:
        return self.value is not None

    def result(self):
        return self.value


class _Client:
    """Services found after ``match_after`` spins; the answers to the first ``lose``
    requests never come, the others on the spin after the request."""

    def __init__(self, match_after: int, lose: int) -> None:
        self.spins, self.match_after, self.lose = 0, match_after, lose
        self.sent: list[_Future] = []
        self.sent_at_spin: list[int] = []

    def services_are_ready(self) -> bool:
        return self.spins >= self.match_after

    def spin(self) -> None:
        self.spins += 1
        for i, f in enumerate(self.sent):
            if i >= self.lose and f.value is None:
                f.value = f"answer {i}"
        time.sleep(0.001)

    def query(self) -> _Future:
        assert self.services_are_ready(), "a request sent before the services matched"
        self.sent.append(_Future())
        self.sent_at_spin.append(self.spins)
        return self.sent[-1]


def test_waits_for_the_services_then_asks_once_when_answered():
    c = _Client(match_after=20, lose=0)
    assert _ask(c.spin, c, lambda cl: cl.query(), "/ns/bank") == "answer 0"
    assert c.sent_at_spin == [20]


def test_asks_again_until_an_answer_comes():
    c = _Client(match_after=0, lose=2)
    got = _ask(c.spin, c, lambda cl: cl.query(), "/ns/bank", timeout=10.0, resend=0.05)
    assert got == "answer 2" and len(c.sent) == 3


@pytest.mark.parametrize(("match_after", "lose", "says"), [
    (10**9, 0, "its parameter services were not found within 0.3 s"),
    (0, 10**9, "no answer within 0.3 s"),
])
def test_gives_up_naming_the_node(match_after, lose, says):
    c = _Client(match_after, lose)
    with pytest.raises(ExperimentError, match="/ns/bank: " + says):
        _ask(c.spin, c, lambda cl: cl.query(), "/ns/bank", timeout=0.3, resend=0.1)
    if match_after == 0:
        assert len(c.sent) >= 2  # it did ask again before giving up


def test_a_set_is_waited_for_and_never_sent_again():
    c = _Client(match_after=0, lose=0)
    fut = c.query()
    assert _wait(c.spin, fut, "live change controller.gains_yaw") == "answer 0"
    assert len(c.sent) == 1
    lost = _Client(match_after=0, lose=1)
    with pytest.raises(ExperimentError,
                       match=re.escape("live change controller.gains_yaw: no answer within 0.2 s")):
        _wait(lost.spin, lost.query(), "live change controller.gains_yaw", timeout=0.2)
    assert len(lost.sent) == 1


def test_mmtla_tune_asks_and_waits_the_same_way():
    """``mmtla-tune`` queries through the same resend loop (its errors: TimeoutError, exit 3)."""
    c = _Client(match_after=0, lose=2)
    tc = TuneClient(c, c.spin, "/ns/bank", 10.0)
    assert tc.ask(lambda cl: cl.query()) == "answer 2"  # resent every 2 s: about 4 s
    tc.timeout = 0.3
    lost = _Client(match_after=0, lose=1)
    with pytest.raises(TimeoutError, match=re.escape("/ns/bank: no answer within 0.3 s")):
        tc.wait(lost.query())
