"""`softbot run … --plant hardware` end to end against the emulated rig (pressure board + Aurora on
pseudo-terminals, real serial I/O): a normal run writes a log like a virtual run; an injected fault
ends in vented pressures, a closed readable log and exit code 1."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from softbot_cli.cli.main import app
from softbot_cli.logs.mcap import read_log
from softbot_cli.resources import data_dir

pytestmark = pytest.mark.slow  # physics and end-to-end checks: `make test`, not `make test-fast`

ROOT = Path(__file__).resolve().parent.parent


def fast_rig(tmp_path: Path, faults=()) -> Path:
    rig = yaml.safe_load((data_dir("experiments") / "rig-emulated.yaml").read_text())
    rig["emulator"] = {**rig.get("emulator", {}), "physics": "linear", "speed": 20, "faults": list(faults)}
    rig["safety"] = {**rig.get("safety", {}), "ramp_s": 0.5, "max_position_age_s": 2.0}  # a loaded test machine
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(rig))
    return path


def tiny_exp1(tmp_path: Path, hold: int = 4) -> Path:
    cfg = yaml.safe_load((data_dir("experiments") / "exp1.yaml").read_text())
    cfg["protocol"].update(points=[[0, 0, 50], [3, 2, 51], [-2, 3, 52]], hold_steps=hold, repetitions=1)
    path = tmp_path / "exp1-tiny.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_run_against_the_emulated_rig_writes_a_log_like_a_virtual_run(tmp_path):
    out = tmp_path / "hw.mcap"
    r = CliRunner().invoke(
        app,
        [
            "run",
            "exp1",
            "--plant",
            "hardware",
            "--rig",
            str(fast_rig(tmp_path)),
            "--config",
            str(tiny_exp1(tmp_path)),
            "--mesh",
            "coarse",
            "--model-mesh",
            "coarse",
            "--out",
            str(out),
            "--closed-loop",
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    log = read_log(out)
    assert not log.truncated
    assert log.meta["plant"]["kind"] == "hardware"
    for topic in ("/desired", "/measured", "/simulated"):
        assert len(log.messages[topic]) == 12, topic
    for topic in ("/pressure/command", "/pressure/applied"):  # 12 steps, then the board-confirmed vent at 0
        assert len(log.messages[topic]) == 13 and log.messages[topic][-1]["kpa"] == [0.0, 0.0, 0.0], topic
    assert "/truth" not in log.messages or not log.messages["/truth"]  # only virtual plants know the truth
    assert [e["event"] for e in log.messages["/events"][-2:]] == ["vented", "experiment_end"]
    assert log.messages["/events"][-2]["confirmed"] is True
    # the fixed-rate schedule: every step logs its period, lateness and deadline (values are the
    # machine's; only that they are there and consistent is checked here)
    for s in log.messages["/solver"]:
        assert s["period_target_ms"] == pytest.approx(100.0 / 20)  # dt / emulator speed
        assert s["period_ms"] > 0 and s["lateness_ms"] >= 0 and isinstance(s["deadline_missed"], bool)
        assert s["deadline_missed"] == (s["lateness_ms"] > 0)
    timing = json.loads(r.stdout)["timing"]
    assert timing["steps"] == 12 and 0 <= timing["deadline_missed"] <= 12
    assert set(timing["period_ms"]) == {"median", "p99", "max"} == set(timing["jitter_ms"])
    assert timing["period_ms"]["median"] <= timing["period_ms"]["p99"] <= timing["period_ms"]["max"]
    assert set(timing["control_ms"]) == {"median", "p99", "max"}


def test_injected_fault_vents_closes_the_log_and_exits_1(tmp_path):
    out = tmp_path / "fault.mcap"
    rig = fast_rig(tmp_path, faults=["tracker.missing:2.0"])
    r = CliRunner().invoke(
        app,
        [
            "run",
            "exp1",
            "--plant",
            "hardware",
            "--rig",
            str(rig),
            "--config",
            str(tiny_exp1(tmp_path, hold=400)),
            "--mesh",
            "coarse",
            "--model-mesh",
            "coarse",
            "--out",
            str(out),
            "--closed-loop",
        ],
    )
    assert r.exit_code == 1, r.output
    assert "missing" in r.output and "Traceback" not in r.output
    log = read_log(out)
    assert not log.truncated
    events = [e["event"] for e in log.messages["/events"]]
    assert events[-2:] == ["vented", "fault"] and "experiment_end" not in events
    assert log.messages["/events"][-2]["confirmed"] is True  # the board answered the vent
    assert log.messages["/pressure/command"][-1]["kpa"] == [0.0, 0.0, 0.0]


def test_fault_during_a_run_is_vented_on_the_board(tmp_path):
    import pytest

    from softbot_cli.errors import RuntimeFault
    from softbot_cli.experiment.protocol import load_experiment
    from softbot_cli.experiment.runner import RunOptions, run_experiment
    from softbot_cli.plants.hardware import make_hardware_plant

    plant = make_hardware_plant(str(fast_rig(tmp_path, faults=["tracker.missing:2.0"])), 1)
    exp = load_experiment(tiny_exp1(tmp_path, hold=400), "exp1")
    with pytest.raises(RuntimeFault, match="missing"):
        run_experiment(exp, plant, RunOptions(out=tmp_path / "f.mcap", progress=False, mesh="coarse"))
    board = plant.emulator.board
    assert board.vents, "the board emulator recorded no vent"
    sent = board.sent_pressures()
    assert sent and max(max(v) for _, v in sent) <= 250.0
