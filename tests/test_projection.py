import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mmtla_control.core.projection import check_box, project_box, project_rate, project_simplex

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@given(arrays(float, st.integers(1, 12), elements=finite))
def test_simplex_projection_lands_on_simplex_and_is_idempotent(v):
    w = project_simplex(v)
    assert np.all(w >= 0.0)
    assert abs(w.sum() - 1.0) < 1e-9
    np.testing.assert_allclose(project_simplex(w), w, atol=1e-12)


@given(arrays(float, 6, elements=finite), arrays(float, 6, elements=finite))
def test_simplex_projection_is_non_expansive(a, b):
    pa, pb = project_simplex(a), project_simplex(b)
    assert np.linalg.norm(pa - pb) <= np.linalg.norm(a - b) + 1e-9


def test_simplex_projection_matches_brute_force_nearest_point():
    rng = np.random.default_rng(3)
    from scipy.optimize import minimize

    for _ in range(20):
        v = rng.normal(size=4) * 2
        res = minimize(lambda w: np.sum((w - v) ** 2), np.full(4, 0.25), method="SLSQP",
                       bounds=[(0, 1)] * 4,
                       constraints=[{"type": "eq", "fun": lambda w: w.sum() - 1}],
                       options={"ftol": 1e-14})
        # the brute force is SLSQP, accurate to its stopping tolerance (ftol 1e-14 on the
        # squared distance: about 1e-7 on w), not to round-off; the sort algorithm is exact
        np.testing.assert_allclose(project_simplex(v), res.x, atol=1e-6)


def test_simplex_projection_rejects_nan():
    with pytest.raises(ValueError, match="non-finite"):
        project_simplex([0.5, np.nan])


@settings(max_examples=200)
@given(arrays(float, (5, 3), elements=finite), arrays(float, (5, 3), elements=finite))
def test_box_projection_idempotent_non_expansive_inside(a, b):
    lo, hi = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 5.0, 2.5])
    pa, pb = project_box(a, lo, hi), project_box(b, lo, hi)
    assert np.all((pa >= lo) & (pa <= hi))
    np.testing.assert_array_equal(project_box(pa, lo, hi), pa)
    assert np.all(np.linalg.norm(pa - pb, axis=1) <= np.linalg.norm(a - b, axis=1) + 1e-12)


def test_rate_projection_zeroes_only_outward_components_on_the_boundary():
    lo, hi = np.array([0.0, 0.0]), np.array([1.0, 1.0])
    th = np.array([[0.0, 0.5], [1.0, 1.0], [0.5, 0.5]])
    d = np.array([[-1.0, -1.0], [1.0, -2.0], [3.0, -3.0]])
    out = project_rate(th, d, lo, hi)
    np.testing.assert_array_equal(out, [[0.0, -1.0], [0.0, -2.0], [3.0, -3.0]])


def test_check_box_reports_inverted_bounds():
    with pytest.raises(ValueError, match="inverted at index 1"):
        check_box([0.0, 2.0], [1.0, 1.0])
