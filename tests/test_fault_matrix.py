"""Every fault the rig emulators can inject, during a short closed-loop run on the emulated rig
(linear physics, 20x speed): exit 1, the fault named on stderr, the vent recorded in the log (an
`/events` `vented` entry, confirmed where the board still answers), and a log the mcap library
reads to its summary. Plus the tracker that answers late but within its timeout: its positions
are too old, and that is a fault too."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from typer.testing import CliRunner

from softbot_cli.cli.main import app
from softbot_cli.plants.hardware.faults import FAULTS
from softbot_cli.resources import data_dir

pytestmark = pytest.mark.slow

FAULT_AFTER_S = 2.5  # wall seconds after the emulators start: the run is under way (tens of steps)

#: What the one-line error names, per fault.
NAMED = {
    "board.disconnect": "port lost",
    "board.garbled": "garbled reply",
    "board.bad_crc": "bad CRC",
    "board.slow": "no valid reply to 'P'",
    "tracker.disconnect": "port lost",
    "tracker.garbled": "garbled reply",
    "tracker.bad_crc": "bad CRC",
    "tracker.slow": "no valid reply to TX",
    "tracker.missing": "tip tool missing (missing)",
    "tracker.missing_middle": "middle tool missing (missing)",
    "tracker.out_of_volume": "tip tool missing (out_of_volume)",
}


def fast_rig(tmp_path: Path, faults: list[str], max_age_s: float = 2.0, **tracker: object) -> Path:
    """rig-emulated, fast; positions may be `max_age_s` old and the board's watchdog waits 5 s (a
    loaded test machine delays replies and steps: only the injected fault, or the age test's, may
    end the run)."""
    rig = yaml.safe_load((data_dir("experiments") / "rig-emulated.yaml").read_text())
    rig["emulator"] = {**rig["emulator"], "physics": "linear", "speed": 20, "faults": faults}
    rig["safety"] = {**rig["safety"], "ramp_s": 0.5, "max_position_age_s": max_age_s}
    rig["board"] = {**rig["board"], "watchdog_ms": 5000}
    rig["tracker"] = {**rig["tracker"], **tracker}
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(rig))
    return path


def short_protocol(tmp_path: Path, experiment: str) -> Path:
    """A protocol long enough that the fault comes first (a few thousand steps)."""
    cfg = yaml.safe_load((data_dir("experiments") / f"{experiment}.yaml").read_text())
    if experiment == "exp1":
        cfg["protocol"].update(points=[[0, 0, 50], [3, 2, 51], [-2, 3, 52]], hold_steps=1000, repetitions=1)
    else:  # two modules, for the middle tool
        cfg["protocol"].update(lead_in_steps=5, laps=10, trajectories=[cfg["protocol"]["trajectories"][0]])
    path = tmp_path / f"{experiment}-short.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def run(tmp_path: Path, rig: Path, experiment: str = "exp1"):  # type: ignore[no-untyped-def]
    out = tmp_path / "run.mcap"
    args = ["run", experiment, "--plant", "hardware", "--rig", str(rig), "--config"]
    args += [str(short_protocol(tmp_path, experiment)), "--mesh", "coarse", "--model-mesh", "coarse"]
    args += ["--out", str(out), "--closed-loop", "--no-progress"]
    if experiment == "exp3":
        args += ["--trajectory", "C80"]
    return CliRunner().invoke(app, args), out


def read_with_mcap(path: Path) -> tuple[dict[str, list[dict]], bool]:
    """Topic -> decoded messages, and whether the summary section (written at close) is there."""
    topics: dict[str, list[dict]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for _schema, channel, message in reader.iter_messages():
            topics.setdefault(channel.topic, []).append(json.loads(message.data))
    return topics, summary is not None and summary.statistics is not None


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_every_fault_vents_logs_the_vent_and_exits_1(tmp_path: Path, fault: str) -> None:
    assert set(NAMED) == set(FAULTS)
    experiment = "exp3" if fault == "tracker.missing_middle" else "exp1"
    r, out = run(tmp_path, fast_rig(tmp_path, [f"{fault}:{FAULT_AFTER_S}"]), experiment)
    assert r.exit_code == 1, r.output
    assert "Traceback" not in r.output and NAMED[fault] in r.stderr
    # one line for the fault, after the run's announcement of its calibration
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("softbot: calibration: "), lines
    topics, closed = read_with_mcap(out)
    assert closed, "the log has no summary: it was not closed"
    events = topics["/events"]
    assert [e["event"] for e in events[-2:]] == ["vented", "fault"]
    assert NAMED[fault] in events[-1]["message"]
    board_answers = not fault.startswith("board.")
    assert events[-2]["confirmed"] is board_answers
    n_pairs = 6 if experiment == "exp3" else 3
    steps = topics["/solver"]
    assert steps and all("tracker_age_ms" in s for s in steps)  # the fault came mid-run; every age is logged
    assert topics["/pressure/command"][-1]["kpa"] == [0.0] * n_pairs
    applied = topics["/pressure/applied"]
    if board_answers:  # the vent record: applied 0, confirmed by the board
        assert len(applied) == len(steps) + 1 and applied[-1]["kpa"] == [0.0] * n_pairs
    else:  # no confirmation, no applied 0: only the steps' own records
        assert len(applied) == len(steps)


def test_a_tracker_late_within_its_timeout_faults_on_the_position_age(tmp_path: Path) -> None:
    # replies 1 s late, accepted by a 3 s timeout: positions 1 s old must not drive the controller
    rig = fast_rig(tmp_path, [f"tracker.slow:{FAULT_AFTER_S}"], max_age_s=0.6, timeout_s=3.0)
    r, out = run(tmp_path, rig)
    assert r.exit_code == 1, r.output
    assert "old when handed to the controller" in r.stderr and "safety.max_position_age_s = 0.6 s" in r.stderr
    topics, closed = read_with_mcap(out)
    assert closed and topics["/events"][-1]["event"] == "fault"
    assert topics["/events"][-2] == {**topics["/events"][-2], "event": "vented", "confirmed": True}
    ages = [s["tracker_age_ms"] for s in topics["/solver"]]
    assert ages and max(ages) < 600.0  # every logged step had a position younger than the limit
