"""A calibration records the version of the design it was made for (the SHA-256 of the design's
canonical content) and is refused for a changed design of the same name."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml
from cli_fixtures import json_error
from typer.testing import CliRunner

from softbot_cli.calibration.store import find_calibration
from softbot_cli.cli.main import app
from softbot_cli.errors import UserError
from softbot_cli.resources import ROBOTS, data_dir
from softbot_cli.robot.description import load_design

runner = CliRunner()


def _doc(stem: str) -> dict[str, Any]:
    return yaml.safe_load((data_dir(ROBOTS) / f"{stem}.yaml").read_text())


def _write(path: Path, doc: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _calibration(path: Path, **settings: Any) -> Path:
    path.write_text(yaml.safe_dump({"young_kpa": 30.0, "settings": {"modules": 1, "mesh": "coarse", **settings}}))
    return path


def test_the_content_hash_ignores_layout_comments_and_notes(tmp_path: Path) -> None:
    shipped = load_design("three-chamber")
    doc = _doc("three-chamber")
    doc["notes"] = "another text"
    doc["modules"][0]["chambers"]["circle_radius_mm"] = 4  # an int for the float 4.0
    doc["modules"][0]["chambers"].pop("fibers")  # the default, said by omission
    same = load_design(_write(tmp_path / "same.yaml", dict(reversed(list(doc.items())))))
    assert same.sha256 != shipped.sha256  # another file
    assert same.content_sha256 == shipped.content_sha256  # the same design
    doc["modules"][0]["chambers"]["circle_radius_mm"] = 4.1
    assert load_design(_write(tmp_path / "other.yaml", doc)).content_sha256 != shipped.content_sha256
    doc = _doc("three-chamber")
    doc["fibers"]["stiffness_n_per_mm"] = 90.0
    assert load_design(_write(tmp_path / "fibers.yaml", doc)).content_sha256 != shipped.content_sha256


def test_a_calibration_of_a_changed_design_is_refused(tmp_path: Path) -> None:
    shipped = load_design("three-chamber")
    cal = _calibration(
        tmp_path / "cal.yaml",
        robot="three-chamber",
        robot_content_sha256=shipped.content_sha256,
        robot_sha256=shipped.sha256,
        actuators=3,
    )
    assert find_calibration(1, cal, robot=shipped).robot == "three-chamber"
    doc = _doc("three-chamber")
    doc["notes"] = "reworded"
    assert find_calibration(1, cal, robot=load_design(_write(tmp_path / "reworded.yaml", doc))).young_kpa == 30.0
    doc["modules"][0]["chambers"]["inner_diameter_mm"] = 1.9
    changed = load_design(_write(tmp_path / "changed.yaml", doc))
    with pytest.raises(UserError) as e:
        find_calibration(1, cal, robot=changed)
    msg = str(e.value)
    assert str(cal) in msg and "different version of the design three-chamber" in msg
    assert f"softbot calibrate --robot {changed.path} --force" in msg


def test_a_calibration_made_before_content_hashes(tmp_path: Path) -> None:
    """No content hash: the file hash decides when recorded; neither recorded is accepted."""
    shipped = load_design("three-chamber")
    doc = _doc("three-chamber")
    doc["modules"][0]["chambers"]["inner_diameter_mm"] = 1.9
    changed = load_design(_write(tmp_path / "changed.yaml", doc))
    old = _calibration(tmp_path / "old.yaml", robot="three-chamber", robot_sha256=shipped.sha256, actuators=3)
    assert find_calibration(1, old, robot=shipped).young_kpa == 30.0
    with pytest.raises(UserError, match="different version of the design three-chamber"):
        find_calibration(1, old, robot=changed)
    older = _calibration(tmp_path / "older.yaml", robot="three-chamber", actuators=3)
    assert find_calibration(1, older, robot=changed).young_kpa == 30.0


def test_a_changed_paper_design_does_not_take_the_paper_calibration(tmp_path: Path) -> None:
    doc = _doc("paper-1module")
    doc["material"]["young_kpa"] = 80.0
    changed = load_design(_write(tmp_path / "paper-1module.yaml", doc))
    assert not changed.is_paper
    with pytest.raises(UserError, match=r"no calibration for paper-1module .*softbot calibrate --robot paper-1module"):
        find_calibration(1, robot=changed)  # its own calibration, not the shipped reduced-1module.yaml
    with pytest.raises(UserError, match="different version of the design paper-1module"):
        find_calibration(1, find_calibration(1).path, robot=changed)
    # the unchanged paper design takes the shipped calibration, bit for bit the paper's
    assert find_calibration(1, robot=load_design("paper-1module")) == find_calibration(1)


@pytest.mark.parametrize("kinematics", ["rigid", "sections"])
def test_the_shipped_calibrations_record_the_design_version(kinematics: str) -> None:
    design = load_design("three-chamber")
    cal = find_calibration(1, kinematics=kinematics, robot=design)
    assert cal.data["settings"]["robot_content_sha256"] == design.content_sha256


def test_a_bad_recorded_hash_names_the_key(tmp_path: Path) -> None:
    cal = _calibration(tmp_path / "cal.yaml", robot="three-chamber", robot_content_sha256="abc")
    with pytest.raises(UserError, match=r"settings\.robot_content_sha256: must be a SHA-256"):
        find_calibration(1, cal, robot=load_design("three-chamber"))


def test_the_cli_refuses_a_calibration_of_a_changed_design(tmp_path: Path) -> None:
    doc = _doc("three-chamber")
    doc["body"]["lumen_diameter_mm"] = 4.0
    robot = _write(tmp_path / "three.yaml", doc)
    result = runner.invoke(app, ["simulate", "--robot", str(robot), "--model", "reduced", "-p", "0,0,0", "--json"])
    assert result.exit_code == 2
    err = json_error(result.stdout, 2)["error"]
    assert "three-chamber-rigid.yaml" in err and "different version of the design three-chamber" in err
