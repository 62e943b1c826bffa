"""Controllers (docs/design.md §12, paper eq. 11)."""

from __future__ import annotations

import numpy as np
import pytest

from softbot_cli.config import from_dict
from softbot_cli.control.pi import OpenLoop, PIController, PIGains
from softbot_cli.errors import UserError

Y_D = np.array([10.0, -5.0, 55.0])
OFFSET = np.array([1.5, -2.0, 0.7])  # the plant lands this far short of y_u


def run_toy_plant(ctrl, steps, offset=OFFSET, y_d=Y_D, saturated=lambda k: False):
    """Quasi-static plant with one step of delay: y_m,k = y_u,k−1 − offset."""
    y_m = y_d - offset  # plant output before the first command
    errors = []
    for k in range(steps):
        y_u = ctrl.update(y_d, y_m, saturated(k))
        y_m = y_u - offset
        errors.append(np.linalg.norm(y_d - y_m))
    return np.array(errors)


def test_open_loop_returns_desired():
    ol = OpenLoop()
    np.testing.assert_array_equal(ol.update(Y_D, Y_D + 3.0, True), Y_D)
    np.testing.assert_array_equal(ol.update(Y_D, None), Y_D)
    assert ol.state.last_error == (-3.0, -3.0, -3.0)
    assert ol.state.correction == (0.0, 0.0, 0.0)
    # open loop leaves a constant plant offset uncorrected
    assert run_toy_plant(OpenLoop(), 30)[-1] == pytest.approx(np.linalg.norm(OFFSET))


def test_pi_equation_11_one_step():
    g = PIGains(kp=(0.5, 1.0, 0.0), ki=(2.0, 0.0, 1.0))
    pi = PIController(g, dt=0.1)
    y_m = Y_D - np.array([1.0, 2.0, 3.0])
    y_u = pi.update(Y_D, y_m)
    e = Y_D - y_m
    np.testing.assert_allclose(y_u, Y_D + np.array(g.kp) * e + np.array(g.ki) * e * 0.1)
    np.testing.assert_allclose(pi.state.integral, e * 0.1)
    np.testing.assert_allclose(pi.state.last_error, e)


def test_pi_removes_constant_offset():
    errs = run_toy_plant(PIController(PIGains(), dt=0.1), 80)
    assert errs[0] == pytest.approx(0.3 * np.linalg.norm(OFFSET))  # 1 − K_p − K_i dt left after one step
    assert errs[-1] < 1e-3
    assert errs[40] < errs[10] < errs[0]


def test_proportional_alone_leaves_offset():
    errs = run_toy_plant(PIController(PIGains(ki=(0.0, 0.0, 0.0)), dt=0.1), 80)
    # P only: steady-state error = offset / (1 + kp)
    assert errs[-1] == pytest.approx(np.linalg.norm(OFFSET) / 1.5, rel=1e-6)


def test_anti_windup_integral_stays_bounded_while_saturated():
    pi = PIController(PIGains(), dt=0.1)
    pi.update(Y_D, Y_D - 1.0)  # one unsaturated step: integral 0.1 per axis
    i0 = np.array(pi.state.integral)
    for _ in range(200):  # the robot is stuck 20 mm short and the QP reports saturation
        pi.update(Y_D, Y_D - 20.0, saturated=True)
    np.testing.assert_allclose(pi.state.integral, i0)  # did not grow
    # unwinding is allowed while saturated
    pi.update(Y_D, Y_D + 0.5, saturated=True)
    assert np.all(np.abs(pi.state.integral) < np.abs(i0))
    # and never through zero in one step
    pi.update(Y_D, Y_D + 100.0, saturated=True)
    np.testing.assert_allclose(pi.state.integral, 0.0, atol=1e-15)


def test_integral_limit_backstop_without_saturation():
    g = PIGains(ki=(2.0, 4.0, 0.0), integral_limit_mm=10.0)
    pi = PIController(g, dt=0.1)
    for _ in range(500):
        pi.update(Y_D, Y_D - 50.0)
    ki_int = np.array(g.ki) * np.array(pi.state.integral)
    np.testing.assert_allclose(ki_int[:2], 10.0)
    assert pi.state.integral[2] == pytest.approx(50.0 * 0.1 * 500)  # ki = 0: no correction, no bound


def test_missing_measurement_freezes_integrator_and_holds_correction():
    pi = PIController(PIGains(), dt=0.1)
    for _ in range(5):
        pi.update(Y_D, Y_D - 2.0)
    i_before = np.array(pi.state.integral)
    y_u = pi.update(Y_D, None)
    np.testing.assert_allclose(pi.state.integral, i_before)
    np.testing.assert_allclose(y_u, Y_D + 2.0 * i_before)  # only K_i ∫e, no stale K_p e
    assert pi.state.held
    new_target = Y_D + np.array([5.0, 0.0, 0.0])
    np.testing.assert_allclose(pi.update(new_target, None), new_target + 2.0 * i_before)
    pi.reset()
    assert pi.state.integral == (0.0, 0.0, 0.0) and pi.state.last_error is None


@pytest.mark.parametrize(
    "data,key",
    [
        ({"kp": [0.5, -0.1, 0.5]}, "kp[1]"),
        ({"ki": [1.0, 1.0]}, "ki"),
        ({"ki": [1.0, ".nan", 1.0]}, "ki[1]"),
        ({"integral_limit_mm": 0.0}, "integral_limit_mm"),
        ({"kd": [1, 1, 1]}, "kd"),
    ],
)
def test_gain_validation(data, key):
    with pytest.raises(UserError, match=key.replace("[", r"\[").replace("]", r"\]")):
        from_dict(PIGains, data, where="gains.yaml")


def test_nan_gain_rejected():
    with pytest.raises(UserError, match=r"ki\[1\]"):
        from_dict(PIGains, {"ki": [1.0, float("nan"), 1.0]}, where="gains.yaml")
