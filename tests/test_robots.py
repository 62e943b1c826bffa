"""Robot description files: the shipped designs, the rules a design must keep (one error line
naming the key, before anything is meshed), `softbot robot check`."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from cli_fixtures import json_error
from typer.testing import CliRunner

from softbot_cli.cli.main import app
from softbot_cli.errors import UserError
from softbot_cli.mesh.resolve import build_mesh
from softbot_cli.resources import ROBOTS, data_dir
from softbot_cli.robot.description import load_design, resolve_design
from softbot_cli.robot.geometry import RobotGeometry

runner = CliRunner()


def _doc(stem: str) -> dict[str, Any]:
    return yaml.safe_load((data_dir(ROBOTS) / f"{stem}.yaml").read_text())


def _write(tmp_path: Path, doc: dict[str, Any], name: str = "robot.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _refused(tmp_path: Path, doc: dict[str, Any], key: str) -> str:
    """The one-line error of loading `doc`; it names `key`."""
    with pytest.raises(UserError) as e:
        load_design(_write(tmp_path, doc))
    message = str(e.value)
    assert "\n" not in message
    assert f": {key}: " in message, message
    return message


# --- the shipped designs ------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2])
def test_the_paper_designs_are_the_paper_robot(n: int) -> None:
    d = load_design(f"paper-{n}module")
    assert d.geometry == RobotGeometry(n_modules=n)
    assert d.is_paper and d.paper_modules == n


def test_three_chamber_design() -> None:
    g = load_design("three-chamber").geometry
    assert g.n_modules == 1 and g.n_chambers == 3 and g.n_actuators == 3
    assert g.actuator_sets == ((0,), (1,), (2,))
    assert [g.chamber_angle(c) for c in range(3)] == [0.0, 120.0, 240.0]
    # each chamber alone bends the tip away from itself
    assert [g.actuator_bend_direction_deg(k) for k in range(3)] == [180.0, 300.0, 60.0]
    assert [t.name for t in g.tracker_points] == ["tip"] and g.tip_z == 50.0
    assert not load_design("three-chamber").is_paper


def test_three_module_design() -> None:
    g = load_design("three-module").geometry
    assert g.n_modules == 3 and g.n_actuators == 9 and g.tip_z == 160.0
    assert {t.name: t.z for t in g.tracker_points} == {"tip": 160.0, "junction-1": 50.0, "junction-2": 105.0}


def test_three_chamber_mesh_has_one_cavity_per_actuator() -> None:
    mesh = build_mesh(load_design("three-chamber").geometry, "coarse")
    assert sorted((c.chamber, c.pair) for c in mesh.cavities) == [(0, 0), (1, 1), (2, 2)]
    assert mesh.n_pairs == 3
    # the three cavities are the same cylinder turned by 120° about the axis
    vols = []
    for c in mesh.cavities:
        tri = mesh.nodes[c.triangles[:, :3]]
        vols.append(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)
    assert np.allclose(vols, vols[0], rtol=1e-9)
    # Ø 2 mm, z = −3 … 48 mm: between the inscribed hexagon's prism (the coarsest wall polygon) and the cylinder
    cylinder = np.pi * 1.0**2 * 51.0
    assert cylinder * 3 * np.sqrt(3) / (2 * np.pi) - 1e-9 <= abs(vols[0]) <= cylinder


def test_resolve_design_defaults_to_the_paper_robot() -> None:
    assert resolve_design(None, 2).geometry == RobotGeometry(n_modules=2)
    assert resolve_design("three-chamber", 1).name == "three-chamber"
    with pytest.raises(UserError, match="three-chamber has 1 module.*2"):
        resolve_design("three-chamber", 2)


def test_design_meta_records_content_and_hash(tmp_path: Path) -> None:
    import hashlib

    path = _write(tmp_path, _doc("three-chamber"))
    meta = load_design(path).meta()
    text = path.read_text()
    assert meta["content"] == text and meta["sha256"] == hashlib.sha256(text.encode()).hexdigest()
    assert meta["name"] == "three-chamber" and meta["file"] == str(path)


# --- the rules: each refused with one line naming its key ------------------------------------


def test_overlapping_chambers_are_refused(tmp_path: Path) -> None:
    doc = _doc("three-chamber")
    doc["modules"][0]["chambers"]["angles_deg"] = [0, 20, 240]
    msg = _refused(tmp_path, doc, "modules[0].chambers.angles_deg")
    assert "m0.c0 and m0.c1 overlap" in msg


def test_a_chamber_into_the_lumen_is_refused(tmp_path: Path) -> None:
    doc = _doc("three-chamber")
    doc["modules"][0]["chambers"]["circle_radius_mm"] = 3.0
    msg = _refused(tmp_path, doc, "modules[0].chambers.circle_radius_mm")
    assert "the lumen" in msg and "0.3 mm" in msg


def test_a_chamber_through_the_outer_wall_is_refused(tmp_path: Path) -> None:
    doc = _doc("three-chamber")
    doc["modules"][0]["chambers"]["circle_radius_mm"] = 4.6
    msg = _refused(tmp_path, doc, "modules[0].chambers.circle_radius_mm")
    assert "the outer surface" in msg


def test_a_wall_thinner_than_the_minimum_is_refused(tmp_path: Path) -> None:
    # 0.2 mm of silicone to the outer surface: the cavities do not touch it, the wall is too thin
    doc = _doc("three-chamber")
    doc["modules"][0]["chambers"].update(circle_radius_mm=5.05, inner_diameter_mm=1.0, outer_diameter_mm=1.2)
    msg = _refused(tmp_path, doc, "modules[0].chambers.circle_radius_mm")
    assert "0.2 mm of wall to the outer surface" in msg


def test_zero_modules_are_refused(tmp_path: Path) -> None:
    doc = _doc("three-chamber")
    doc["modules"] = []
    _refused(tmp_path, doc, "modules")


def test_an_actuator_naming_a_missing_chamber_is_refused(tmp_path: Path) -> None:
    doc = _doc("three-chamber")
    doc["actuators"][2]["chambers"] = ["m0.c3"]
    msg = _refused(tmp_path, doc, "actuators[2].chambers[0]")
    assert "no chamber m0.c3" in msg
    doc["actuators"][2]["chambers"] = ["m1.c0"]
    assert "names module m1" in _refused(tmp_path, doc, "actuators[2].chambers[0]")


def test_a_chamber_in_no_actuator_is_refused_unless_passive(tmp_path: Path) -> None:
    doc = _doc("three-chamber")
    doc["actuators"] = doc["actuators"][:2]
    msg = _refused(tmp_path, doc, "actuators")
    assert "m0.c2 is in no actuator" in msg
    doc["passive"] = ["m0.c2"]
    g = load_design(_write(tmp_path, doc)).geometry
    assert g.n_actuators == 2 and g.passive_chambers == (2,)
    mesh = build_mesh(g, "coarse")
    assert sorted(c.chamber for c in mesh.cavities) == [0, 1]  # the passive chamber is hollow, unloaded


def test_a_chamber_both_fed_and_passive_is_refused(tmp_path: Path) -> None:
    doc = _doc("three-chamber")
    doc["passive"] = ["m0.c1"]
    assert "not passive" in _refused(tmp_path, doc, "passive[0]")


def test_a_tracker_outside_the_body_is_refused(tmp_path: Path) -> None:
    doc = _doc("three-chamber")
    doc["trackers"].append({"name": "above", "z_mm": 80.0})
    msg = _refused(tmp_path, doc, "trackers[1]")
    assert "outside the body" in msg
    doc["trackers"][1] = {"name": "clamped", "z_mm": -2.0}
    assert "in the clamp" in _refused(tmp_path, doc, "trackers[1]")
    doc["trackers"][1] = {"name": "between", "at": "junction-1"}
    assert "one module" in _refused(tmp_path, doc, "trackers[1].at")


def test_a_frame_spacing_leaving_a_module_without_a_frame_is_refused(tmp_path: Path) -> None:
    doc = _doc("three-chamber")
    doc["modules"][0]["frame_spacing_mm"] = 60.0
    msg = _refused(tmp_path, doc, "modules[0].frame_spacing_mm")
    assert "without a frame" in msg


def test_unknown_keys_and_bad_values_name_the_key(tmp_path: Path) -> None:
    doc = _doc("three-chamber")
    doc["body"]["outer_diameter"] = 11.5
    with pytest.raises(UserError, match="outer_diameter"):
        load_design(_write(tmp_path, doc))
    doc = _doc("three-chamber")
    doc["material"]["poisson"] = 0.5
    _refused(tmp_path, doc, "material.poisson")
    doc = _doc("three-chamber")
    doc["modules"][0]["chambers"]["count"] = 4
    _refused(tmp_path, doc, "modules[0].chambers.angles_deg")


def test_a_design_is_refused_before_meshing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import softbot_cli.mesh.check as check

    def no_mesh(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("meshed a bad design")

    monkeypatch.setattr(check, "resolve_mesh", no_mesh)
    doc = copy.deepcopy(_doc("three-chamber"))
    doc["modules"][0]["chambers"]["angles_deg"] = [0, 10, 240]
    path = _write(tmp_path, doc)
    result = runner.invoke(app, ["robot", "check", str(path), "--json"])
    assert result.exit_code == 2
    err = json_error(result.stdout, 2)["error"]
    assert "modules[0].chambers.angles_deg" in err and str(path) in err


# --- softbot robot check --------------------------------------------------------------------


def test_robot_check_describes_and_meshes_a_design(tmp_path: Path) -> None:
    plot = tmp_path / "section.png"
    result = runner.invoke(app, ["robot", "check", "three-chamber", "--plot", str(plot), "--json"])
    assert result.exit_code == 0, result.output
    r = json.loads(result.stdout)
    assert r["design"] == "three-chamber" and r["paper_robot"] is None
    assert [a["chambers"] for a in r["actuators"]] == [["m0.c0"], ["m0.c1"], ["m0.c2"]]
    assert r["mesh"]["cavities"] == 3 and r["mesh"]["tracker_nodes"]["tip"] > 0
    assert plot.stat().st_size > 1000
    text = runner.invoke(app, ["robot", "check", "paper-2module"])
    assert text.exit_code == 0 and "the paper's robot, 2 modules" in text.stdout


# --- a design through the pipeline: calibrations per robot, experiments, plants --------------


def _calibration(tmp_path: Path, name: str, **settings: Any) -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"young_kpa": 30.0, "settings": {"modules": 1, "mesh": "coarse", **settings}}))
    return path


def test_a_design_has_calibrations_of_its_own() -> None:
    from softbot_cli.resources import calibration_search

    search = calibration_search(1, "rigid", "three-chamber")
    assert [p.name for p in search] == ["three-chamber-rigid.yaml"] * 2
    assert search[0] == Path("calibration/three-chamber-rigid.yaml")
    assert calibration_search(1, "rigid")[0] == Path("calibration/reduced-1module.yaml")  # the paper's, unchanged


def test_a_calibration_for_another_robot_is_refused(tmp_path: Path) -> None:
    from softbot_cli.calibration.store import find_calibration

    three = load_design("three-chamber")
    mine = _calibration(tmp_path, "mine.yaml", robot="three-chamber", actuators=3)
    assert find_calibration(1, mine, robot=three).robot == "three-chamber"
    with pytest.raises(UserError, match="for the robot three-chamber, not paper-1module"):
        find_calibration(1, mine)
    paper = _calibration(tmp_path, "paper.yaml")
    with pytest.raises(UserError, match="for the robot paper-1module, not three-chamber"):
        find_calibration(1, paper, robot=three)
    # the paper's own design file takes the paper's calibrations
    assert find_calibration(1, paper, robot=load_design("paper-1module")).young_kpa == 30.0
    assert find_calibration(1, robot=load_design("paper-1module")).path.name == "reduced-1module.yaml"


def test_no_calibration_for_a_design_names_the_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from softbot_cli.calibration.store import find_calibration

    monkeypatch.chdir(tmp_path)
    doc = _doc("three-chamber")
    doc["name"] = "my-robot"
    with pytest.raises(UserError, match=r"no calibration for my-robot .*softbot calibrate --robot my-robot"):
        find_calibration(1, robot=load_design(_write(tmp_path, doc)))


def test_the_cli_refuses_a_calibration_for_another_robot(tmp_path: Path) -> None:
    mine = _calibration(tmp_path, "mine.yaml", robot="three-chamber", actuators=3)
    result = runner.invoke(
        app, ["simulate", "--model", "reduced", "-p", "0,0,0", "--calibration", str(mine), "--mesh", "coarse", "--json"]
    )
    assert result.exit_code == 2
    err = json_error(result.stdout, 2)["error"]
    assert "three-chamber" in err and "paper-1module" in err


def test_pressures_are_one_per_actuator_of_the_design() -> None:
    result = runner.invoke(app, ["simulate", "--robot", "three-chamber", "-p", "10,0", "--json"])
    assert result.exit_code == 2
    assert "expected 3 values" in json_error(result.stdout, 2)["error"]
    result = runner.invoke(app, ["simulate", "--robot", "three-module", "--modules", "1", "-p", "0,0,0", "--json"])
    assert result.exit_code == 2
    assert "three-module has 3 modules" in json_error(result.stdout, 2)["error"]


def test_an_experiment_file_may_name_its_robot(tmp_path: Path) -> None:
    from softbot_cli.experiment.protocol import experiment_from_dict, experiment_to_dict, load_experiment, with_robot

    exp2 = yaml.safe_load((data_dir("experiments") / "exp2.yaml").read_text())
    exp = experiment_from_dict({**exp2, "robot": "three-chamber"}, "exp.yaml")
    assert exp.robot == "three-chamber"
    assert experiment_from_dict(experiment_to_dict(exp)) == exp.__class__(**{**exp.__dict__, "source": "config"})
    assert "robot" not in experiment_to_dict(load_experiment("exp2"))  # the paper's files say nothing
    with pytest.raises(UserError, match=r"exp.yaml: robot: three-module has 3 modules"):
        experiment_from_dict({**exp2, "robot": "three-module"}, "exp.yaml")
    with pytest.raises(UserError, match=r"exp.yaml: robot: expected"):
        experiment_from_dict({**exp2, "robot": 3}, "exp.yaml")
    with pytest.raises(UserError, match="--robot: three-chamber has 1 module"):
        with_robot(load_experiment("exp3"), "three-chamber")


def test_a_simulated_plant_builds_the_design() -> None:
    from softbot_cli.plants import make_plant

    plant = make_plant("virtual", 1, robot="three-chamber", mesh="coarse")
    assert plant.n_pairs == 3 and plant.describe()["robot"] == "three-chamber"
    assert sorted(c.chamber for c in plant.mesh.cavities) == [0, 1, 2]
    assert plant.mesh.geometry == load_design("three-chamber").geometry
    hardware = make_plant("hardware", 1, rig="rig-emulated", robot="three-chamber")  # channels 0, 1, 2
    assert hardware.n_pairs == 3 and hardware.channels == (0, 1, 2)  # type: ignore[attr-defined]


@pytest.mark.parametrize("kinematics", ["rigid", "sections"])
def test_three_chamber_ships_its_calibrations(kinematics: str) -> None:
    from softbot_cli.calibration.store import find_calibration

    design = load_design("three-chamber")
    cal = find_calibration(1, kinematics=kinematics, robot=design)
    assert cal.path.name == f"three-chamber-{kinematics}.yaml" and cal.kinematics == kinematics
    # made from the shipped design file as it is, on the experiments' mesh
    assert cal.data["settings"]["robot_sha256"] == design.sha256 and cal.mesh == "medium"
    assert cal.data["settings"]["actuators"] == design.geometry.n_actuators
