"""Reference settings: validation with the field named, the field table, round trip."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mmtla_control.core.reference import (
    REFERENCE_TYPES,
    ReferenceSpecError,
    make_reference,
    reference_fields,
    reference_spec,
)


@pytest.mark.parametrize("spec,field,why", [
    ({"type": "square", "amp": 0.3, "period": 0.0}, "period", "> 0"),
    ({"type": "square", "amp": 0.3, "period": 50.0, "omega": -1.0}, "omega", "> 0"),
    ({"type": "sine", "amp": 0.2}, "omega", "missing"),
    ({"type": "step", "value": math.nan}, "value", "finite"),
    ({"type": "step", "value": math.inf}, "value", "finite"),
    ({"type": "step", "value": 1.0, "slope": 2.0}, "slope", "unknown"),
    ({"type": "step", "value": True}, "value", "number"),
    ({"type": "step", "value": "0.5"}, "value", "number"),
    ({"type": "spline"}, None, "unknown reference type"),
])
def test_an_invalid_reference_is_refused_naming_the_field(spec, field, why):
    with pytest.raises(ReferenceSpecError, match=why) as exc:
        make_reference(spec)
    assert exc.value.field == field
    assert isinstance(exc.value, ValueError)  # callers that catch ValueError still do


def test_the_field_table_gives_defaults_and_required_fields():
    assert reference_fields("square") == {"amp": None, "period": None, "omega": 2.0,
                                          "offset": 0.0}
    assert reference_fields("step") == {"value": None, "t0": 0.0, "initial": 0.0}
    with pytest.raises(ValueError, match="unknown reference type"):
        reference_fields("ramp")


finite = st.floats(-10.0, 10.0, allow_nan=False)
positive = st.floats(0.5, 100.0)


@given(kind=st.sampled_from(sorted(REFERENCE_TYPES)), a=finite, b=positive, c=positive,
       d=finite)
def test_spec_round_trip_and_derivatives_are_finite(kind, a, b, c, d):
    values = dict(zip(reference_fields(kind), (a, b, c, d)))
    ref = make_reference({"type": kind, **values})
    assert make_reference(reference_spec(ref)) == ref
    t = np.linspace(0.0, 20.0, 41)
    assert np.all(np.isfinite(ref.derivatives(t, 3)))
