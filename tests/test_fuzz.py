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


def test_step_sequencer_rejoins_at_the_first_model_step_and_skips_evicted_commands():
    from mmtla_control.nodes.common import StepSequencer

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
    strict = StepSequencer(lambda k, p: log.append(("A", k)), lambda k, p: log.append(("B", k)))
    strict.push_a(0, None)
    strict.push_b(1, None)
    strict.push_a(1, None)
    assert log[-1] == ("A", 0) and strict.skipped == 0  # lockstep never skips: it waits
