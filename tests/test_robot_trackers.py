"""Every tracker a robot file names is observed by the models, the plants and the logs (the tip,
the paper's middle, the junctions of three modules); the QP takes any number of actuators and
tracked points; the virtual rig's efficiencies per actuator; the three-module protocol."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from softbot_cli.config import ConfigValueError
from softbot_cli.control.qp import QPSettings, solve_pressures
from softbot_cli.errors import UserError
from softbot_cli.experiment.protocol import Target, experiment_from_dict, load_experiment
from softbot_cli.experiment.steplog import StepLog, StepRecord
from softbot_cli.logs.mcap import LogWriter, read_log, tracker_topic
from softbot_cli.mesh.resolve import build_mesh
from softbot_cli.models.effectors import observers
from softbot_cli.models.reduced.model import ReducedModel
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.plants import virtual_rig_config
from softbot_cli.plants.simulated import SimulatedPlant, VirtualRigConfig
from softbot_cli.reporting.metrics import run_data, tracking_rows
from softbot_cli.resources import ROBOTS, data_dir
from softbot_cli.robot.description import load_design
from softbot_cli.robot.geometry import RobotGeometry

JUNCTIONS = ("junction-1", "junction-2")


@pytest.fixture(scope="module")
def three() -> ReducedModel:
    """The three-module design's plain reduced model on coarse (E of the order of its calibration)."""
    mesh = build_mesh(load_design("three-module").geometry, "coarse")
    return ReducedModel(mesh, MechanicsConfig(young_kpa=30.0))


def test_observers_are_the_robots_trackers() -> None:
    """The paper's two modules: tip and middle, as always; three modules: tip and both junctions,
    each the centre of its rest section."""
    paper = build_mesh(RobotGeometry(n_modules=2), "coarse")
    assert list(observers(paper)) == ["tip", "middle"]
    assert observers(paper)["middle"].rest_point.tolist() == [0.0, 0.0, 50.0]
    mesh = build_mesh(load_design("three-module").geometry, "coarse")
    obs = observers(mesh)
    assert list(obs) == ["tip", *JUNCTIONS]
    for name, z in zip(JUNCTIONS, (50.0, 105.0)):
        assert obs[name].rest_point.tolist() == [0.0, 0.0, z]
        assert np.allclose(mesh.nodes[obs[name].nodes, 2], z)
        assert np.allclose(obs[name](mesh.nodes), [0.0, 0.0, z], atol=1e-9)  # the section's centre at rest


def test_junctions_are_solved_and_linearised(three: ReducedModel) -> None:
    """The reduced model reports both junctions; their W_ea agrees with central finite differences
    of the solved junctions, and pair 0 (module m0) bends all three points the same way."""
    p0 = np.array([60.0, 20.0, 0.0, 0.0, 40.0, 0.0, 30.0, 0.0, 10.0])
    three.reset()
    res = three.solve(p0)
    assert list(res.trackers) == list(JUNCTIONS) and res.middle is None
    lin = three.linearization()
    assert list(lin.W_trackers) == list(JUNCTIONS)
    h = 1.0
    for k in (0, 4, 8):
        dp = np.zeros(9)
        dp[k] = h
        three.reset()
        up = three.solve(p0 + dp)
        three.reset()
        down = three.solve(p0 - dp)
        for name in JUNCTIONS:
            fd = (up.trackers[name] - down.trackers[name]) / (2 * h)
            assert np.allclose(lin.W_trackers[name][:, k], fd, rtol=2e-3, atol=1e-5), (name, k)
        fd_tip = (up.tip - down.tip) / (2 * h)
        assert np.allclose(lin.W_ea[:, k], fd_tip, rtol=2e-3, atol=1e-5)
    # pair 0 (30°, 330°) pushes every point towards −x; the pairs of module m2 bend m2 only, so they
    # move junction-1 only through the shifted weight above it: far less than m0's own pairs do
    for name in JUNCTIONS:
        assert lin.W_trackers[name][0, 0] < 0
    j1 = lin.W_trackers["junction-1"]
    assert np.linalg.norm(j1[:, 6:]) < 0.1 * np.linalg.norm(j1[:, :3])
    assert lin.W_ea[0, 0] < lin.W_trackers["junction-2"][0, 0] < lin.W_trackers["junction-1"][0, 0]


