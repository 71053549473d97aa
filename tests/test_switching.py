import numpy as np
import pytest

from mmtla_control.core.switching import SwitchingSelector


def test_switches_only_past_the_hysteresis():
    sel = SwitchingSelector(3, 2, kappa=0.5, initial=0)
    E = np.array([[1.0, 0.0], [0.8, 0.0], [2.0, 0.0]])  # J = 1.0, 0.64, 4.0
    assert sel.update(E, 1e-3) == 0  # 1.0 - 0.64 < 0.5: stay
    E[1] = [0.1, 0.0]  # J1 = 0.01: 0.99 >= 0.5: switch
    assert sel.update(E, 1e-3) == 1
    assert sel.switch_count == 1
    E[0] = [0.0, 0.0]  # J0 = 0 beats J1 = 0.01 but by less than kappa
    assert sel.update(E, 1e-3) == 1


def test_narendra_index_integrates_with_forgetting():
    sel = SwitchingSelector(2, 1, kappa=1e-9, index="narendra", alpha=0.0, beta=1.0, lam=2.0)
    E = np.array([[1.0], [0.0]])
    for _ in range(1000):
        sel.update(E, 1e-3)
    # int_0^1 e^{-2(1-s)} ds = (1 - e^{-2}) / 2
    # the update integrates e^{-lam (t - s)} in closed form over each step of constant e,
    # so only the round-off of 1000 steps remains
    assert sel.integral[0] == pytest.approx((1 - np.exp(-2.0)) / 2.0, rel=1e-9)
    assert sel.current == 1


def test_bad_switching_parameters_rejected():
    with pytest.raises(ValueError, match="kappa"):
        SwitchingSelector(2, 1, kappa=0.0)
    with pytest.raises(ValueError, match="unknown switching index"):
        SwitchingSelector(2, 1, kappa=1.0, index="best")
    with pytest.raises(ValueError, match="positive definite"):
        SwitchingSelector(2, 2, kappa=1.0, G=[[1.0, 0.0], [0.0, -1.0]])
