"""Designs other than the paper's through the pipeline (docs/robots.md §4): `three-chamber`,
`three-module` and `four-chamber` calibrated on `coarse`, their reduced models found by the search
path, one closed-loop lap on the reduced plant each."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from softbot_cli.cli.main import app
from softbot_cli.logs.mcap import read_log
from softbot_cli.resources import EXPERIMENTS, ROBOTS, data_dir

pytestmark = pytest.mark.slow

runner = CliRunner()

#: the median tip error of a short C80 lap (60 steps) of the three-module robot on coarse (1.97 mm measured)
TRACKS_C80_COARSE_MM = 2.5


def calibrate_in_folder(factory: pytest.TempPathFactory, design: str) -> Iterator[tuple[Path, dict[str, Any]]]:
    """A folder whose ./calibration/ holds `design`'s calibration on coarse (the cwd while the
    module's tests run), and what `softbot calibrate` printed."""
    folder = factory.mktemp(Path(design).stem)
    old = os.getcwd()
    os.chdir(folder)
    try:
        result = runner.invoke(app, ["calibrate", "--robot", design, "--mesh", "coarse", "--json"])
        assert result.exit_code == 0, result.output
        yield folder, json.loads(result.stdout)
    finally:
        os.chdir(old)


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, dict[str, Any]]]:
    yield from calibrate_in_folder(tmp_path_factory, "three-chamber")


def test_calibrate_writes_the_designs_own_calibration(calibrated: tuple[Path, dict[str, Any]]) -> None:
    folder, r = calibrated
    path = folder / "calibration" / "three-chamber-rigid.yaml"
    assert r["file"] == "calibration/three-chamber-rigid.yaml" and path.is_file()
    doc = yaml.safe_load(path.read_text())
    design = (data_dir(ROBOTS) / "three-chamber.yaml").read_bytes()
    assert doc["settings"]["robot"] == "three-chamber" and doc["settings"]["actuators"] == 3
    assert doc["settings"]["robot_sha256"] == hashlib.sha256(design).hexdigest()
    assert doc["settings"]["cases_kpa"] == {
        "elongation_all_pairs_100kpa": [100.0, 100.0, 100.0],
        "one_pair_200kpa": [200.0, 0.0, 0.0],
        "two_pairs_150kpa": [150.0, 150.0, 0.0],
    }
    # chamber-0 at 0° alone bends the tip towards −x; chambers 0 and 1 (0°, 120°) towards 240°
    one, two = (np.array(doc["targets_mm"][k]) for k in ("one_pair_200kpa", "two_pairs_150kpa"))
    assert one[0] < -5 and abs(one[1]) < 0.1 * abs(one[0])
    assert np.degrees(np.arctan2(two[1], two[0])) % 360 == pytest.approx(240.0, abs=3.0)
    # the rigid sections stiffen the reduced model: its E is below the full FEM's, and the fit helps every test
    assert 0 < r["young_kpa"] < 100.0 and r["converged"]
    for case, before in r["errors_before_mm"].items():
        assert r["errors_after_mm"][case] < before


