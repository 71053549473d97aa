import numpy as np
import pytest

from mmtla_control.core.lyapunov import companion, hurwitz_poly_check, is_hurwitz, lyapunov_P


def test_lyapunov_solution_satisfies_its_equation():
    rng = np.random.default_rng(0)
    for n in (1, 3, 6):
        M = rng.normal(size=(n, n))
        A = M - (np.max(np.linalg.eigvals(M).real) + 1.0) * np.eye(n)
        Q = np.eye(n) + 0.1 * np.ones((n, n))
        P = lyapunov_P(A, Q)
        np.testing.assert_allclose(A.T @ P + P @ A, -Q, atol=1e-10)
        assert np.all(np.linalg.eigvalsh(P) > 0)
        np.testing.assert_allclose(P, P.T)


def test_diagonal_closed_form():
    P = lyapunov_P(np.diag([-3.0, -8.0, -3.0]))
    np.testing.assert_allclose(P, np.diag([1 / 6, 1 / 16, 1 / 6]), rtol=1e-12)


def test_non_hurwitz_observer_rejected():
    with pytest.raises(ValueError, match="not Hurwitz"):
        lyapunov_P(np.diag([-1.0, 0.5]))


def test_virtual_input_gains_checked_hurwitz():
    hurwitz_poly_check([125.0, 75.0, 15.0])
    with pytest.raises(ValueError, match="not Hurwitz"):
        hurwitz_poly_check([1.0, -1.0])
    # c = [c1, c2]: s^2 + c2 s + c1 -> companion has eigenvalues = roots.
    assert is_hurwitz(companion([3.0, 1.0]))
    assert not is_hurwitz(companion([-3.0, 1.0]))
