"""`--robot` on identify, bench and workspace: the design resolved as every command resolves it
(cli/common.robot_and_modules), its calibration, a one-line error (exit 2) for what cannot run."""

from __future__ import annotations

import json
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


def _error(args: list[str]) -> str:
    result = runner.invoke(app, [*args, "--json"])
    assert result.exit_code == 2, result.output
    return json_error(result.stdout, 2)["error"]


# --- workspace ------------------------------------------------------------------------------


def test_workspace_of_a_design_uses_its_calibrated_model() -> None:
    args = ["workspace", "--z", "52", "--rays", "4", "--json"]
    three = json.loads(runner.invoke(app, [*args, "--robot", "three-chamber"]).stdout)
    paper = json.loads(runner.invoke(app, args).stdout)
    assert three["robot"] == "three-chamber" and "robot" not in paper
    assert three["axis_z_mm"] != paper["axis_z_mm"]  # another robot: another elongation at p_max
    same = json.loads(runner.invoke(app, [*args, "--robot", "paper-1module"]).stdout)
    assert {k: v for k, v in same.items() if k != "robot"} == paper  # the paper's file is the paper's robot


def test_workspace_refuses_a_robot_it_does_not_have() -> None:
    assert "three-chamber has 1 module" in _error(["workspace", "--robot", "three-chamber", "--modules", "2"])
    assert "--modules: must be 1 or 2" in _error(["workspace", "--modules", "3"])
    assert "nope" in _error(["workspace", "--robot", "nope"])


# --- bench ----------------------------------------------------------------------------------


def test_bench_table2_runs_a_design() -> None:
    result = runner.invoke(
        app,
        ["bench", "table2", "--robot", "three-chamber", "--steps", "2", "--mesh", "coarse"]
        + ["--solver", "superlu", "--quiet", "--json"],
    )
    assert result.exit_code == 0, result.output
    r = json.loads(result.stdout)
    design = load_design("three-chamber")
    assert r["robot"] == {"name": design.name, "file": str(design.path), "sha256": design.sha256}
    cal = find_calibration(1, robot=design)
    assert r["models"]["reduced"]["young_kpa"] == cal.young_kpa
    assert r["models"]["reduced"]["young_source"] == str(cal.path)
    assert r["mesh"]["nodes"] != 1456  # the design's coarse mesh, not the paper robot's


def test_bench_options_with_a_design_are_checked() -> None:
    assert "three-module has 3 modules" in _error(["bench", "table2", "--robot", "three-module"])
    assert "three-module has 3 modules" in _error(["bench", "plant", "--robot", "three-module"])
    assert "three-chamber has 1 module" in _error(["bench", "scaling", "--robot", "three-chamber", "--modules", "2"])
    err = _error(["bench", "control", "--robot", "three-chamber", "--rig-repetitions", "2"])
    assert err.startswith("--rig-repetitions:") and "paper's robot, not three-chamber" in err
    err = _error(["bench", "control", "--robot", "three-chamber", "--modules", "1", "--modules", "2"])
    assert err.startswith("--modules:")
    # three modules: timed on an experiment file of the design's (--config), whose module count it has
    assert "or --config" in _error(["bench", "control", "--robot", "three-module"])
    err = _error(["bench", "control", "--robot", "three-module", "--config", "exp2"])
    assert err == "--config: exp2 is not a trajectory experiment of 3 module(s)"
    assert "nope" in _error(["bench", "--robot", "nope"])


