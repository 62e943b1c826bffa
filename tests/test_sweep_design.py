"""Design sweeps: `robot.*` keys vary a robot description file; every point's design is checked
before any run, written to OUT/robots/, calibrated against its full FEM by its first run, and
driven as any run (its /meta records it); `base.reach` adds the controller model's reach."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from cli_fixtures import json_error
from typer.testing import CliRunner

from softbot_cli.campaigns.sweep import expand, load_sweep
from softbot_cli.cli.main import app
from softbot_cli.logs.mcap import read_log
from softbot_cli.robot.description import load_design

runner = CliRunner()
KEY = "robot.modules[0].chambers.circle_radius_mm"
TINY_EXPERIMENT = {
    "experiment": "exp1",
    "protocol": {"points": [[0, 0, 50], [3, 0, 51]], "hold_steps": 2, "repetitions": 1},
}


def write_sweep(folder: Path, parameters: dict[str, Any], **base: Any) -> Path:
    (folder / "tiny.yaml").write_text(yaml.safe_dump(TINY_EXPERIMENT))
    doc = {
        "name": "design",
        "base": {
            "experiment": "tiny.yaml",
            "robot": "three-chamber",
            "plant": "reduced",
            "loop": "closed",
            "mesh": "coarse",
            "controller_model": "plain",
            **base,
        },
        "parameters": parameters,
    }
    path = folder / "sweep.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def dry_run(path: Path, out: Path) -> Any:
    return runner.invoke(app, ["sweep", str(path), "--dry-run", "--out", str(out), "--json"])


def test_a_two_point_design_sweep_plans_one_design_per_point(tmp_path: Path) -> None:
    path = write_sweep(tmp_path, {KEY: [4.0, 4.3]})
    result = dry_run(path, tmp_path / "out")
    assert result.exit_code == 0, result.output
    plan = json.loads(result.stdout)
    names = [r["robot"] for r in plan["index"]]
    assert len(set(names)) == 2 and all(n.startswith("three-chamber-") for n in names)
    assert not (tmp_path / "out").exists()  # a dry run writes nothing
    specs = expand(load_sweep(path, tmp_path / "out"))
    for spec, radius in zip(specs, (4.0, 4.3)):
        assert spec.robot is not None and spec.robot["modules"][0]["chambers"]["circle_radius_mm"] == radius
        assert (
            spec.experiment["robot"]
            == spec.robot_file
            == str(tmp_path / "out" / "robots" / f"{spec.robot['name']}.yaml")
        )
        assert spec.calibration == str(tmp_path / "out" / "calibration" / f"{spec.robot['name']}-rigid.yaml")
    # the same design is the same point: the shipped radius gives the shipped design's content
    base = load_design("three-chamber")
    same = expand(load_sweep(write_sweep(tmp_path, {KEY: [4.0]}), tmp_path / "out"))[0]
    assert same.robot is not None
    assert {k: v for k, v in same.robot.items() if k != "name"} == {
        k: v for k, v in json.loads(json.dumps(_plain(base))).items() if k not in ("name", "notes")
    }
    assert specs[0].hash == same.hash and specs[1].hash != same.hash


def _plain(design: Any) -> dict[str, Any]:
    from softbot_cli.config import to_dict

    return to_dict(design.spec)


def test_a_bad_design_is_reported_with_its_key_before_any_run(tmp_path: Path) -> None:
    err = json_error(dry_run(write_sweep(tmp_path, {KEY: [4.0, 4.5]}), tmp_path / "out").stdout, 2)["error"]
    assert f"run-0001 ({KEY} = 4.5): robot: modules[0].chambers.circle_radius_mm: m0.c0:" in err
    assert "wall to the outer surface" in err
    err = json_error(dry_run(write_sweep(tmp_path, {"robot.modules[0].chambers.radius": [4.0]}), tmp_path).stdout, 2)
    assert "unknown key 'robot.modules[0].chambers.radius'" in err["error"]
    err = json_error(dry_run(write_sweep(tmp_path, {"robot.fibers.stiffness_n_per_mm": [-1.0]}), tmp_path).stdout, 2)
    assert "robot: fibers.stiffness_n_per_mm: must be ≥ 0" in err["error"]
    err = json_error(dry_run(write_sweep(tmp_path, {KEY: [4.0]}, robot="three-module"), tmp_path).stdout, 2)
    assert "base.robot" in err["error"] and "three-module has 3 modules" in err["error"]


@pytest.mark.slow
def test_a_design_point_runs_with_its_own_calibration_and_reach(tmp_path: Path) -> None:
    path = write_sweep(tmp_path, {KEY: [4.2]}, reach=True)
    out = tmp_path / "out"
    result = runner.invoke(app, ["sweep", str(path), "--out", str(out), "--workers", "1", "--json", "--no-progress"])
    assert result.exit_code == 0, result.output
    entry = yaml.safe_load((out / "index.yaml").read_text())["runs"][0]
    assert entry["status"] == "ok", entry
    (robot_file,) = (out / "robots").glob("three-chamber-*.yaml")
    design = load_design(robot_file)
    assert design.spec.modules[0].chambers.circle_radius_mm == 4.2
    cal = yaml.safe_load((out / "calibration" / f"{design.name}-rigid.yaml").read_text())
    assert cal["settings"]["robot"] == design.name and cal["settings"]["mesh"] == "coarse"
    assert cal["settings"]["robot_content_sha256"] == design.content_sha256
    meta = read_log(out / entry["log"]).meta
    assert meta["robot"]["name"] == design.name and meta["robot"]["content"] == robot_file.read_text()
    assert meta["model"]["young_kpa"] == cal["young_kpa"]  # the controller model: the point's calibration
    # the reduced plant: the point's calibration too
    assert f"{design.name}-rigid.yaml" in meta["plant"]["young_source"]
    reach = entry["reach"]
    assert reach["z_mm"] == 50.0 and reach["axis_low_mm"] == pytest.approx(50.0, abs=0.5)  # at rest: the tip
    assert reach["axis_high_mm"] > reach["axis_low_mm"] + 5.0  # every chamber at p_max elongates it
    assert 0.0 < reach["r_outer_min_mm"] <= reach["r_outer_max_mm"] and reach["directions"] == 8
    header = (out / "index.csv").read_text().splitlines()[0].split(",")
    assert "reach.r_outer_max_mm" in header and KEY in header
