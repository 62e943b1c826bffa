"""`softbot build`: JSON and human output, export, exit codes and one-line errors."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest
from cli_fixtures import json_error
from typer.testing import CliRunner

from softbot_cli.cli.main import app
from softbot_cli.mesh.io import load_mesh
from softbot_cli.mesh.presets import PRESETS
from softbot_cli.mesh.resolve import build_mesh
from softbot_cli.mesh.tetmesh import tet_volumes
from softbot_cli.robot.geometry import RobotGeometry

runner = CliRunner()


@pytest.mark.parametrize("modules", [1, 2])
def test_build_json_reports_the_mesh(modules: int) -> None:
    result = runner.invoke(app, ["build", "--modules", str(modules), "--mesh", "coarse", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    geom = RobotGeometry(n_modules=modules)
    mesh = build_mesh(geom, "coarse")
    assert data["nodes"] == mesh.n_nodes
    assert data["tetrahedra"] == len(mesh.tets)
    assert data["cavities"] == 6 * modules
    assert data["pairs"] == 3 * modules
    assert data["frames"] == len(geom.frame_z())
    assert data["fibers"] == len(mesh.fibers)
    assert data["fixed_nodes"] == len(mesh.fixed)
    assert data["mesh"] == "coarse" and data["source"] == "preset" and data["export"] is None
    assert data["preset"] == dataclasses.asdict(PRESETS["coarse"])
    assert 0 < data["quality_min"] <= data["quality_max"] <= 1
    assert abs(data["volume_mm3"] - tet_volumes(mesh.nodes, mesh.tets).sum()) < 1e-6


def test_build_human_table_and_export(tmp_path: Path) -> None:
    out = tmp_path / "robot.vtu"
    result = runner.invoke(app, ["build", "--mesh", "coarse", "--export", str(out)])
    assert result.exit_code == 0, result.output
    lines = result.stdout.strip().splitlines()
    heads = [re.match(r"^(\S+(?: \S+)*)\s{2,}", line) for line in lines]
    assert all(heads) and len({h.end() for h in heads}) == 1  # one aligned value column
    table = {h.group(1): line[h.end() :] for h, line in zip(heads, lines)}
    mesh = build_mesh(RobotGeometry(), "coarse")
    assert table["tetrahedra"] == f"{len(mesh.tets)} (linear)"
    assert table["cavities"] == "6" and table["pairs"] == "3" and table["export"] == str(out)
    # the exported file is a mesh `build --mesh FILE` accepts with the same counts
    loaded = load_mesh(out, RobotGeometry())
    assert np.array_equal(loaded.tets, mesh.tets)
    again = json.loads(runner.invoke(app, ["build", "--mesh", str(out), "--json"]).stdout)
    assert again["source"] == "file" and again["tetrahedra"] == len(mesh.tets) and again["fibers"] == len(mesh.fibers)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--mesh", "nonexistent.vtu"], "mesh file nonexistent.vtu: not found"),
        (["--mesh", "medum"], "unknown mesh preset 'medum'"),
        (["--modules", "3", "--mesh", "coarse"], "--modules must be 1 or 2"),
    ],
)
def test_build_bad_input_exits_2_with_one_line(args: list[str], message: str, run_main) -> None:
    code, out, err = run_main("build", *args, "--json")
    assert code == 2
    assert message in json_error(out, 2)["error"]
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_build_unreadable_file_exits_2_and_keeps_stdout_clean(tmp_path: Path, run_main) -> None:
    bad = tmp_path / "bad.vtu"
    bad.write_text("not a mesh")
    code, out, err = run_main("build", "--mesh", str(bad), "--json")
    assert code == 2 and json_error(out, 2)["error"] in err
    assert f"mesh file {bad}: cannot read" in err and err.count("\n") == 1


def test_build_export_to_missing_directory_exits_2(tmp_path: Path, run_main) -> None:
    target = tmp_path / "no" / "such" / "dir" / "m.vtu"
    code, out, err = run_main("build", "--mesh", "coarse", "--export", str(target), "--json")
    assert code == 2 and json_error(out, 2) and "does not exist" in err and err.count("\n") == 1


def test_build_success_through_main(run_main) -> None:
    code, out, err = run_main("build", "--mesh", "coarse", "--json")
    assert code == 0 and err == ""
    assert json.loads(out)["tetrahedra"] == len(build_mesh(RobotGeometry(), "coarse").tets)


@pytest.mark.slow
def test_build_quadratic_mesh_and_reduced_model_refusal(run_main) -> None:
    data = json.loads(runner.invoke(app, ["build", "--mesh", "coarse:order=2", "--json"]).stdout)
    linear = build_mesh(RobotGeometry(), "coarse")
    assert data["order"] == 2 and data["tetrahedra"] == len(linear.tets) and data["nodes"] > 6 * linear.n_nodes
    # curved walls: the solid loses the chambers' and lumen's circle segments and gains the outer wall's
    assert abs(data["volume_mm3"] / tet_volumes(linear.nodes, linear.tets).sum() - 1) < 0.03
    code, out, err = run_main(
        "simulate",
        "--model",
        "reduced",
        "--mesh",
        "coarse:order=2",
        "--pressure",
        "100,0,0",
        "--json",
    )
    assert code == 2 and json_error(out, 2) and "linear-tetrahedra mesh" in err and err.count("\n") == 1
