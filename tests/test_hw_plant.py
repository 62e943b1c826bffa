"""HardwarePlant against the pty emulators: measurements, every injected fault, the safety limits
over a long randomized run, and the `softbot hw check / emulate` commands."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from softbot_cli.cli.main import app
from softbot_cli.config import from_dict
from softbot_cli.errors import RuntimeFault, UserError
from softbot_cli.plants.base import Plant
from softbot_cli.plants.hardware import make_hardware_plant
from softbot_cli.plants.hardware.emulators import linear_physics
from softbot_cli.plants.hardware.plant import HardwarePlant
from softbot_cli.plants.hardware.registration import apply_transform
from softbot_cli.plants.hardware.rig import RigConfig
from softbot_cli.resources import data_dir

ROOT = Path(__file__).resolve().parent.parent
runner = CliRunner()

# tracker -> experiment: rotated 90° about z and shifted, so the conversion is exercised
REG = [[0.0, -1.0, 0.0, 10.0], [1.0, 0.0, 0.0, -20.0], [0.0, 0.0, 1.0, 150.0], [0.0, 0.0, 0.0, 1.0]]


def fast_rig(**over: Any) -> dict[str, Any]:
    rig: dict[str, Any] = {
        "board": {
            "port": "emulated",
            "timeout_s": 0.05,
            "retries": 1,
            "watchdog_ms": 100,
            "max_kpa": 250.0,
            "rate_limit_kpa_per_s": 5000.0,
        },
        "tracker": {"port": "emulated", "timeout_s": 0.1, "retries": 1, "tip": {"port": 1}, "middle": {"port": 2}},
        "registration": REG,
        # positions may be 1 s old: on a loaded test machine only the tested fault may end a run
        "safety": {"max_bad_replies": 2, "tracker_missing_timeout_s": 0.05, "ramp_s": 0.0, "max_position_age_s": 1.0},
        "emulator": {"physics": "linear", "tau_s": 0.005, "sample_hz": 500.0},
    }
    for key, val in over.items():
        rig[key] = {**rig[key], **val} if isinstance(val, dict) else val
    return rig


def make(n_modules: int = 1, **over: Any) -> HardwarePlant:
    return HardwarePlant(from_dict(RigConfig, fast_rig(**over)), n_modules, physics=linear_physics(n_modules))


def test_measurements_follow_the_physics_through_the_registration() -> None:
    plant = make()
    assert isinstance(plant, Plant)
    physics = linear_physics(1)
    try:
        m0 = plant.start()
        assert m0.t == 0.0 and np.allclose(m0.applied_kpa, 0.0)
        assert m0.tip == pytest.approx([0.0, 0.0, 50.0], abs=0.011)
        assert plant.emulator is not None
        # the tracker really reports in its own frame: inverse registration of the experiment position
        assert plant.emulator.tracker.measured["tip"] == pytest.approx([20.0, 10.0, -100.0], abs=1e-9)
        for cmd in ([100.0, 0.0, 0.0], [0.0, 80.0, 40.0], [30.0, 30.5, 30.0]):
            for _ in range(6):
                m = plant.step(np.array(cmd), 0.02)
            assert m.applied_kpa == pytest.approx(cmd, abs=0.05)
            assert m.tip == pytest.approx(physics(np.array(cmd))[0], abs=0.02)
            assert m.middle is None and m.events == []
        assert m.t == pytest.approx(18 * 0.02)
        d = plant.describe()
        assert d["kind"] == d["plant"] == "hardware" and d["board"]["firmware"] == "1.0.0" and d["emulated"]
        assert d["tracker"]["tools"]["tip"] == {"handle": "0A", "port": 1, "channel": 0}
        assert d["rig"]["board"]["max_kpa"] == 250.0 and d["rig"]["registration"] == REG
    finally:
        plant.close()
    emu = plant.emulator
    assert emu.board.vents[-2].reason == "command" and emu.board.vents[-2].had_pressure  # close() vented
    assert emu.stopped and not emu.board.connected
    plant.close()  # idempotent
    with pytest.raises(RuntimeFault):
        plant.step(np.zeros(3), 0.1)


def test_two_modules_measure_the_middle() -> None:
    plant = make(2)
    try:
        plant.start()
        cmd = np.array([0.0, 60.0, 0.0, 40.0, 0.0, 0.0])
        for _ in range(6):
            m = plant.step(cmd, 0.02)
        tip, middle = linear_physics(2)(cmd)
        assert m.tip == pytest.approx(tip, abs=0.02) and m.middle == pytest.approx(middle, abs=0.02)
        assert len(m.applied_kpa) == 6
    finally:
        plant.close()


FAULTS = {
    "board.disconnect": "port lost",
    "board.garbled": "garbled reply",
    "board.bad_crc": "bad CRC",
    "board.slow": "timeout",
    "tracker.disconnect": "port lost",
    "tracker.garbled": "garbled reply",
    "tracker.bad_crc": "bad CRC",
    "tracker.slow": "timeout",
    "tracker.missing": "tip tool missing (missing)",
    "tracker.out_of_volume": "tip tool missing (out_of_volume)",
}


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_every_fault_ends_in_runtime_fault_and_a_vent(fault: str, capsys: pytest.CaptureFixture[str]) -> None:
    plant = make()
    emu = None
    try:
        plant.start()
        emu = plant.emulator
        assert emu is not None
        for _ in range(3):
            plant.step(np.array([60.0, 0.0, 20.0]), 0.01)
        t_fault = emu.board.now()
        emu.inject(fault)
        measurements = []
        with pytest.raises(RuntimeFault) as exc:
            for _ in range(50):
                measurements.append(plant.step(np.array([60.0, 0.0, 20.0]), 0.01))
        message = str(exc.value)
        assert FAULTS[fault] in message
        assert ("vent not confirmed" in message) == fault.startswith("board.")
        if fault in ("tracker.missing", "tracker.out_of_volume"):
            assert measurements and all(m.tip is None for m in measurements)
            assert measurements[0].events[0]["event"] == "tracker_missing"
        if fault == "board.disconnect":  # the host cannot vent: the firmware watchdog must
            time.sleep(0.1 + 0.1)
        after = [v for v in emu.board.vents if v.t >= t_fault]
        assert any(v.had_pressure for v in after), emu.board.vents  # the chambers were vented ...
        if fault == "board.disconnect":
            assert after[0].reason == "watchdog"  # ... by the firmware watchdog, the host being cut off
        else:
            assert any(v.reason == "command" for v in after)  # ... and the host's X reached the board
        assert emu.board.firmware.counts == [0] * 6
        with pytest.raises(RuntimeFault):
            plant.step(np.zeros(3), 0.01)  # a faulted plant stays down
    finally:
        plant.close()
    assert capsys.readouterr().err == ""  # the fault message already said it; close() does not repeat


def test_without_keepalive_a_host_stall_trips_the_board_watchdog() -> None:
    plant = make(safety={"max_step_gap_s": 0.0})
    try:
        plant.start()
        plant.step(np.array([50.0, 0.0, 0.0]), 0.01)
        time.sleep(0.15)  # longer than watchdog_ms = 100
        with pytest.raises(RuntimeFault, match="watchdog vented the chambers: no command for 100 ms"):
            plant.step(np.array([50.0, 0.0, 0.0]), 0.01)
    finally:
        plant.close()
    assert any(v.reason == "watchdog" and v.had_pressure for v in plant.emulator.board.vents)  # type: ignore[union-attr]

    plant = make(safety={"max_step_gap_s": 0.0, "fault_on_watchdog": False})
    try:
        plant.start()
        plant.step(np.array([50.0, 0.0, 0.0]), 0.01)
        time.sleep(0.15)
        m = plant.step(np.array([50.0, 0.0, 0.0]), 0.002)
        assert m.events[0]["event"] == "board_watchdog"
        assert m.applied_kpa[0] == 10.0  # back up from 0 at the rate limit (5000 kPa/s * 2 ms), not a 50 kPa jump
    finally:
        plant.close()


@pytest.mark.slow
def test_keepalive_bridges_a_slow_step_but_not_a_stalled_host() -> None:
    plant = make(safety={"max_step_gap_s": 1.0})
    try:
        plant.start()
        plant.step(np.array([50.0, 0.0, 0.0]), 0.01)
        time.sleep(0.35)  # a slow controller step: 3.5 x watchdog_ms
        m = plant.step(np.array([50.0, 0.0, 0.0]), 0.01)
        assert m.events == [] and m.applied_kpa[0] == 50.0
        assert plant.keepalive_sent >= 5
        emu = plant.emulator
        assert emu is not None and not [v for v in emu.board.vents if v.reason == "watchdog"]
        plant.vent()
        time.sleep(0.1)
        n = len(emu.board.sent_pressures())
        time.sleep(0.1)
        assert len(emu.board.sent_pressures()) == n  # after a vent nothing is re-sent
    finally:
        plant.close()

    plant = make(safety={"max_step_gap_s": 0.1})
    try:
        plant.start()
        plant.step(np.array([50.0, 0.0, 0.0]), 0.01)
        time.sleep(0.4)  # the host "hangs" longer than max_step_gap_s + watchdog_ms
        emu = plant.emulator
        assert emu is not None and any(v.reason == "watchdog" and v.had_pressure for v in emu.board.vents)
        with pytest.raises(RuntimeFault, match="longer than safety.max_step_gap_s = 0.1 s"):
            plant.step(np.array([50.0, 0.0, 0.0]), 0.01)
    finally:
        plant.close()


def test_missing_tool_within_the_timeout_is_an_event_only() -> None:
    plant = make(safety={"tracker_missing_timeout_s": 10.0})
    try:
        plant.start()
        plant.emulator.inject("tracker.missing")  # type: ignore[union-attr]
        m = plant.step(np.array([10.0, 0.0, 0.0]), 0.01)
        assert m.tip is None and m.events[0] == {
            "event": "tracker_missing",
            "tool": "tip",
            "reason": "missing",
            "since_s": pytest.approx(0.01),
        }
        plant.emulator.clear()  # type: ignore[union-attr]
        time.sleep(0.01)
        m = plant.step(np.array([10.0, 0.0, 0.0]), 0.01)
        assert m.tip is not None and m.events == []
    finally:
        plant.close()


@pytest.mark.slow
def test_long_randomized_run_never_exceeds_the_limit_or_the_rate() -> None:
    rng = np.random.default_rng(2024)
    dt, rate, max_kpa, ramp = 0.002, 2000.0, 250.0, 0.2
    # one set-point per step: no keep-alive re-sends (a loaded machine can pause > watchdog/4 between
    # steps; the keep-alive has its own tests), a watchdog no such pause trips; late replies make the
    # client retry the same sequence number, which sent_pressures() counts once
    plant = make(
        board={"rate_limit_kpa_per_s": rate, "watchdog_ms": 5000}, safety={"ramp_s": ramp, "max_step_gap_s": 0.0}
    )
    try:
        plant.start()
        cmd = np.zeros(3)
        for _ in range(300):
            r = rng.random()
            if r < 0.15:
                cmd = rng.uniform(-200.0, 1000.0, 3)  # far above the limit, negative
            elif r < 0.3:
                cmd = np.where(rng.random(3) < 0.5, 0.0, 400.0)  # full jumps
            else:
                cmd = np.clip(cmd + rng.normal(0, 30, 3), -50, 500)
            m = plant.step(cmd, dt)
            assert np.all(m.applied_kpa <= max_kpa) and np.all(m.applied_kpa >= 0)
    finally:
        plant.close()
    sent = plant.emulator.board.sent_pressures()  # type: ignore[union-attr]
    assert plant.keepalive_sent == 0 and len(sent) == 300
    values = np.array([v for _, v in sent])
    assert np.all(values[:, 3:] == 0.0)  # unused channels of the six-channel board stay vented
    assert values.max() <= max_kpa and values.min() >= 0.0
    assert values.max() == max_kpa  # the limit is reached, not just avoided
    steps = np.abs(np.diff(np.vstack([np.zeros(6), values]), axis=0))
    assert steps.max() <= rate * dt + 1e-9
    ceiling = max_kpa * np.minimum(1.0, dt * np.arange(1, 301) / ramp)
    assert np.all(values.max(axis=1) <= ceiling + 1e-9)
    fw_clamped = [c for c in plant.emulator.board.received if c.command == "P" and c.reply.split(" ")[2] != "0"]  # type: ignore[union-attr]
    assert fw_clamped == []  # the firmware clamp was never needed


def test_rig_and_firmware_mismatches() -> None:
    with pytest.raises(UserError, match="tracker.middle"):
        HardwarePlant(from_dict(RigConfig, fast_rig(tracker={"middle": None})), 2)
    with pytest.raises(UserError, match="board.n_channels: 3 channels cannot drive 6"):
        HardwarePlant(from_dict(RigConfig, fast_rig(board={"n_channels": 3})), 2)
    plant = make(emulator={"firmware_max_kpa": 200.0})
    with pytest.raises(RuntimeFault, match="firmware clamps at 200 kPa, below board.max_kpa = 250"):
        plant.start()
    plant.close()
    plant = make()
    plant.start()
    with pytest.raises(RuntimeFault, match="invalid step"):
        plant.step(np.array([1.0, np.nan, 0.0]), 0.01)
    plant.close()
    vents = plant.emulator.board.vents  # type: ignore[union-attr]
    assert vents[-2].reason == "command"  # vented before raising


def test_a_real_port_that_is_absent_is_a_runtime_fault(tmp_path: Path) -> None:
    rig = fast_rig(board={"port": str(tmp_path / "ttyACM9")})
    plant = HardwarePlant(from_dict(RigConfig, rig), 1, physics=linear_physics(1))
    with pytest.raises(RuntimeFault, match=f"pressure board: cannot open {tmp_path / 'ttyACM9'}"):
        plant.start()
    plant.close()


def test_make_hardware_plant_loads_the_rig_file(tmp_path: Path) -> None:
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(fast_rig()))
    plant = make_hardware_plant(str(p), 1, physics=linear_physics(1))
    try:
        assert plant.start().tip == pytest.approx([0, 0, 50], abs=0.011)
        assert plant.describe()["rig_file"] == str(p)
    finally:
        plant.close()
    p.write_text(yaml.safe_dump(fast_rig(board={"watchdog_ms": 5})))
    with pytest.raises(UserError, match="board.watchdog_ms"):
        make_hardware_plant(str(p), 1)


# ----------------------------------------------------------------------------- CLI
def test_hw_check_on_the_emulated_rig_file() -> None:
    r = runner.invoke(app, ["hw", "check", "--rig", "rig-emulated", "--json", "--modules", "1", "--frames", "3"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["board"]["firmware"] == "1.0.0" and out["board"]["n_channels"] == 6
    assert out["board"]["limit_kpa"] == 250.0 and out["board"]["state"] == "VENTED" and out["vented"]
    assert out["tracker"]["tools"]["tip"]["handle"] == "0A" and out["tracker"]["baud"] == 115200
    frames = [f["tip"]["frame"] for f in out["frames"]]
    assert len(frames) == 3 and frames == sorted(frames)
    tip = out["frames"][-1]["tip"]
    assert tip["state"] == "ok" and abs(tip["experiment_mm"][2] - 50.0) < 2.0  # a robot at rest, whichever physics
    rig = yaml.safe_load((data_dir("experiments") / "rig-emulated.yaml").read_text())
    m = np.array(rig["registration"])
    assert apply_transform(m, np.array(tip["tracker_mm"])) == pytest.approx(tip["experiment_mm"], abs=1e-9)


@pytest.mark.parametrize(
    "patch, key",
    [
        ({"board": {"max_kpa": 500.0}}, "board.max_kpa"),
        ({"tracker": {"baud": 12345}}, "tracker.baud"),
        ({"tracker": {"tip": {"port": 1, "handle": "0A"}}}, "tracker.tip.port"),
        ({"registration": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "registration"),
        ({"safety": {"bogus": 1}}, "safety.bogus"),
        ({"emulator": {"faults": ["board.melt"]}}, "emulator.faults[0]"),
        ({"board": {"rate_limit_kpa_per_s": float("inf")}}, "board.rate_limit_kpa_per_s: must be a finite number"),
        ({"board": {"rate_limit_kpa_per_s": 1e300}}, "board.rate_limit_kpa_per_s"),
        ({"safety": {"max_position_age_s": 0.0}}, "safety.max_position_age_s"),
        ({"safety": {"max_late_replies": 50}}, "safety.max_late_replies"),
        ({"emulator": {"seed": -1}}, "emulator.seed"),
        ({"tracker": {"port": "emulated"}, "board": {"port": ["emulated"]}}, "board.port: expected a string"),
    ],
)
def test_hw_check_bad_rig_file_exits_2_naming_the_key(tmp_path: Path, patch: dict[str, Any], key: str) -> None:
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(fast_rig(**patch)))
    r = runner.invoke(app, ["hw", "check", "--rig", str(p), "--json"])
    assert r.exit_code == 2, r.output
    err = json.loads(r.stdout)["error"]
    assert key in err and str(p) in err and "\n" not in err
    r = runner.invoke(app, ["hw", "check", "--rig", str(tmp_path / "nope.yaml")])
    assert r.exit_code == 2 and "no such file" in r.stderr


def test_a_missing_required_key_reads_as_file_key_missing(tmp_path: Path) -> None:
    rig = fast_rig()
    del rig["tracker"]["tip"]
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(rig))
    r = runner.invoke(app, ["hw", "check", "--rig", str(p)])
    assert r.exit_code == 2 and r.stderr.strip() == f"softbot: error: {p}: tracker.tip: missing (required)"


def test_every_measurement_carries_the_age_of_its_position() -> None:
    plant = make()
    try:
        m0 = plant.start()
        assert m0.timing_ms is not None and 0.0 < m0.timing_ms["tracker_age_ms"] < 100.0
        m = plant.step(np.array([10.0, 0.0, 0.0]), 0.01)
        assert m.timing_ms is not None and 0.0 < m.timing_ms["tracker_age_ms"] < 100.0
        assert 0.0 < m.timing_ms["board_reply_ms"] < 100.0
    finally:
        plant.close()


def test_a_position_older_than_the_limit_is_a_fault() -> None:
    # the tracker answers 1 s late, within a 2 s timeout: the client accepts the frame, the plant must not
    plant = make(tracker={"timeout_s": 2.0}, safety={"max_position_age_s": 0.3})
    try:
        plant.start()
        plant.step(np.array([20.0, 0.0, 0.0]), 0.01)
        plant.emulator.inject("tracker.slow")  # type: ignore[union-attr]
        with pytest.raises(RuntimeFault, match=r"position 1\.\d+ s old .* safety.max_position_age_s = 0.3 s"):
            plant.step(np.array([20.0, 0.0, 0.0]), 0.01)
        assert plant.vent_confirmed is True  # the board still answers: the vent is confirmed
    finally:
        plant.close()


def test_hw_check_fault_exits_1(tmp_path: Path) -> None:
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(fast_rig(emulator={"faults": ["tracker.missing"]})))
    r = runner.invoke(app, ["hw", "check", "--rig", str(p), "--frames", "2"])
    assert r.exit_code == 1 and "tracker: tip tool not tracked in any of 2 frames (missing)" in r.stderr
    p.write_text(yaml.safe_dump(fast_rig(emulator={"faults": ["board.garbled"]})))
    r = runner.invoke(app, ["hw", "check", "--rig", str(p), "--json"])
    assert r.exit_code == 1
    assert "pressure board" in json.loads(r.stdout)["error"] and "Traceback" not in r.output


@pytest.mark.slow
def test_hw_emulate_serves_ptys_until_sigterm(tmp_path: Path) -> None:
    live = tmp_path / "live.yaml"
    env = {**os.environ, "PYTHONWARNINGS": "error"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from softbot_cli.cli.main import main; main()",
            "hw",
            "emulate",
            "--rig",
            "rig-emulated",
            "--physics",
            "linear",
            "--modules",
            "1",
            "--write-rig",
            str(live),
            "--duration",
            "60",
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        info = json.loads(proc.stdout.readline())
        assert info["board_port"].startswith("/dev/") and info["physics"].startswith("linear")
        written = yaml.safe_load(live.read_text())
        assert written["board"]["port"] == info["board_port"] and written["tracker"]["port"] == info["tracker_port"]
        r = runner.invoke(app, ["hw", "check", "--rig", str(live), "--json", "--modules", "1", "--frames", "2"])
        assert r.exit_code == 0, r.output
        out = json.loads(r.stdout)
        assert not out["emulated"] and out["board"]["port"] == info["board_port"]
        assert out["frames"][0]["tip"]["experiment_mm"] == pytest.approx([0.0, 0.0, 50.0], abs=0.011)
    finally:
        proc.send_signal(signal.SIGTERM)
        rest, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert rest == ""  # one JSON object on stdout, nothing else
    assert not live.exists()


def test_hw_emulate_rejects_an_unknown_fault() -> None:
    r = runner.invoke(app, ["hw", "emulate", "--rig", "rig-emulated", "--fault", "board.melt", "--json"])
    assert r.exit_code == 2 and "unknown fault 'board.melt'" in json.loads(r.stdout)["error"]


def test_a_failing_emulator_physics_is_a_one_line_runtime_fault() -> None:
    def broken(p: np.ndarray) -> Any:
        raise FloatingPointError("solver diverged")

    plant = HardwarePlant(from_dict(RigConfig, fast_rig()), 1, physics=broken)
    with pytest.raises(RuntimeFault, match="emulator physics failed at rest: FloatingPointError: solver diverged"):
        plant.start()
    plant.close()