def test_the_reduced_model_takes_the_designs_calibration(calibrated: tuple[Path, dict[str, Any]]) -> None:
    folder, r = calibrated
    doc = yaml.safe_load((folder / "calibration" / "three-chamber-rigid.yaml").read_text())
    result = runner.invoke(
        app, ["simulate", "--robot", "three-chamber", "--model", "reduced", "-p", "200,0,0", "--quiet", "--json"]
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["robot"] == "three-chamber" and out["young_kpa"] == pytest.approx(doc["young_kpa"])
    # the calibration's own record of this test: |reduced tip − full FEM tip|
    err = float(np.linalg.norm(np.array(out["tip"]) - doc["targets_mm"]["one_pair_200kpa"]))
    assert err == pytest.approx(doc["errors_after_mm"]["one_pair_200kpa"], abs=1e-5)
    # the paper's robot does not take it
    paper = runner.invoke(
        app, ["simulate", "--model", "reduced", "-p", "0,0,0", "--calibration", "calibration/three-chamber-rigid.yaml"]
    )
    assert paper.exit_code == 2


def test_a_closed_loop_lap_on_the_reduced_plant(calibrated: tuple[Path, dict[str, Any]]) -> None:
    folder, _ = calibrated
    log = folder / "lap.mcap"
    args = ["run", "exp2", "--robot", "three-chamber", "--plant", "reduced", "--mesh", "coarse"]
    args += ["--trajectory", "C30", "--laps", "1", "--controller-model", "plain", "--out", str(log), "--json"]
    # the coarse mesh is stiffer than medium: its model misses C30's radius by about 1 mm at 250 kPa,
    # so the reach check would refuse the path; the closed loop (on the softer Neo-Hookean plant) tracks it
    args += ["--allow-unreachable"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    c30 = summary["trajectories"]["C30"]
    assert c30["n"] == 100 and c30["median_mm"] <= 0.8  # the design's target (docs/robots.md)
    data = read_log(log)
    robot = data.meta["robot"]
    text = (data_dir(ROBOTS) / "three-chamber.yaml").read_text()
    assert robot["name"] == "three-chamber" and robot["content"] == text
    assert robot["sha256"] == hashlib.sha256(text.encode()).hexdigest()
    assert data.meta["plant"]["robot"] == "three-chamber"
    assert data.meta["calibration"]["settings"]["robot"] == "three-chamber"
    commands = np.array([m["kpa"] for m in data.messages["/pressure/command"]])
    assert commands.shape[1] == 3 and np.all(commands >= 0) and np.all(commands <= 250.0)
    # every chamber works around the circle: each is the largest command somewhere on the lap
    assert set(np.argmax(commands[20:], axis=1).tolist()) == {0, 1, 2}


@pytest.fixture(scope="module")
def three_module(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, dict[str, Any]]]:
    yield from calibrate_in_folder(tmp_path_factory, "three-module")


def test_three_module_calibrates_on_coarse(three_module: tuple[Path, dict[str, Any]]) -> None:
    _, r = three_module
    assert r["file"] == "calibration/three-module-rigid.yaml" and r["settings"]["actuators"] == 9
    assert r["settings"]["cases_kpa"]["one_pair_200kpa"] == [200.0] + [0.0] * 8
    assert r["converged"] and 0 < r["young_kpa"] < 100.0
    for case, before in r["errors_before_mm"].items():
        assert r["errors_after_mm"][case] < before
    # the reduced model of nine actuators, from the design's own calibration: pair 8 (module m2,
    # chambers at 210° and 270°) bends the tip towards 60°
    p = ",".join(["0"] * 8 + ["150"])
    sim = runner.invoke(
        app, ["simulate", "--robot", "three-module", "--model", "reduced", "-p", p, "--quiet", "--json"]
    )
    assert sim.exit_code == 0, sim.output
    tip = json.loads(sim.stdout)["tip"]
    assert np.degrees(np.arctan2(tip[1], tip[0])) % 360 == pytest.approx(60.0, abs=3.0)


def test_three_module_closed_loop_lap(three_module: tuple[Path, dict[str, Any]]) -> None:
    """A short C80 lap of the three-module protocol on the reduced plant (coarse): nine pressure
    lines, the tip tracked, both junctions observed by the model, the plant and the log, and the
    report and the 3D scene show all three trackers."""
    folder, _ = three_module
    doc = yaml.safe_load((data_dir(EXPERIMENTS) / "exp3-three-module.yaml").read_text())
    doc["protocol"].update(lead_in_steps=10, trajectories=[{**doc["protocol"]["trajectories"][0], "steps_per_lap": 60}])
    exp = folder / "exp3-short.yaml"
    exp.write_text(yaml.safe_dump(doc, sort_keys=False))
    log = folder / "three-module-lap.mcap"
    args = ["run", "exp3", "--config", str(exp), "--plant", "reduced", "--mesh", "coarse", "--trajectory", "C80"]
    args += ["--laps", "1", "--controller-model", "plain", "--out", str(log), "--json"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    c80 = json.loads(result.stdout)["trajectories"]["C80"]
    assert c80["n"] == 60 and c80["median_mm"] <= TRACKS_C80_COARSE_MM
    data = read_log(log)
    assert data.meta["robot"]["name"] == "three-module" and data.meta["n_modules"] == 3
    commands = np.array([m["kpa"] for m in data.messages["/pressure/command"]])
    assert commands.shape[1] == 9 and np.all(commands >= 0) and np.all(commands <= 250.0)
    for kind in ("simulated", "measured", "truth"):
        for name in ("junction-1", "junction-2"):
            assert len(data.positions[f"/{kind}/{name}"].xyz) == 70
    # the junctions bend out with the tip, in its direction, less far; the model predicts them
    tip, j1, j2 = (data.positions[t].xyz[-30] for t in ("/truth", "/truth/junction-1", "/truth/junction-2"))
    radius = [float(np.linalg.norm(p[:2])) for p in (j1, j2, tip)]
    assert 1.0 < radius[0] < radius[1] < radius[2]
    for p in (j1, j2):
        assert float(np.dot(p[:2], tip[:2])) > 0.0
    # the model's mismatch with the plant (material, efficiencies, tilt) adds up along the body:
    # junction-1's prediction is the closest, then junction-2's, then the tip's
    gap = [
        float(
            np.median(np.linalg.norm(data.positions[f"/truth{t}"].xyz - data.positions[f"/simulated{t}"].xyz, axis=1))
        )
        for t in ("/junction-1", "/junction-2", "")
    ]
    assert 0.0 < gap[0] < gap[1] < gap[2]
    # the 3D scene: a sphere for the tip and one per junction
    spheres = data.messages["/scene/points"][-1]["entities"]
    assert {e["id"]: len(e["spheres"]) for e in spheres} == {"desired": 1, "simulated": 3, "measured": 3, "truth": 3}
    # the report: the design's own rows, no paper column, each junction against the model
    rep = runner.invoke(app, ["report", str(log), "--out", str(folder / "report"), "--json"])
    assert rep.exit_code == 0, rep.output
    rows = {r["quantity"]: r for r in json.loads(rep.stdout)["tables"]["tracking"]}
    assert {"tip", "junction-1", "junction-2"} <= set(rows)
    assert rows["tip"]["median"] == pytest.approx(c80["median_mm"], rel=1e-6) and rows["tip"]["paper_median"] is None
    assert all(r["robot"] == "three-module" for r in rows.values())
    md = (folder / "report" / "report.md").read_text()
    assert "robot three-module" in md and "junction-2 vs model" in md


def test_a_design_written_from_the_docs_runs_end_to_end(tmp_path_factory: pytest.TempPathFactory) -> None:
    """`four-chamber` (written from docs/robots.md alone): calibrated on coarse, one closed-loop lap
    of C30 on the reduced plant with its four actuators, and its report."""
    for folder, r in calibrate_in_folder(tmp_path_factory, "four-chamber"):
        assert r["file"] == "calibration/four-chamber-rigid.yaml" and r["settings"]["actuators"] == 4
        assert r["converged"] and all(r["errors_after_mm"][c] < b for c, b in r["errors_before_mm"].items())
        log = folder / "lap.mcap"
        args = ["run", "exp2", "--robot", "four-chamber", "--plant", "reduced", "--mesh", "coarse", "--trajectory"]
        args += ["C30", "--laps", "1", "--controller-model", "plain", "--allow-unreachable", "--out", str(log)]
        result = runner.invoke(app, [*args, "--json"])
        assert result.exit_code == 0, result.output
        assert json.loads(result.stdout)["trajectories"]["C30"]["median_mm"] <= 1.0
        commands = np.array([m["kpa"] for m in read_log(log).messages["/pressure/command"]])
        assert commands.shape[1] == 4 and set(np.argmax(commands[20:], axis=1).tolist()) == {0, 1, 2, 3}
        report = runner.invoke(app, ["report", str(log), "--out", str(folder / "report"), "--json"])
        assert report.exit_code == 0, report.output
        rep = json.loads(report.stdout)
        tip = [row for row in rep["tables"]["tracking"] if row["quantity"] == "tip"]
        assert [row["trajectory"] for row in tip] == ["C30"] and Path(rep["report_html"]).is_file()
        assert tip[0]["median"] == pytest.approx(json.loads(result.stdout)["trajectories"]["C30"]["median_mm"])
