"""Rig files map board channels to actuators (`channels:`): checked against the board and the
robot, honoured by the plant and by the emulated board and tracker."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from test_hw_plant import fast_rig

from softbot_cli.config import from_dict
from softbot_cli.errors import UserError
from softbot_cli.plants import make_plant
from softbot_cli.plants.hardware.emulators import linear_physics
from softbot_cli.plants.hardware.plant import HardwarePlant
from softbot_cli.plants.hardware.rig import RigConfig, actuator_channels, load_rig
from softbot_cli.resources import ROBOTS, data_dir
from softbot_cli.robot.description import load_design

PAPER = ["pair-0", "pair-1", "pair-2"]


def _rig(channels: dict[str, Any] | None = None, **board: Any) -> RigConfig:
    doc = fast_rig(board=board) if board else fast_rig()
    if channels is not None:
        doc["channels"] = channels
    return from_dict(RigConfig, doc, "rig.yaml")


def _refused(channels: dict[str, Any], key: str, **board: Any) -> str:
    with pytest.raises(UserError) as e:
        _rig(channels, **board)
    msg = str(e.value)
    assert msg.startswith(f"rig.yaml: {key}: ") and "\n" not in msg, msg
    return msg


def test_without_a_map_actuator_k_is_channel_k() -> None:
    assert actuator_channels(_rig(), PAPER, "paper-1module") == (0, 1, 2)
    for name in ("rig-emulated", "rig-example"):
        assert load_rig(name).channels == {}  # the shipped rigs: the board's order


def test_a_map_gives_each_actuator_its_channel() -> None:
    rig = _rig({"pair-0": 4, "pair-1": 0, "pair-2": 2})
    assert actuator_channels(rig, PAPER, "paper-1module") == (4, 0, 2)


def test_bad_maps_name_the_key() -> None:
    assert "channel 6 is out of range" in _refused({"pair-0": 6}, "channels.pair-0")
    assert "board has channels 0 … 3" in _refused({"pair-0": 4}, "channels.pair-0", n_channels=4)
    assert "out of range" in _refused({"pair-1": -1}, "channels.pair-1")
    assert "channel 1 is already pair-0's" in _refused({"pair-0": 1, "pair-2": 1}, "channels.pair-2")
    assert "expected an integer" in _refused({"pair-0": 1.5}, "channels.pair-0")
    with pytest.raises(UserError, match=r"rig.yaml: channels.pair-9: the robot paper-1module has no actuator 'pair-9'"):
        actuator_channels(_rig({"pair-9": 0}), PAPER, "paper-1module", "rig.yaml")
    with pytest.raises(UserError, match=r"rig.yaml: channels: actuator 'pair-2' of the robot paper-1module has no"):
        actuator_channels(_rig({"pair-0": 0, "pair-1": 1}), PAPER, "paper-1module", "rig.yaml")


def test_a_robot_with_more_actuators_than_channels_is_refused(tmp_path: Path) -> None:
    robot = data_dir(ROBOTS) / "four-chamber.yaml"
    rig = fast_rig(board={"n_channels": 3})
    rig_file = tmp_path / "rig.yaml"
    rig_file.write_text(yaml.safe_dump(rig))
    with pytest.raises(
        UserError,
        match=r"rig.yaml: board.n_channels: 3 channels cannot drive the 4 actuators of the robot four-chamber",
    ):
        make_plant("hardware", 1, rig=str(rig_file), robot=str(robot))


def test_the_plant_and_the_emulator_honour_the_map() -> None:
    """Actuator k's set-point goes out on its board channel, its applied pressure is read back
    from there, and the emulated robot bends as the actuator (not the channel) says."""
    physics = linear_physics(1)
    plant = HardwarePlant(_rig({"pair-0": 5, "pair-1": 3, "pair-2": 0}), 1, physics=physics)
    assert plant.describe()["channels"] == {"pair-0": 5, "pair-1": 3, "pair-2": 0}
    try:
        plant.start()
        cmd = np.array([100.0, 0.0, 40.0])
        for _ in range(6):
            m = plant.step(cmd, 0.02)
        assert plant.emulator is not None
        sent = plant.emulator.board.received[-1].values_kpa
        assert sent == pytest.approx([40.0, 0.0, 0.0, 0.0, 0.0, 100.0])
        assert m.applied_kpa == pytest.approx(cmd, abs=0.05)
        assert m.tip == pytest.approx(physics(cmd)[0], abs=0.02)
    finally:
        plant.close()


def test_a_design_runs_on_the_emulated_rig_by_its_channel_map(tmp_path: Path) -> None:
    rig = yaml.safe_load((data_dir("experiments") / "rig-emulated.yaml").read_text())
    rig["channels"] = {"chamber-0": 2, "chamber-1": 4, "chamber-2": 0}
    rig_file = tmp_path / "rig.yaml"
    rig_file.write_text(yaml.safe_dump(rig))
    plant = make_plant("hardware", 1, rig=str(rig_file), robot="three-chamber")
    assert isinstance(plant, HardwarePlant)
    assert plant.n_pairs == 3 and plant.channels == (2, 4, 0) and plant.robot == load_design("three-chamber")
    assert plant.describe()["robot"] == "three-chamber"
    rig["channels"] = {"pair-0": 0}
    rig_file.write_text(yaml.safe_dump(rig))
    with pytest.raises(UserError, match=r"channels.pair-0: the robot three-chamber has no actuator 'pair-0'"):
        make_plant("hardware", 1, rig=str(rig_file), robot="three-chamber")


@pytest.mark.slow
def test_a_design_tracks_in_closed_loop_on_the_emulated_rig(tmp_path: Path) -> None:
    """three-chamber on regulators 4, 0, 2 of the emulated rig (its physics: the design's reduced
    rig): the closed loop runs on the mapped channels and drives every chamber."""
    from typer.testing import CliRunner

    from softbot_cli.cli.main import app
    from softbot_cli.logs.mcap import read_log

    rig = yaml.safe_load((data_dir("experiments") / "rig-emulated.yaml").read_text())
    rig["emulator"].update(speed=20)
    rig["safety"].update(ramp_s=0.5, max_position_age_s=2.0)  # a loaded machine delays replies
    rig["channels"] = {"chamber-0": 4, "chamber-1": 0, "chamber-2": 2}
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(rig))
    exp = yaml.safe_load((data_dir("experiments") / "exp1.yaml").read_text())
    exp["protocol"].update(points=[[0, 0, 50], [3, 2, 51]], hold_steps=10, repetitions=1)
    (tmp_path / "exp1.yaml").write_text(yaml.safe_dump(exp))
    log = tmp_path / "run.mcap"
    args = ["run", "exp1", "--plant", "hardware", "--rig", str(tmp_path / "rig.yaml"), "--robot", "three-chamber"]
    args += ["--config", str(tmp_path / "exp1.yaml"), "--model-mesh", "coarse", "--out", str(log)]
    result = CliRunner().invoke(app, [*args, "--closed-loop", "--no-progress", "--json"])
    assert result.exit_code == 0, result.output
    meta = read_log(log).meta
    assert meta["plant"]["channels"] == {"chamber-0": 4, "chamber-1": 0, "chamber-2": 2}
    assert meta["plant"]["robot"] == "three-chamber"
    summary = json.loads(result.stdout)
    assert summary["fault"] is None
    # every chamber is driven, through its own channel (test_the_plant_and_the_emulator_honour_the_map
    # checks the channels one by one); how closely the tip tracks depends on the emulated rig's
    # timing on a loaded machine, so it is not asserted here
    applied = np.array([m["kpa"] for m in read_log(log).messages["/pressure/applied"]])
    assert applied.shape[1] == 3 and np.all(np.ptp(applied, axis=0) > 10.0)


def test_hw_check_reports_the_map_of_the_robot_on_the_rig(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from softbot_cli.cli.main import app

    rig = yaml.safe_load((data_dir("experiments") / "rig-emulated.yaml").read_text())
    rig["emulator"].update(physics="linear")
    rig["channels"] = {"chamber-0": 2, "chamber-1": 4, "chamber-2": 0}
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(rig))
    runner = CliRunner()
    result = runner.invoke(app, ["hw", "check", "--rig", str(path), "--robot", "three-chamber", "--json"])
    assert result.exit_code == 0, result.output
    r = json.loads(result.stdout)
    assert r["robot"] == "three-chamber" and r["channels"] == {"chamber-0": 2, "chamber-1": 4, "chamber-2": 0}
    assert r["vented"] and r["n_modules"] == 1
    result = runner.invoke(app, ["hw", "check", "--rig", str(path), "--json"])  # the paper's robot: no chamber-0
    assert result.exit_code == 2 and "channels.chamber-0: the robot paper-2module has no actuator" in result.output
