"""The experiment loop on the fast `reduced` plant: integral action, anti-windup, logs, Ctrl-C and
SIGKILL safety, bad input through the CLI."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from softbot_cli.cli.main import app
from softbot_cli.experiment.protocol import Exp1Config, default_experiment
from softbot_cli.experiment.runner import RunOptions, controller_model, run_experiment
from softbot_cli.logs.mcap import read_log
from softbot_cli.plants.simulated import SimulatedPlant, VirtualRigConfig
from softbot_cli.resources import data_dir

QUIET_RIG = VirtualRigConfig(mesh="coarse", tracker_noise_mm=0.0)


def tiny_exp1(points, hold=25):
    exp = default_experiment("exp1")
    return replace(exp, protocol=Exp1Config(points=tuple(points), hold_steps=hold, repetitions=1))


@pytest.fixture(scope="module")
def model():
    return controller_model(1, "coarse", kind="plain")[0]


def point_errors(log_path):
    log = read_log(log_path)
    des = {m["step"]: m for m in log.messages["/desired"]}
    meas = {m["step"]: np.array([m["x"], m["y"], m["z"]]) for m in log.messages["/measured"]}
    out = {}
    for s, d in des.items():
        if d["hold_last"]:
            out[d["point"]] = float(np.linalg.norm(meas[s] - [d["x"], d["y"], d["z"]]))
    return out, log


@pytest.mark.slow
def test_closed_loop_removes_the_constant_model_error(tmp_path, model):
    exp = tiny_exp1([(3.0, -2.0, 51.0)], hold=30)
    errs = {}
    for loop in ("open", "closed"):
        plant = SimulatedPlant("reduced", 1, 0, QUIET_RIG)
        s = run_experiment(
            exp, plant, RunOptions(loop=loop, out=tmp_path / f"{loop}.mcap", progress=False, mesh="coarse"), model=model
        )
        assert s.steps == 30 and not s.interrupted
        errs[loop], _ = point_errors(tmp_path / f"{loop}.mcap")
    # the plant differs from the model (Neo-Hookean, pair efficiencies, tilt): open loop misses ...
    assert errs["open"][0] > 0.4, errs
    # ... and the integral action removes most of that constant error within the 2.5 s hold
    assert errs["closed"][0] < 0.25 * errs["open"][0], errs


@pytest.mark.slow
def test_anti_windup_keeps_the_correction_bounded_for_an_unreachable_target(tmp_path, model):
    exp = tiny_exp1([(40.0, 0.0, 50.0)], hold=30)  # far outside the workspace
    plant = SimulatedPlant("reduced", 1, 0, QUIET_RIG)
    s = run_experiment(
        exp, plant, RunOptions(loop="closed", out=tmp_path / "far.mcap", progress=False, mesh="coarse"), model=model
    )
    assert s.unreachable_steps > 0
    log = read_log(tmp_path / "far.mcap")
    des = {m["step"]: np.array([m["x"], m["y"], m["z"]]) for m in log.messages["/desired"]}
    inp = {m["step"]: np.array([m["x"], m["y"], m["z"]]) for m in log.messages["/input"]}
    meas = [np.array([m["x"], m["y"], m["z"]]) for m in log.messages["/measured"]]
    gains = exp.controller.gains
    worst = max(np.linalg.norm(d - m) for d, m in zip(des.values(), meas))
    bound = max(gains.kp) * worst + gains.integral_limit_mm * np.sqrt(3)
    corrections = [np.linalg.norm(inp[k] - des[k]) for k in des]
    assert max(corrections) <= bound + 1e-9
    # the integrator stops growing once the QP saturates: the correction levels off
    assert abs(corrections[-1] - corrections[-6]) < 0.05 * corrections[-1] + 0.5
    sat = [m["saturated"] for m in log.messages["/solver"]]
    assert any(sat)


@pytest.mark.slow
def test_run_log_holds_everything_to_reproduce(tmp_path, model):
    exp = tiny_exp1([(0, 0, 50), (3, -3, 51)], hold=5)
    plant = SimulatedPlant("reduced", 1, 7, VirtualRigConfig(mesh="coarse"))
    out = tmp_path / "run.mcap"
    s = run_experiment(
        exp, plant, RunOptions(loop="closed", out=out, progress=False, seed=7, mesh="coarse"), model=model
    )
    log = read_log(out)
    assert not log.truncated
    meta = log.meta
    assert meta["experiment"] == "exp1" and meta["loop"] == "closed" and meta["seed"] == 7
    assert meta["plant"]["kind"] == "reduced" and meta["plant"]["tracker_noise_mm"] == 0.25
    assert meta["controller"]["kp"] == list(exp.controller.gains.kp)
    for topic in ("/desired", "/input", "/simulated", "/measured", "/truth", "/solver"):
        assert len(log.messages[topic]) == s.steps == 10, topic
    for topic in ("/pressure/command", "/pressure/applied"):  # every step, then the vent record at 0
        msgs = log.messages[topic]
        assert len(msgs) == s.steps + 1 and msgs[-1]["kpa"] == [0.0, 0.0, 0.0] and max(msgs[-2]["kpa"]) > 0, topic
    events = [e["event"] for e in log.messages["/events"]]
    assert events[0] == "experiment_start" and events[-2:] == ["vented", "experiment_end"]
    assert log.messages["/events"][-2]["confirmed"] is True
    assert events.count("point_start") == 2
    # the simulated plant's own solve per step: the target jump at step 5 makes it iterate
    plant_iters = [m["plant_newton_iterations"] for m in log.messages["/solver"]]
    assert all(isinstance(i, int) and i >= 0 for i in plant_iters) and max(plant_iters) > 0
    assert plant_iters[-1] == plant.last_solve.iterations
    # never overwrite without --force
    with pytest.raises(Exception, match="exists"):
        run_experiment(
            exp,
            SimulatedPlant("reduced", 1, 7, VirtualRigConfig(mesh="coarse")),
            RunOptions(out=out, progress=False, mesh="coarse"),
            model=model,
        )


def _tiny_config(tmp_path: Path, hold=400) -> Path:
    cfg = yaml.safe_load((data_dir("experiments") / "exp1.yaml").read_text())
    cfg["protocol"]["points"] = [[0, 0, 50], [3, 3, 52]]
    cfg["protocol"]["hold_steps"] = hold
    cfg["protocol"]["repetitions"] = 1
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _wait_for_steps(path: Path, proc: subprocess.Popen, n: int, timeout: float = 240.0) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else "run ended early"
        if path.exists() and path.stat().st_size > 0:
            try:
                if len(read_log(path).messages.get("/desired", [])) >= n:
                    return
            except Exception:
                pass
        time.sleep(0.5)
    raise AssertionError("run did not make progress")


def _spawn(tmp_path: Path, out: Path) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "softbot_cli.cli.main",
        "run",
        "exp1",
        "--plant",
        "reduced",
        "--mesh",
        "coarse",
        "--model-mesh",
        "coarse",
        "--config",
        str(_tiny_config(tmp_path)),
        "--out",
        str(out),
        "--no-progress",
        "--closed-loop",
    ]
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=Path(__file__).resolve().parent.parent
    )


@pytest.mark.slow
def test_sigkill_leaves_a_readable_prefix(tmp_path):
    out = tmp_path / "killed.mcap"
    proc = _spawn(tmp_path, out)
    try:
        _wait_for_steps(out, proc, 5)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    log = read_log(out)
    assert log.truncated
    n = len(log.messages["/desired"])
    assert n >= 5
    # every flushed step is complete: as many measured and command samples as desired ones (±1 in flight)
    assert abs(len(log.messages["/pressure/command"]) - n) <= 1
    # ... and so is its 3D scene, flushed with the step
    for topic in ("/error", "/tf", "/backbone/model", "/scene/robot", "/scene/points", "/scene/trail"):
        assert abs(len(log.messages[topic]) - n) <= 1, topic


@pytest.mark.slow
def test_sigterm_vents_and_closes_the_log(tmp_path):
    out = tmp_path / "term.mcap"
    proc = _spawn(tmp_path, out)
    try:
        _wait_for_steps(out, proc, 5)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == 143  # 128 + SIGTERM
    log = read_log(out)
    assert not log.truncated
    assert log.messages["/events"][-1]["event"] == "interrupted"


def test_cli_rejects_bad_experiment_files(tmp_path):
    runner = CliRunner()
    cfg = yaml.safe_load((data_dir("experiments") / "exp2.yaml").read_text())
    cfg["controller"]["gains"]["kp"] = [0.5, -1.0, 0.5]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(cfg))
    r = runner.invoke(app, ["run", "exp2", "--config", str(bad), "--plant", "reduced"])
    assert r.exit_code == 2 and "kp" in r.output
    cfg["controller"]["gains"]["kp"] = [0.5, 0.5, 0.5]
    cfg["protocol"]["lapz"] = 3
    bad.write_text(yaml.safe_dump(cfg))
    r = runner.invoke(app, ["run", "exp2", "--config", str(bad), "--plant", "reduced"])
    assert r.exit_code == 2 and "lapz" in r.output
    r = runner.invoke(
        app, ["run", "exp2", "--trajectory", "C99", "--plant", "reduced", "--mesh", "coarse", "--model-mesh", "coarse"]
    )
    assert r.exit_code == 2 and "C99" in r.output
    r = runner.invoke(app, ["run", "exp2", "--plant", "hardware"])
    assert r.exit_code == 2 and "--rig" in r.output
    existing = tmp_path / "x.mcap"
    existing.write_bytes(b"")
    r = runner.invoke(app, ["run", "exp1", "--out", str(existing), "--plant", "reduced"])
    assert r.exit_code == 2 and "exists" in r.output
