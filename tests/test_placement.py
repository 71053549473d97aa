import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmtla_control.core import placement as pl

LO, HI = np.array([0.5, -0.5, 2.0]), np.array([3.5, 1.5, 2.5])


def test_vertices_and_grid():
    V = pl.box_vertices(LO, HI)
    assert V.shape == (8, 3)
    assert {tuple(v) for v in V} == {(a, b, c) for a in (0.5, 3.5) for b in (-0.5, 1.5)
                                     for c in (2.0, 2.5)}
    G = pl.grid(LO, HI, [3, 2, 1])
    assert G.shape == (6, 3)
    np.testing.assert_allclose(sorted(set(G[:, 0])), [0.5, 2.0, 3.5])


def test_qmc_design_is_seeded_and_inside():
    a = pl.low_discrepancy(LO, HI, 16, "sobol", seed=4)
    b = pl.low_discrepancy(LO, HI, 16, "sobol", seed=4)
    np.testing.assert_array_equal(a, b)
    assert np.all((a >= LO) & (a <= HI))
    h = pl.low_discrepancy(LO, HI, 10, "halton", seed=1)
    assert h.shape == (10, 3)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 6))
def test_enclosing_simplex_contains_random_box_points(seed, p):
    rng = np.random.default_rng(seed)
    lo = rng.normal(size=p)
    hi = lo + rng.uniform(0.1, 3.0, size=p)
    S = pl.enclosing_simplex(lo, hi)
    assert S.shape == (p + 1, p)
    for _ in range(5):
        x = rng.uniform(lo, hi)
        assert pl.hull_distance(x, S).inside
    assert pl.hull_distance(hi, S).inside  # the far corner too


def test_hull_distance_of_an_outside_point():
    square = pl.box_vertices([0.0, 0.0], [1.0, 1.0])
    d = pl.hull_distance([2.0, 0.5], square)
    assert not d.inside
    # the distance comes from an SLSQP solve (placement.hull_distance), accurate to its
    # stopping tolerance rather than to round-off
    assert d.distance == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(d.nearest, [1.0, 0.5], atol=1e-6)
    assert pl.hull_distance([0.3, 0.9], square).distance == 0.0


def test_explicit_placement_validated():
    with pytest.raises(ValueError, match="outside the box"):
        pl.explicit([[0.0, 0.0, 2.1]], LO, HI)
    with pytest.raises(ValueError, match="2 parameters"):
        pl.explicit([[1.0, 1.0]], LO, HI)
