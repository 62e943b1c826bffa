"""Calibration of the reduced model's E: implicit-derivative gradient and recovery of a known E."""

import numpy as np
import pytest
import yaml

from softbot_cli.calibration.fit import _reduced_tip_function, fit_young, write_calibration
from softbot_cli.calibration.store import read_calibration
from softbot_cli.errors import UserError
from softbot_cli.mesh.resolve import build_mesh
from softbot_cli.models.loadcases import calibration_cases
from softbot_cli.models.reduced.model import ReducedModel
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.robot.geometry import RobotGeometry

pytestmark = pytest.mark.slow  # physics and end-to-end checks: `make test`, not `make test-fast`


@pytest.fixture(scope="module")
def model():
    # tight Newton tolerance: the finite differences below divide solution errors by 2h
    return ReducedModel(build_mesh(RobotGeometry(), "coarse"), MechanicsConfig(young_kpa=80.0, rtol=1e-10))


def test_tip_sensitivity_matches_finite_difference_in_E(model):
    p = np.array([120.0, 30.0, 0.0])
    f = _reduced_tip_function(model, {"c": p})
    E, h = 70.0, 1e-2
    tip, s = f(E, p)
    tp, _ = f(E + h, p)
    tm, _ = f(E - h, p)
    fd = (tp - tm) / (2 * h)
    assert np.linalg.norm(s) > 1e-3  # the tip really depends on E
    assert np.allclose(s, fd, rtol=1e-4, atol=1e-7)


def test_objective_gradient_matches_finite_difference(model):
    cases = {k: v for k, v in calibration_cases(1).items()}
    f = _reduced_tip_function(model, cases)
    targets = {k: f(55.0, p)[0] + np.array([0.3, -0.2, 0.1]) for k, p in cases.items()}

    def phi_and_grad(E):
        phi, g = 0.0, 0.0
        for k, p in cases.items():
            tip, s = f(E, p)
            r = tip - targets[k]
            phi += 0.5 * r @ r
            g += s @ r
        return phi, g

    E, h = 62.0, 1e-2
    _, g = phi_and_grad(E)
    fd = (phi_and_grad(E + h)[0] - phi_and_grad(E - h)[0]) / (2 * h)
    assert g == pytest.approx(fd, rel=1e-4)


def test_calibration_recovers_a_known_modulus(model):
    cases = calibration_cases(1)
    E_true = 61.7
    f = _reduced_tip_function(model, cases)
    targets = {k: f(E_true, p)[0] for k, p in cases.items()}
    result = fit_young(f, cases, targets, young0=100.0, tol=1e-8)
    assert result.converged
    assert result.young_kpa == pytest.approx(E_true, rel=1e-3)
    assert max(result.errors_after_mm.values()) < 1e-3
    assert min(result.errors_before_mm.values()) > 0.1  # it really started away from the answer
    assert [h["objective"] for h in result.history][-1] <= result.history[0]["objective"]


def test_calibration_file_round_trip(tmp_path, model):
    cases = calibration_cases(1)
    f = _reduced_tip_function(model, cases)
    targets = {k: f(50.0, p)[0] for k, p in cases.items()}
    result = fit_young(f, cases, targets, young0=60.0, tol=1e-6)
    path = tmp_path / "cal.yaml"
    write_calibration(result, path, {"mesh": "coarse"})
    cal = read_calibration(path)
    data = cal.data
    assert cal.young_kpa == data["young_kpa"] and cal.mesh == "coarse"
    assert data["young_kpa"] == pytest.approx(50.0, rel=1e-3)
    assert set(data["errors_after_mm"]) == set(cases)
    assert data["settings"]["mesh"] == "coarse" and "softbot" in data["software"]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"nothing": 1}))
    with pytest.raises(UserError, match="young_kpa"):
        read_calibration(bad)
