"""The emulated rig's control loop under load: with a busy process on every core the loop keeps
its safety — the board is never left longer than its firmware watchdog on one command while the
chambers hold pressure (unless the watchdog vents, and then the run stops on that fault), every
set-point the board receives is one the log recorded — and the deadlines it misses are counted,
step by step in /solver and in the run summary's timing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from softbot_cli.errors import RuntimeFault
from softbot_cli.experiment.protocol import load_experiment
from softbot_cli.experiment.runner import RunOptions, run_experiment
from softbot_cli.experiment.timing import describe
from softbot_cli.logs.mcap import read_log
from softbot_cli.plants.hardware import make_hardware_plant
from softbot_cli.resources import data_dir

pytestmark = pytest.mark.slow

SPEED = 20  # robot seconds per wall second: a 5 ms control period, short enough to be missed under load


def _rig(tmp_path: Path) -> Path:
    rig = yaml.safe_load((data_dir("experiments") / "rig-emulated.yaml").read_text())
    rig["emulator"] = {**rig.get("emulator", {}), "physics": "linear", "speed": SPEED, "faults": []}
    rig["safety"] = {**rig.get("safety", {}), "ramp_s": 0.5, "max_position_age_s": 2.0}
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(rig))
    return path


def _exp1(tmp_path: Path) -> Path:
    cfg = yaml.safe_load((data_dir("experiments") / "exp1.yaml").read_text())
    cfg["protocol"].update(points=[[0, 0, 50], [3, 2, 51], [-2, 3, 52]], hold_steps=15, repetitions=1)
    path = tmp_path / "exp1-hog.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _hogs() -> list[subprocess.Popen[bytes]]:
    """One busy-looping process per core (killed by the caller)."""
    return [
        subprocess.Popen(
            [sys.executable, "-c", "while True: pass"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        for _ in range(os.cpu_count() or 1)
    ]


def test_the_emulated_rig_loop_keeps_its_safety_with_every_core_busy(tmp_path):
    rig = _rig(tmp_path)
    exp = load_experiment(_exp1(tmp_path), "exp1")
    out = tmp_path / "hog.mcap"
    plant = make_hardware_plant(str(rig), 1)
    watchdog_s = plant.rig.board.watchdog_ms / 1000.0
    fault = None
    hogs = _hogs()
    try:
        assert all(h.poll() is None for h in hogs)
        summary = run_experiment(
            exp, plant, RunOptions(out=out, progress=False, mesh="coarse", controller_model="plain")
        )
    except RuntimeFault as e:
        fault, summary = str(e), None
    finally:
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait(timeout=10)
    assert all(h.returncode is not None for h in hogs)
    board = plant.emulator.board
    log = read_log(out)
    assert not log.truncated
    events = [e["event"] for e in log.messages["/events"]]
    assert events[-2] == "vented" and log.messages["/events"][-2]["confirmed"] is True

    # the board: between the first set-point and the vent, no command older than the watchdog while
    # the chambers hold pressure — or the watchdog vented and the run stopped on it
    accepted = [c for c in board.received if c.command == "P" and c.values_kpa is not None and c.reply.startswith("A ")]
    assert accepted
    gaps = [(b.t - a.t, a) for a, b in zip(accepted, accepted[1:]) if any(v > 0 for v in a.values_kpa)]
    watchdog_vents = [v for v in board.vents if v.reason == "watchdog" and v.had_pressure]
    if watchdog_vents:
        assert fault is not None and "watchdog" in fault and events[-1] == "fault"
    else:
        assert max(g for g, _ in gaps) < watchdog_s, max(gaps, key=lambda g: g[0])
    # the keep-alive only repeats the last set-point: the board takes at most one new set-point per
    # logged step, each within the board's range and never above the host's command
    logged = np.array([m["kpa"] for m in log.messages["/pressure/command"]])
    sent = [np.array(v[: logged.shape[1]]) for _, v in board.sent_pressures()]
    changes = [v for i, v in enumerate(sent) if i == 0 or not np.array_equal(v, sent[i - 1])]
    assert len(changes) <= len(logged) + 1
    assert all(0.0 <= v.min() and v.max() <= plant.rig.board.max_kpa for v in sent)
    assert max(v.max() for v in sent) <= logged.max() + 1e-9

    # missed deadlines: counted per step in /solver and, the same number, in the summary
    solver = log.messages["/solver"]
    missed = sum(bool(s["deadline_missed"]) for s in solver)
    assert all(s["deadline_missed"] == (s["lateness_ms"] > 0) for s in solver)
    assert missed >= 1  # a 5 ms period with every core busy
    if summary is not None:
        assert summary.timing["steps"] == len(solver) == summary.steps == 45
        assert summary.timing["deadline_missed"] == missed
        assert any(f"deadlines missed {missed}" in line for line in describe(summary.timing))
    print(f"steps {len(solver)}, deadlines missed {missed}, largest board gap {max(g for g, _ in gaps) * 1000:.0f} ms")