def test_qp_places_tip_and_junctions(three: ReducedModel) -> None:
    """Nine pressures, nine tracked coordinates: the QP on the stacked tip and junctions, iterated
    with the model, brings all three points to where a known pressure set puts them."""
    goal_p = np.array([0.0, 80.0, 20.0, 60.0, 0.0, 30.0, 0.0, 50.0, 90.0])
    three.reset()
    goal = three.solve(goal_p)
    y_goal = np.concatenate([goal.tip, *(goal.trackers[n] for n in JUNCTIONS)])
    three.reset()
    lam = np.zeros(9)
    three.solve(lam)
    settings = QPSettings(epsilon=0.0, dp_max_kpa=400.0, p_max_kpa=250.0)
    for _ in range(6):
        lin = three.linearization()
        y, W = lin.stacked(JUNCTIONS)
        assert W.shape == (9, 9) and y.shape == (9,)
        lam = solve_pressures(y, W, lin.W_aa, lam, y_goal, settings).pressures
        res = three.solve(lam)
    reached = np.concatenate([res.tip, *(res.trackers[n] for n in JUNCTIONS)])
    assert np.abs(reached - y_goal).max() < 0.01
    assert np.allclose(lam, goal_p, atol=0.5)


def test_rig_efficiencies_per_actuator(tmp_path: Path) -> None:
    """The shipped rig keeps the paper's six values; a design with more actuators takes the list
    again from its start; a rig file may list one value per actuator in pair_efficiency."""
    rig = virtual_rig_config()
    assert rig.pair_efficiency == (1.05, 0.95, 1.00) and rig.pair_efficiency_module2 == (0.97, 1.03, 1.00)
    assert rig.actuator_efficiencies(3) == (1.05, 0.95, 1.00)
    assert rig.actuator_efficiencies(6) == (1.05, 0.95, 1.00, 0.97, 1.03, 1.00)
    assert rig.actuator_efficiencies(9) == (1.05, 0.95, 1.00, 0.97, 1.03, 1.00, 1.05, 0.95, 1.00)
    nine = [1.01, 1.02, 1.03, 1.04, 1.05, 1.06, 1.07, 1.08, 1.09]
    path = tmp_path / "rig-nine.yaml"
    path.write_text(yaml.safe_dump({"pair_efficiency": nine, "pair_efficiency_module2": []}))
    assert virtual_rig_config(path).actuator_efficiencies(9) == tuple(nine)
    assert virtual_rig_config(path).actuator_efficiencies(3) == tuple(nine[:3])
    # the virtual rig of the three-module design applies them, and measures both junctions (noise
    # on the tracker, not on the truth)
    plant = SimulatedPlant("virtual", 3, 0, VirtualRigConfig(mesh="coarse"), robot="three-module")
    assert plant.n_pairs == 9 and plant.model.config.pair_efficiency == rig.actuator_efficiencies(9)
    rest = plant.start()
    assert list(rest.trackers) == list(JUNCTIONS) == list(rest.truth_trackers) and rest.middle is None
    for name, z in zip(JUNCTIONS, (50.0, 105.0)):
        assert abs(rest.truth_trackers[name][2] - z) < 2.0
        assert 0 < np.linalg.norm(rest.trackers[name] - rest.truth_trackers[name]) < 2.0
    for bad, says in ((((), ()), "needs at least one factor"), (((1.0, 0.0, 1.0), ()), "factors must be in (0, 10]")):
        with pytest.raises(ConfigValueError) as e:
            VirtualRigConfig(pair_efficiency=bad[0], pair_efficiency_module2=bad[1])
        assert e.value.key == "pair_efficiency" and says in e.value.message


def _record(step: int, trackers: dict[str, np.ndarray], desired: np.ndarray) -> StepRecord:
    target = Target(step, 0.1 * step, desired, "C80", 0, step, True, "track")
    return StepRecord(
        t=0.1 * step + 0.1,
        target=target,
        command_kpa=np.zeros(9),
        applied_kpa=np.zeros(9),
        simulated=desired,
        measured=desired + 0.5,
        truth=desired + 0.4,
        simulated_trackers=trackers,
        measured_trackers={k: p + np.array([0.0, 0.0, 1.0]) for k, p in trackers.items()},
        truth_trackers={k: p + np.array([0.0, 0.0, 0.5]) for k, p in trackers.items()},
    )