def test_bench_control_times_the_design_model(monkeypatch: pytest.MonkeyPatch) -> None:
    import softbot_cli.campaigns.controlbench as cb

    seen: dict[str, Any] = {}

    def fake(modules: tuple[int, ...], steps: int, mesh: str, **kw: Any) -> dict[str, Any]:
        seen.update(modules=modules, **kw)
        return {"benchmark": "control_step", "results": {}}

    monkeypatch.setattr(cb, "control_bench", fake)
    monkeypatch.setattr(cb, "human", lambda r: "ok")
    assert runner.invoke(app, ["bench", "control", "--robot", "three-chamber"]).exit_code == 0
    assert seen["modules"] == (1,) and seen["rig_repetitions"] == 0 and seen["robot"].name == "three-chamber"
    assert runner.invoke(app, ["bench", "control", "--robot", "paper-2module"]).exit_code == 0
    assert seen["modules"] == (2,) and seen["rig_repetitions"] == 2  # the paper's robot: the emulated rig too
    assert runner.invoke(app, ["bench", "control"]).exit_code == 0
    assert seen["modules"] == (1, 2) and seen["robot"] is None


# --- identify -------------------------------------------------------------------------------

SHORT_PROTOCOL = {
    "experiment": "identify",
    "protocol": {
        "one_module": {
            "hold_steps": 2,
            "sample_steps": 1,
            "step_high_kpa": 150.0,
            "holds_kpa": [[80, 80, 0], [0, 80, 80], [80, 0, 80], [180, 60, 60]],
        }
    },
}


@pytest.mark.slow
def test_identify_a_design_writes_a_calibration_of_it(tmp_path: Path) -> None:
    proto = tmp_path / "short.yaml"
    proto.write_text(yaml.safe_dump(SHORT_PROTOCOL))
    cal, log = tmp_path / "cal.yaml", tmp_path / "id.mcap"
    base = ["identify", "--plant", "reduced", "--mesh", "coarse", "--model-mesh", "coarse", "--config", str(proto)]
    result = runner.invoke(app, [*base, "--robot", "three-chamber", "--out", str(cal), "--log", str(log), "--json"])
    assert result.exit_code == 0, result.output
    r = json.loads(result.stdout)
    assert len(r["pair_gains"]) == 3 and len(r["actuators"]["tau_s"]) == 3
    design = load_design("three-chamber")
    settings = yaml.safe_load(cal.read_text())["settings"]
    assert settings["robot"] == "three-chamber" and settings["robot_content_sha256"] == design.content_sha256
    assert find_calibration(1, cal, robot=design).pair_gains == tuple(r["pair_gains"])
    with pytest.raises(UserError, match="for the robot three-chamber, not paper-1module"):
        find_calibration(1, cal)
    # the log is fitted with the model of the robot it ran, and with no other
    err = _error([*base[:1], "--from-log", str(log), "--out", str(tmp_path / "other.yaml")])
    assert err.startswith("--from-log:") and "ran three-chamber" in err and "--robot three-chamber" in err


def test_identify_refuses_a_design_the_protocol_does_not_fit(tmp_path: Path) -> None:
    err = _error(["identify", "--plant", "reduced", "--robot", "four-chamber", "--out", str(tmp_path / "c.yaml")])
    assert err.startswith("--robot: four-chamber has 4 actuators") and "3 pressures per hold" in err
    assert not (tmp_path / "c.yaml").exists()
    err = _error(["identify", "--plant", "reduced", "--robot", "three-module"])
    assert "three-module has 3 modules" in err


def test_the_scene_colours_a_robot_of_any_actuator_count() -> None:
    from softbot_cli.experiment.scene import _module_colors

    # the paper's three pairs a module: red, green, blue
    assert _module_colors([250.0, 0.0, 125.0], 250.0) == [(1.0, 0.3, 0.3 + 0.7 * 0.5, 1.0)]
    two = _module_colors([250.0, 0.0, 0.0, 0.0, 0.0, 250.0], 250.0, 2)
    assert two == [(1.0, 0.3, 0.3, 1.0), (0.3, 0.3, 1.0, 1.0)]
    # four chambers on one module: chamber 3 shares the red channel with chamber 0
    assert _module_colors([250.0, 0.0, 0.0, 0.0], 250.0, 1) == [(0.3 + 0.7 * 0.5, 0.3, 0.3, 1.0)]
