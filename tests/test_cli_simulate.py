"""`softbot simulate`: JSON and human output of both models, the inverted-element report, and the
bad inputs (exit 2, one line on stderr, nothing on stdout, never a traceback)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cli_fixtures import json_error
from typer.testing import CliRunner

from softbot_cli.cli.main import app
from softbot_cli.mesh.resolve import build_mesh
from softbot_cli.models.system import ForceSystem, MechanicsConfig
from softbot_cli.robot.geometry import RobotGeometry

runner = CliRunner()


@pytest.mark.slow
@pytest.mark.parametrize("model", ["full", "reduced"])
def test_simulate_json_bends_away_from_the_pressurised_pair(model: str) -> None:
    res = runner.invoke(app, ["simulate", "--model", model, "--mesh", "coarse", "--pressure", "60,0,0", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    tip = np.array(data["tip"])
    assert data["model"] == model and data["pressure_kpa"] == [60.0, 0.0, 0.0]
    assert tip[0] < -1.0 and abs(tip[1]) < 1e-2 * abs(tip[0])  # pair 0 bends the tip towards 180°
    assert data["tip_displacement_mm"] == pytest.approx(np.linalg.norm(tip - [0, 0, RobotGeometry().tip_z]))
    assert data["residual"] <= data["tolerance"]
    assert data["inverted_points"] == 0 and 0.5 < data["min_det_F"] < 1.0  # the chamber wall is squeezed


@pytest.mark.slow
def test_simulate_human_output_names_the_tip() -> None:
    res = runner.invoke(app, ["simulate", "--mesh", "coarse", "--pressure", "0,0,0"])
    assert res.exit_code == 0
    assert "tip [mm]:" in res.stdout and "Newton:" in res.stdout and "warning" not in res.stdout


@pytest.mark.slow
@pytest.mark.parametrize(("model", "expected"), [("full", "default"), ("reduced", "the calibration's")])
def test_simulate_default_mesh_is_default_for_full_and_the_calibrations_for_reduced(monkeypatch, model, expected):
    import softbot_cli.calibration.setup as setup_mod
    from softbot_cli.calibration.store import Calibration
    from softbot_cli.experiment import static
    from softbot_cli.mesh import resolve as mesh_resolve

    asked: list[str] = []

    resolve = mesh_resolve.resolve_mesh
    cal = Calibration(Path("cal.yaml"), 29.0, 1, "the calibration's")
    monkeypatch.setattr(setup_mod, "find_calibration", lambda n, path=None, kinematics="rigid", robot=None: cal)
    monkeypatch.setattr(static, "resolve_mesh", lambda n, name, g=None: asked.append(name) or resolve(n, "coarse", g))
    res = runner.invoke(app, ["simulate", "--model", model, "--pressure", "1,0,0", "--json"])
    assert res.exit_code == 0, res.output
    assert asked == [expected] and json.loads(res.stdout)["mesh"] == expected


def test_the_experiment_pipeline_runs_on_the_medium_mesh() -> None:
    import inspect

    from softbot_cli.calibration.fit import calibrate_against_full
    from softbot_cli.calibration.store import find_calibration
    from softbot_cli.campaigns.bench import bench
    from softbot_cli.mesh.presets import EXPERIMENT_MESH
    from softbot_cli.plants import virtual_rig_config

    assert EXPERIMENT_MESH == "medium" and virtual_rig_config().mesh == "medium"  # the shipped rig-virtual
    for n in (1, 2):
        cal = find_calibration(n)
        assert cal.mesh == cal.data["settings"]["mesh"] == "medium" and cal.n_modules == n
        assert cal.data["settings"]["tetrahedra"] == n * 35676  # what medium builds
    for f in (bench, calibrate_against_full):
        assert inspect.signature(f).parameters["mesh"].default == "medium"


def test_jacobians_flag_an_inverted_element() -> None:
    mesh = build_mesh(RobotGeometry(), "coarse")
    system = ForceSystem(mesh, MechanicsConfig(), fibers=False)
    np.testing.assert_allclose(system.jacobians(mesh.nodes), 1.0, rtol=1e-9)
    # reflect one free corner of tet 0 through the plane of the other three: that tet turns inside out
    x = mesh.nodes.copy()
    a, b, c, d = mesh.tets[np.flatnonzero(~np.isin(mesh.tets[:, 0], mesh.fixed))[0]]
    n = np.cross(x[c] - x[b], x[d] - x[b])
    n /= np.linalg.norm(n)
    x[a] -= 2 * np.dot(x[a] - x[b], n) * n
    J = system.jacobians(x)
    assert np.sum(J <= 0) >= 1 and J.min() == pytest.approx(-1.0, rel=1e-9)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--pressure", "10,0"], "expected 3 values (one per pair), got 2"),
        (["--pressure", "10,0,0,0,0,0"], "expected 3 values (one per pair), got 6"),
        (["--modules", "2", "--pressure", "10,0,0"], "expected 6 values (one per pair), got 3"),
        (["--pressure", "10,abc,0"], "'abc' is not a number"),
        (["--pressure", "10,nan,0"], "values must be finite"),
        (["--pressure", "10,-5,0"], "negative pressure -5 kPa"),
        (["--pressure", "300,0,0"], "300 kPa is above the limit of 250 kPa"),
        (["--pressure", "120,0,0", "--max-pressure", "100"], "120 kPa is above the limit of 100 kPa"),
        (["--pressure", "10,0,0", "--mesh", "nonexistent.vtu"], "mesh file nonexistent.vtu: not found"),
        (["--pressure", "10,0,0", "--mesh", "medum"], "unknown mesh preset 'medum'"),
        (["--pressure", "10,0,0", "--young", "-3"], "--young: must be a positive number of kPa"),
        (["--pressure", "10,0,0", "--frames", "5"], "--frames applies to --model reduced only"),
        (["--pressure", "10,0,0", "--export", "out.txt"], "--export: expected a .vtu file name"),
        (["--pressure", "10,0,0", "--solver", "magic"], "--solver: unknown linear solver 'magic'"),
    ],
)
def test_simulate_bad_input_exits_2_with_one_line(args: list[str], message: str, run_main) -> None:
    code, out, err = run_main("simulate", "--mesh", "coarse", *args, "--json")
    assert code == 2 and message in json_error(out, 2)["error"]
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_simulate_malformed_mesh_file_exits_2(tmp_path: Path, run_main) -> None:
    bad = tmp_path / "robot.vtu"
    bad.write_text("<VTKFile> truncated")
    code, out, err = run_main("simulate", "--mesh", str(bad), "--pressure", "10,0,0", "--json")
    assert code == 2 and json_error(out, 2)
    assert f"mesh file {bad}: cannot read" in err and err.count("\n") == 1


@pytest.mark.slow
def test_simulate_reports_each_load_step_on_stderr_unless_quiet(run_main) -> None:
    code, out, err = run_main("simulate", "--mesh", "coarse", "--pressure", "0,120,0", "--json")
    assert code == 0 and json.loads(out)["pressure_kpa"] == [0.0, 120.0, 0.0]
    lines = err.splitlines()
    assert [ln.split(":")[0] for ln in lines] == ["load step 1/3", "load step 2/3", "load step 3/3"]
    assert lines[-1].startswith("load step 3/3: 0, 120, 0 kPa, ")
    code, out, err = run_main("simulate", "--mesh", "coarse", "--pressure", "0,120,0", "--json", "--quiet")
    assert code == 0 and err == ""


@pytest.mark.slow
def test_simulate_exports_the_deformed_mesh(tmp_path: Path) -> None:
    import meshio  # noqa: PLC0415

    target = tmp_path / "bent.vtu"
    res = runner.invoke(
        app, ["simulate", "--mesh", "coarse", "--pressure", "0,0,60", "--json", "--quiet", "--export", str(target)]
    )
    assert res.exit_code == 0
    data = json.loads(res.stdout)
    assert data["export"] == str(target)
    out = meshio.read(target)
    rest = build_mesh(RobotGeometry(), "coarse")
    u = out.point_data["displacement"]
    np.testing.assert_allclose(out.points, rest.nodes + u, atol=1e-9)
    tip = rest.tip_nodes()
    np.testing.assert_allclose((rest.nodes + u)[tip].mean(axis=0), data["tip"], atol=1e-6)
    assert np.all(u[rest.fixed] == 0.0)