def test_tracker_topics_logged_read_and_scored(tmp_path: Path) -> None:
    """Each junction has its /simulated, /measured and /truth topic; the report scores each
    against the model's junction, in its own rows for the design, with no paper column."""
    assert tracker_topic("/measured/junction-1") == ("measured", "junction-1")
    assert tracker_topic("/measured") is None and tracker_topic("/scene/points") is None
    path = tmp_path / "three.mcap"
    meta = {"experiment": "exp3", "loop": "closed", "plant": {"kind": "reduced"}, "robot": {"name": "three-module"}}
    writer = LogWriter(path, meta)
    log = StepLog(writer)
    for k in range(5):
        desired = np.array([40.0, 0.0, 165.0]) + k
        log.write(
            _record(k, {"junction-1": np.array([5.0, 0.0, 50.0]), "junction-2": np.array([15.0, 0.0, 104.0])}, desired)
        )
    writer.close()
    run = read_log(path)
    for kind in ("simulated", "measured", "truth"):
        for name in JUNCTIONS:
            assert run.positions[f"/{kind}/{name}"].xyz.shape == (5, 3)
    rd = run_data(run)
    assert rd.trackers() == list(JUNCTIONS) and rd.robot == "three-module" and not rd.paper_robot
    rows = {r["quantity"]: r for r in tracking_rows([rd])}
    assert list(rows) == ["tip", "tip_true", "junction-1", "junction-1_true", "junction-2", "junction-2_true"]
    assert rows["junction-1"]["median"] == pytest.approx(1.0) and rows["junction-2_true"]["median"] == pytest.approx(
        0.5
    )
    assert rows["tip"]["median"] == pytest.approx(0.5 * np.sqrt(3)) and rows["tip"]["paper_median"] is None
    assert all(r["robot"] == "three-module" for r in rows.values())


def test_tracker_rules(tmp_path: Path) -> None:
    doc = yaml.safe_load((data_dir(ROBOTS) / "three-module.yaml").read_text())
    for trackers, says in (
        ([{"name": "tip", "at": "junction-1"}], "tracker 'tip' at z = 50 mm: the tip is at z = 160 mm"),
        ([{"name": "tip", "at": "tip"}, {"name": "mid point", "at": "junction-2"}], "letters, digits"),
    ):
        path = tmp_path / "robot.yaml"
        path.write_text(yaml.safe_dump({**doc, "trackers": trackers}, sort_keys=False))
        with pytest.raises(UserError, match="trackers") as e:
            load_design(path)
        assert says in str(e.value)


def test_three_module_protocol() -> None:
    """exp3 on the three-module design: C80 and R60 at 170 mm, home at the rest tip; three modules
    without a design, or with a two-module one, are refused naming the key."""
    exp = load_experiment("exp3-three-module")
    p = exp.protocol
    assert exp.experiment == "exp3" and exp.robot == "three-module" and p.modules == 3
    assert p.home == (0.0, 0.0, 160.0) and exp.controller.qp.damping == 1e-3
    c80 = next(t for t in p.trajectories if t.name == "C80")
    assert (c80.shape, c80.size, c80.z, c80.steps_per_lap) == ("circle", 80.0, 170.0, 200)
    pts = p.samples("C80").points
    assert np.allclose(np.linalg.norm(pts[:, :2], axis=1), 40.0) and np.allclose(pts[:, 2], 170.0)
    proto = {
        "modules": 3,
        "home": [0, 0, 160],
        "trajectories": [{"name": "C80", "shape": "circle", "size": 80, "z": 165}],
    }
    with pytest.raises(UserError, match="protocol.modules: 3 modules need a robot"):
        experiment_from_dict({"experiment": "exp3", "protocol": proto}, "exp.yaml")
    with pytest.raises(UserError, match="exp.yaml: robot: paper-2module has 2 modules"):
        experiment_from_dict({"experiment": "exp3", "robot": "paper-2module", "protocol": proto}, "exp.yaml")
    with pytest.raises(UserError, match="exp2 is a 1-module experiment"):
        experiment_from_dict({"experiment": "exp2", "robot": "three-module", "protocol": proto}, "exp.yaml")
