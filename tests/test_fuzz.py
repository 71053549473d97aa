"""Property / fuzz tests: converters and validators on random malformed input.

Never an unhandled exception (only the documented error types), never a NaN out.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("std_msgs")

from mmtla_control import messages as msgs
from mmtla_control.core.lyapunov import check_pd, hurwitz_poly_check, lyapunov_P
from mmtla_control.core.projection import check_box
from mmtla_control.core.weights import SecondLevelWeights

anyfloat = st.floats(allow_nan=True, allow_infinity=True, width=64)
labels = st.sampled_from(["step", "u", "saturated", "xhat", "bogus", ""])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(labels, st.integers(0, 4)), max_size=4),
       st.lists(anyfloat, max_size=12))
def test_unpack_rejects_or_returns_finite_arrays(dims, data):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label=lab, size=n, stride=n) for lab, n in dims]
    m.data = data
    try:
        out = msgs.unpack(m, [("step", 1), ("u", 2), ("saturated", 1)])
    except msgs.MessageError:
        return
    for v in out.values():
        assert np.all(np.isfinite(v))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(["pitch", "yaw", "roll", ""]), max_size=4),
       st.lists(anyfloat, max_size=4))
def test_joint_positions_rejects_or_returns_finite(names, pos):
    from sensor_msgs.msg import JointState

    m = JointState()
    m.name = names
    m.position = pos
    try:
        y = msgs.joint_positions(m, ("pitch", "yaw"))
    except msgs.MessageError:
        return
    assert y.shape == (2,) and np.all(np.isfinite(y))


@settings(max_examples=300, deadline=None)
@given(st.lists(anyfloat, min_size=0, max_size=5))
def test_gain_validator_only_raises_value_error(c):
    try:
        hurwitz_poly_check(c)
    except ValueError:
        return
    # accepted gains are finite and really Hurwitz
    assert all(math.isfinite(v) for v in c)
    assert np.all(np.roots(np.concatenate([[1.0], np.asarray(c)[::-1]])).real < 0)


@settings(max_examples=200, deadline=None)
@given(st.lists(anyfloat, min_size=1, max_size=4), st.lists(anyfloat, min_size=1, max_size=4))
def test_box_validator_only_raises_value_error(lo, hi):
    try:
        a, b = check_box(lo, hi)
    except ValueError:
        return
    assert np.all(np.isfinite(a)) and np.all(a <= b)


@settings(max_examples=200, deadline=None)
@given(st.lists(anyfloat, min_size=4, max_size=4))
def test_covariance_and_observer_validators_only_raise_value_error(v):
    M = np.asarray(v).reshape(2, 2)
    for f in (lambda: check_pd(M, "Q"), lambda: lyapunov_P(M)):
        try:
            out = f()
        except ValueError:
            continue
        assert np.all(np.isfinite(out))


@settings(max_examples=200, deadline=None)
@given(st.integers(-2, 6), anyfloat, st.one_of(st.none(), st.lists(anyfloat, max_size=6)))
def test_weight_settings_only_raise_value_error(N, gamma, w0):
    try:
        w = SecondLevelWeights(N, gamma, w0)
    except ValueError:
        return
    assert np.all(np.isfinite(w.w)) and abs(w.w.sum() - 1.0) < 1e-9


def test_step_sequencer_rejoins_skips_evicted_commands_and_follows_an_upstream_restart():
    from mmtla_control.nodes.sequencing import StepSequencer

    log = []
    seq = StepSequencer(lambda k, p: log.append(("a", k)), lambda k, p: log.append(("b", k)),
                        first=None)
    seq.push_b(3, None)  # older than where it will join: stale
    seq.push_a(5, None)  # joins at 5
    seq.push_b(6, None)  # B(5) was evicted from the history
    seq.push_a(6, None)
    seq.push_a(7, None)
    seq.push_b(7, None)
    assert log == [("a", 5), ("a", 6), ("b", 6), ("a", 7), ("b", 7)]
    assert (seq.stale, seq.skipped, seq.k) == (1, 1, 8)
    # the upstream node restarts and resumes at step 20: A(8..19) never come
    for k in (20, 21):
        seq.push_a(k, None)
        seq.push_b(k, None)
    assert log[-1] == ("b", 7) and seq.k == 8  # two later ones: still waiting for A(8)
    seq.push_a(22, None)  # a third: the stream has resumed at 20
    assert log[-5:] == [("a", 20), ("b", 20), ("a", 21), ("b", 21), ("a", 22)]
    assert (seq.skipped, seq.k) == (1 + 12, 22)
    # waiting for B(22) while the stream resumes at 40: only after 50 later A messages
    for k in range(40, 89):
        seq.push_a(k, None)
    assert seq.k == 22 and log[-1] == ("a", 22)
    seq.push_a(89, None)
    assert log[-1] == ("a", 40) and seq.k == 40 and seq.skipped == 13 + 18
    strict = StepSequencer(lambda k, p: log.append(("A", k)), lambda k, p: log.append(("B", k)))
    strict.push_a(0, None)
    strict.push_b(1, None)
    strict.push_a(1, None)
    assert log[-1] == ("A", 0) and strict.skipped == 0  # lockstep never skips: it waits
    for k in (5, 6, 7):
        strict.push_a(k, None)
    assert log[-1] == ("A", 0) and strict.skipped == 0  # not even when A resumes later
