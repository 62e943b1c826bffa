"""The learning controller (`kind: ilc`, softbot_cli.control.ilc): error shrinking lap over lap, below
the PI's; robustness to a wrong learning rate or plant gain; bounds and rate limit; missing
tracker samples and saturated QP steps; the reduced plant with a known mismatch."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml

from softbot_cli.control.ilc import LearningController, LearningGains, smooth_circular
from softbot_cli.control.mismatch import AffineMismatch
from softbot_cli.control.pi import PIController
from softbot_cli.errors import UserError
from softbot_cli.experiment.protocol import (
    ControllerConfig,
    Exp1Config,
    Exp2Config,
    Target,
    TrajectorySpec,
    default_experiment,
    experiment_from_dict,
    experiment_to_dict,
    load_experiment,
    make_controller,
    targets,
    with_controller,
)
from softbot_cli.experiment.runner import RunOptions, controller_model, run_experiment
from softbot_cli.logs.mcap import read_log
from softbot_cli.plants import make_plant

DT = 0.1
REST = np.array([0.0, 0.0, 50.0])


def short_protocol(steps_per_lap: int = 40, laps: int = 6, size: float = 20.0) -> Exp2Config:
    spec = TrajectorySpec("C", "circle", size, 55.0, steps_per_lap)
    return Exp2Config(lead_in_steps=5, laps=laps, trajectories=(spec,))


class LagPlant:
    """A stand-in for QP, model and robot: the tip follows y_u through the regulator's
    first-order lag (τ = 0.15 s) with a gain error, minus a mismatch that rotates with the target
    (what the controller model gets wrong on a circle), plus optional tracker noise."""

    def __init__(self, gain: float = 1.0, noise: float = 0.0, seed: int = 0):
        self.a = np.exp(-DT / 0.15)
        self.gain, self.noise = gain, noise
        self.rng = np.random.default_rng(seed)
        self.x: np.ndarray | None = None
        self.truth = np.zeros(3)

    def mismatch(self, y_d: np.ndarray) -> np.ndarray:
        th = np.arctan2(y_d[1], y_d[0])
        return np.array([1.0, -0.5, 0.8]) + 3.0 * np.array([np.cos(th + 0.7), np.sin(th + 0.7), 0.3 * np.sin(2 * th)])

    def step(self, y_u: np.ndarray, y_d: np.ndarray) -> np.ndarray:
        u = REST + self.gain * (y_u - REST)
        self.x = u if self.x is None else self.a * self.x + (1 - self.a) * u
        self.truth = self.x - self.mismatch(y_d)
        return self.truth + self.noise * self.rng.standard_normal(3)


def drive(
    ctrl,
    plant: LagPlant,
    proto: Exp2Config,
    drop=frozenset(),
    saturated_steps=frozenset(),
    unreachable_steps=frozenset(),
):
    """Per-lap median of the true error |truth − y_d| and the inputs y_u."""
    y_m: np.ndarray | None = REST.copy()
    errs: dict[int, list[float]] = {}
    inputs = []
    for tg in targets(proto):
        y_m_k = None if tg.step in drop else y_m
        y_u = ctrl.update(tg.desired, y_m_k, tg.step in saturated_steps, tg, tg.step in unreachable_steps)
        inputs.append(y_u)
        y_m = plant.step(y_u, tg.desired)
        if tg.scored:
            errs.setdefault(tg.lap, []).append(float(np.linalg.norm(plant.truth - tg.desired)))
    return [float(np.median(errs[j])) for j in sorted(errs)], np.array(inputs)


def test_smoothing_keeps_a_constant_and_fills_missing_phases():
    d = np.tile([1.0, -2.0, 3.0], (12, 1))
    d[4] = np.nan
    np.testing.assert_allclose(smooth_circular(d, 2.0), np.tile([1.0, -2.0, 3.0], (12, 1)))
    assert np.all(smooth_circular(d, 0.0)[4] == 0.0)  # no smoothing: a missing phase learns nothing
    ramp = np.sin(2 * np.pi * np.arange(40) / 40)[:, None] * np.ones((1, 3))
    s = smooth_circular(ramp, 1.0)  # circular: no phase shift, little loss on a slow signal
    assert np.argmax(s[:, 0]) == np.argmax(ramp[:, 0]) and np.max(s) > 0.95


def test_error_shrinks_lap_over_lap_and_ends_below_the_pi():
    proto = short_protocol()
    ilc, _ = drive(LearningController(dt=DT), LagPlant(noise=0.1), proto)
    pi, _ = drive(PIController(dt=DT), LagPlant(noise=0.1), proto)
    assert all(b < a for a, b in zip(ilc[:3], ilc[1:4])), ilc  # monotone while it learns
    assert ilc[-1] < 0.2 * ilc[0], ilc
    assert ilc[-1] < 0.3 * min(pi), (ilc, pi)


class SmoothLagPlant(LagPlant):
    """LagPlant with a mismatch smooth in the position (LagPlant's turns with the angle about the
    axis, undefined at a figure-eight's crossing on it)."""

    def mismatch(self, y_d: np.ndarray) -> np.ndarray:
        x, y = y_d[0], y_d[1]
        return np.array([1.0 + 0.15 * y + 0.01 * x * x, -0.5 - 0.15 * x, 0.8 + 0.02 * x * y])


def test_a_figure_eight_keeps_a_correction_for_each_pass_through_its_crossing():
    """The table is keyed on the index in the lap: the two passes through the centre (in two
    directions: the lag asks for opposite corrections) learn apart, and both end as small as the
    rest of the lap."""
    n = 40
    proto = Exp2Config(lead_in_steps=5, laps=8, trajectories=(TrajectorySpec("F", "figure8", 24.0, 55.0, n),))
    ctrl, plant = LearningController(dt=DT), SmoothLagPlant()
    y_m, err = REST.copy(), np.zeros((proto.laps, n))
    for tg in targets(proto):
        y_m = plant.step(ctrl.update(tg.desired, y_m, False, tg), tg.desired)
        if tg.scored:
            err[tg.lap, tg.index] = np.linalg.norm(plant.truth - tg.desired)
    pts = proto.samples("F").points
    a, b = np.argsort(np.linalg.norm(pts[:, :2], axis=1))[:2]  # the crossing's two samples
    assert abs(int(a) - int(b)) == n // 2 and np.linalg.norm(pts[a] - pts[b]) < 1e-9
    table = ctrl.tables[("F", "track", -1)]
    assert np.linalg.norm(table[a] - table[b]) > 0.5  # one position, two corrections
    assert np.median(err[-1]) < 0.2 * np.median(err[0]), np.median(err, axis=1)
    # the crossing ends as small as the rest of the lap (one correction for both passes would not)
    assert max(err[-1, a], err[-1, b]) < 1.2 * np.median(err[-1]), (err[:, a], err[:, b], np.median(err[-1]))


def test_regression_predicts_the_first_lap_and_hands_over_from_the_integrator():
    proto = short_protocol(laps=2)
    off, _ = drive(LearningController(learning=LearningGains(regression=False), dt=DT), LagPlant(noise=0.1), proto)
    on, _ = drive(LearningController(dt=DT), LagPlant(noise=0.1), proto)
    assert on[0] < 0.8 * off[0], (on, off)
    # the regression recovers an affine correction from samples, and predicts it elsewhere
    reg = AffineMismatch()
    B = np.array([[0.1, -0.2, 0.0], [0.3, 0.05, 0.1], [0.0, 0.0, -0.1]])
    S = np.diag([1.1, 0.9, 1.0])  # and a part proportional to the target's step
    rng = np.random.default_rng(1)
    for y, step in zip(rng.uniform(-10, 10, (400, 3)) + REST, rng.uniform(-1, 1, (400, 3)), strict=True):
        reg.update(y, step, 2.0 + B @ (y - REST) + S @ step)
    far, step = np.array([15.0, -15.0, 5.0]), np.array([0.5, -0.3, 0.2])
    np.testing.assert_allclose(reg.predict(REST + far, step), 2.0 + B @ far + S @ step, atol=1e-2)
    # handing a correction to a feed-forward takes it out of the integral
    pi = PIController(dt=DT)
    pi.correct(np.array([1.0, -1.0, 0.5]))
    before = 2.0 * pi.integral
    pi.absorb(np.array([0.1, 0.2, -0.05]))
    np.testing.assert_allclose(2.0 * pi.integral, before - [0.1, 0.2, -0.05])


class ConstantMismatchLag(LagPlant):
    def mismatch(self, y_d: np.ndarray) -> np.ndarray:
        return np.array([1.0, -0.5, 0.8])


def test_regression_learns_the_lead_a_moving_target_needs_on_a_path_run_once():
    """A first-order lag x_k = a x_(k-1) + (1 - a) u_k follows a moving target only if the command
    leads it by a/(1 - a) times the target's step: the regression's step terms must find that lead,
    so a path that never repeats is tracked without the lag's trail (on every axis it moves along)."""
    ctrl, plant = LearningController(dt=DT), ConstantMismatchLag()
    t = np.arange(400) * DT
    path = REST + np.column_stack([8 * np.sin(0.9 * t), 6 * np.sin(1.3 * t + 1.0), 3 * np.sin(1.1 * t)])
    y_m, errs = REST.copy(), []
    for y_d in path:  # no phase: nothing is learned in a table, every step is a first visit
        y_m = plant.step(ctrl.update(y_d, y_m), y_d)
        errs.append(np.linalg.norm(plant.truth - y_d))
    lead = plant.a / (1 - plant.a)
    np.testing.assert_allclose(np.diag(ctrl.regression.theta[4:]), lead, rtol=0.05)
    speed = np.median(np.linalg.norm(np.diff(path, axis=0), axis=1))
    assert np.median(errs[200:]) < 0.05 * lead * speed, (np.median(errs[200:]), lead * speed)


@pytest.mark.parametrize("rate_factor", [0.7, 1.3])
@pytest.mark.parametrize("gain", [0.7, 1.3])
def test_stable_with_learning_rate_and_plant_gain_off_by_30_percent(rate_factor, gain):
    proto = short_protocol(laps=10)
    lg = LearningGains(learning_rate=0.5 * rate_factor)
    errs, inputs = drive(LearningController(learning=lg, dt=DT), LagPlant(gain=gain, noise=0.1), proto)
    assert errs[-1] < 0.2 * errs[0] and errs[-1] <= min(errs[-4:]) + 0.1, errs  # converged, not diverging
    assert np.all(np.isfinite(inputs))


def test_missing_sample_is_not_learned_and_holds_the_integrator():
    proto = short_protocol(laps=2)
    lg = LearningGains(filter_steps=0.0)
    ctrl = LearningController(learning=lg, dt=DT)
    # lap 0 runs steps 5 … 44; the tip measured after step 20 arrives at step 21 — drop it
    drive(ctrl, LagPlant(), proto, drop={21})
    table = ctrl.tables[("C", "track", -1)]
    assert np.all(table[15] == 0.0) and np.all(table[14] != 0.0) and np.all(table[16] != 0.0)
    # at a missing sample the integrator holds: the correction is the table's plus K_i·I
    i_before = ctrl.pi.integral.copy()
    tg = Target(999, 0.0, np.array([5.0, 0.0, 55.0]), "C", 1, 3, True, "track")
    y_u = ctrl.update(tg.desired, None, False, tg)
    np.testing.assert_array_equal(ctrl.pi.integral, i_before)
    np.testing.assert_allclose(y_u, tg.desired + table[3] + 2.0 * i_before)


def test_unreachable_step_is_not_learned_and_saturation_does_not_wind_up():
    proto = short_protocol(laps=2)
    lg = LearningGains(filter_steps=0.0)
    ctrl = LearningController(learning=lg, dt=DT)
    drive(ctrl, LagPlant(), proto, unreachable_steps={21})  # reports on the step measured at 21
    assert np.all(ctrl.tables[("C", "track", -1)][15] == 0.0)
    # a bound that binds while the target is reached (a pair resting on 0 kPa) is learned from
    ctrl = LearningController(learning=lg, dt=DT)
    drive(ctrl, LagPlant(), proto, saturated_steps={21})
    assert np.all(ctrl.tables[("C", "track", -1)][15] != 0.0)
    # a saturated QP stops the integrator moving away from zero, as the PI's anti-windup does
    ctrl.pi.reset()
    tg = Target(0, 0.0, np.array([5.0, 0.0, 55.0]), "C", 5, 0, True, "track")
    for _ in range(50):
        ctrl.update(tg.desired, tg.desired - 20.0, True, tg)
    np.testing.assert_array_equal(ctrl.pi.integral, np.zeros(3))


def test_pi_ignores_the_phase_and_ilc_is_selectable():
    tg = Target(3, 0.3, np.array([1.0, 2.0, 55.0]), "C40", 0, 3, True, "track")
    a, b = PIController(dt=DT), PIController(dt=DT)
    for y_m in ([0.0, 0.0, 50.0], [1.0, 1.5, 54.0], None, [0.9, 2.2, 55.1]):
        m = None if y_m is None else np.array(y_m)
        np.testing.assert_array_equal(a.update(tg.desired, m), b.update(tg.desired, m, False, tg))
    assert isinstance(make_controller(ControllerConfig(), DT), LearningController)  # the default
    assert isinstance(make_controller(ControllerConfig(kind="pi"), DT), PIController)
    assert default_experiment("exp2").controller.kind == "ilc"
    assert load_experiment("exp1").controller.kind == "ilc"
    ilc = make_controller(ControllerConfig(kind="ilc", learning=LearningGains(learning_rate=0.3)), DT)
    assert isinstance(ilc, LearningController) and ilc.learning.learning_rate == 0.3
    assert with_controller(default_experiment("exp2"), "ilc").controller.kind == "ilc"
    with pytest.raises(UserError, match="--controller"):
        with_controller(default_experiment("exp2"), "mpc")
    protocol = experiment_to_dict(default_experiment("exp2"))["protocol"]
    parsed = experiment_from_dict(
        {"protocol": protocol, "controller": {"kind": "ilc", "learning": {"filter_steps": 1.5}}}, "t", "exp2"
    )
    assert parsed.controller.kind == "ilc" and parsed.controller.learning.filter_steps == 1.5
    with pytest.raises(UserError, match="learning_rate"):
        experiment_from_dict({"protocol": protocol, "controller": {"learning": {"learning_rate": -1}}}, "t", "exp2")


def test_residual_gains_replace_the_pi_gains_and_cut_the_noise_on_holds():
    """Exp 1-like holds through the lag plant with tracker noise: once the table holds each point's
    correction, a residual PI without K_p passes less noise into the command than the paper's
    gains, so the true error at the holds' ends is smaller; the gains are range-checked."""
    points = tuple((10.0 * np.cos(a), 10.0 * np.sin(a), 55.0) for a in np.linspace(0, 2 * np.pi, 10, endpoint=False))
    proto = Exp1Config(points=points, hold_steps=20, repetitions=5)

    def hold_truth(learning: LearningGains) -> float:
        ctrl, plant = LearningController(learning=learning, dt=DT), LagPlant(noise=0.25, seed=3)
        y_m, errs = REST.copy(), []
        for tg in targets(proto):
            y_m = plant.step(ctrl.update(tg.desired, y_m, False, tg), tg.desired)
            if tg.scored and tg.lap >= 1:
                errs.append(float(np.linalg.norm(plant.truth - tg.desired)))
        return float(np.mean(errs))

    quiet = LearningGains(residual_kp=(0.0, 0.0, 0.0))  # (over seeds 0-5: 0.66-0.81 of the default)
    assert LearningController(learning=quiet, dt=DT).pi.gains.kp == (0.0, 0.0, 0.0)
    assert LearningController(learning=quiet, dt=DT).pi.gains.ki == (2.0, 2.0, 2.0)  # unset: the PI's
    assert LearningController(dt=DT).pi.gains.kp == (0.5, 0.5, 0.5)  # default: the PI's gains
    assert hold_truth(quiet) < 0.85 * hold_truth(LearningGains())
    protocol = experiment_to_dict(default_experiment("exp1"))["protocol"]
    with pytest.raises(UserError, match=r"controller\.learning\.residual_ki\[2\]"):
        experiment_from_dict(
            {"protocol": protocol, "controller": {"learning": {"residual_ki": [1, 1, -2]}}}, "t", "exp1"
        )


# ------------------------------------------------------------------------------------------
# the reduced plant with a known mismatch
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def model():
    return controller_model(1, "coarse", kind="plain")[0]


@pytest.fixture(scope="module")
def mismatched_rig(tmp_path_factory):
    """A rig file whose robot differs more from the controller's model than the shipped one."""
    path = tmp_path_factory.mktemp("rig") / "rig-mismatch.yaml"
    path.write_text(yaml.safe_dump({"pair_efficiency": [1.10, 0.90, 1.0], "tilt_deg": 2.0, "mesh": "coarse"}))
    return path


def run_reduced(tmp_path, model, rig, kind: str, proto: Exp2Config):
    exp = replace(with_controller(default_experiment("exp2"), kind), protocol=proto)
    out = tmp_path / f"{kind}.mcap"
    plant = make_plant("reduced", 1, 0, rig)
    summary = run_experiment(exp, plant, RunOptions(loop="closed", out=out, progress=False, mesh="coarse"), model=model)
    assert summary.controller == kind  # the run's summary names the closed loop that ran
    log = read_log(out)
    des = {m["step"]: m for m in log.messages["/desired"]}
    laps: dict[int, list[float]] = {}
    for m in log.messages["/truth"]:
        d = des[m["step"]]
        if d["scored"]:
            laps.setdefault(d["lap"], []).append(float(np.linalg.norm([m[k] - d[k] for k in "xyz"])))
    cmd = np.array([m["kpa"] for m in log.messages["/pressure/command"]])
    return [float(np.median(laps[j])) for j in sorted(laps)], cmd, exp.controller.qp


def test_reduced_plant_with_known_mismatch(tmp_path, model, mismatched_rig):
    proto = short_protocol(steps_per_lap=20, laps=4, size=16.0)
    ilc, cmd, qp = run_reduced(tmp_path, model, mismatched_rig, "ilc", proto)
    pi, _, _ = run_reduced(tmp_path, model, mismatched_rig, "pi", proto)
    assert ilc[-1] < ilc[1] < ilc[0], ilc
    assert ilc[-1] < 0.25 * pi[-1], (ilc, pi)
    assert cmd.min() >= qp.p_min_kpa and cmd.max() <= qp.p_max_kpa
    assert np.abs(np.diff(cmd[:-1], axis=0)).max() <= qp.dp_max_kpa + 1e-9  # the last row is the vent
