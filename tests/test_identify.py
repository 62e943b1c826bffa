"""`softbot identify`: the protocol run, the fit of the controller's model to the plant, and the
identified calibration the controller then uses. Plants and models on the `coarse` mesh."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from softbot_cli.calibration.actuators import fit_lag, simulate_lag
from softbot_cli.calibration.identification_log import HoldSample, read_identification
from softbot_cli.calibration.identify import HoldPredictor, StaticParams
from softbot_cli.calibration.mounting import MountedModel, Mounting
from softbot_cli.calibration.setup import controller_setup, plant_young
from softbot_cli.campaigns.identify import IdentifyOptions, identify_rig
from softbot_cli.cli.main import main
from softbot_cli.config import load
from softbot_cli.errors import RuntimeFault, UserError
from softbot_cli.experiment.identification import (
    IdentifyRunOptions,
    IdentifyRunSummary,
    hold_list,
    load_identify_protocol,
    run_identification,
    schedule,
)
from softbot_cli.experiment.synthetic import write_synthetic_log
from softbot_cli.logs.mcap import LogWriter, read_log
from softbot_cli.models.reduced.model import ReducedModel
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.plants.simulated import Regulator, SimulatedPlant, VirtualRigConfig
from softbot_cli.resources import data_dir

HELD_OUT_KPA = ([130.0, 40.0, 0.0], [20.0, 150.0, 90.0], [90.0, 90.0, 170.0], [200.0, 0.0, 60.0], [0.0, 60.0, 30.0])


def _softbot(*args: str) -> tuple[int, str, str]:
    """`softbot ARGS…` in-process (usable from module-scoped fixtures)."""
    out, err = io.StringIO(), io.StringIO()
    old = sys.argv
    sys.argv = ["softbot", *args]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), pytest.raises(SystemExit) as e:
            main()
    finally:
        sys.argv = old
    code = e.value.code
    return (0 if code is None else int(code)), out.getvalue(), err.getvalue()


def _rig(path: Path, **fields: Any) -> Path:
    path.write_text(yaml.safe_dump({"mesh": "coarse", **fields}))
    return path


def _identify(tmp: Path, **rig: Any) -> tuple[dict[str, Any], Path, Path]:
    """Identify a reduced plant with the given rig fields; (JSON summary, calibration, log)."""
    rig_file = _rig(tmp / "rig.yaml", **rig)
    cal, log = tmp / "cal.yaml", tmp / "run.mcap"
    code, out, err = _softbot(
        "identify", "--plant", "reduced", "--rig", str(rig_file), "--model-mesh", "coarse",
        "--out", str(cal), "--log", str(log), "--json",
    )  # fmt: skip
    assert code == 0, err
    return json.loads(out), cal, log


def _truth_rotation_deg(cfg: VirtualRigConfig) -> np.ndarray:
    axis = np.asarray(cfg.tilt_axis, float)
    return (cfg.tilt_deg * axis / np.linalg.norm(axis))[:2]


# --------------------------------------------------------------------------------------------
# pieces
# --------------------------------------------------------------------------------------------


def test_the_lag_model_without_dead_time_is_the_simulated_regulator():
    cmd = np.r_[np.zeros(3), np.full(12, 150.0), np.full(10, 40.0), np.linspace(40, 200, 8)]
    reg = Regulator(1, 0.15, 400.0, 24)  # 24 bits: quantisation below 1e-4 kPa
    applied = np.array([reg.step(np.array([c]), 0.1)[0] for c in cmd])
    assert np.allclose(simulate_lag(cmd, 0.1, 0.15, 0.0), applied, atol=1e-4)


def test_the_lag_fit_recovers_a_time_constant_and_a_dead_time():
    cmd = np.r_[np.zeros(2), np.full(15, 120.0), np.zeros(15), np.full(15, 60.0)]
    applied = simulate_lag(cmd, 0.1, 0.23, 0.07)
    assert not np.allclose(applied, simulate_lag(cmd, 0.1, 0.23, 0.0), atol=1.0)  # the dead time shows
    fit = fit_lag(cmd, applied, 0.1)
    assert fit.tau_s == pytest.approx(0.23, rel=1e-4) and fit.dead_time_s == pytest.approx(0.07, abs=1e-4)
    assert fit.residual_rms_kpa < 1e-4


@pytest.mark.parametrize("two_module_hold", [None, (3, 1)])
def test_the_protocol_ramps_between_holds_and_steps_each_channel(two_module_hold):
    proto, _ = load_identify_protocol()
    if two_module_hold:  # hold timing is per robot size: the other size keeps its own
        hold, sample = two_module_hold
        proto = replace(proto, two_modules=replace(proto.two_modules, hold_steps=hold, sample_steps=sample))
        assert proto.one_module.hold_steps != hold
    for n in (1, 2):
        holds = hold_list(proto, n)
        low, high = proto.holds(n).step_low_kpa, proto.holds(n).step_high_kpa
        last, seen, jumps = np.zeros(3 * n), {}, []
        for s in schedule(proto, n):
            change = s.command - last
            if s.hold.kind == "hold":  # ramped: no command changes by more than the ramp rate
                assert np.max(np.abs(change)) <= proto.ramp_kpa_per_step + 1e-9
            else:
                jumps += [(k, np.sign(c)) for k, c in enumerate(change) if abs(c) == high - low]
            assert np.all(np.isnan(s.target.desired))  # pressures only: no target positions
            if s.target.phase == "hold":
                seen.setdefault(s.hold.index, []).append(s.target.scored)
            last = s.command
        assert sorted(jumps) == sorted((k, d) for k in range(3 * n) for d in (-1.0, 1.0))  # each channel up, down
        hs = proto.holds(n)  # every hold of a robot size lasts its hold_steps, its last sample_steps scored
        assert len(seen) == len(holds)
        assert all(v == [False] * (hs.hold_steps - hs.sample_steps) + [True] * hs.sample_steps for v in seen.values())


def test_a_hold_sampled_longer_than_it_lasts_is_refused(tmp_path):
    bad = tmp_path / "identify.yaml"
    bad.write_text(
        "experiment: identify\nprotocol:\n  two_modules: {holds_kpa: [[0, 0, 0, 0, 0, 0]], hold_steps: 3, sample_steps: 5}\n"
    )
    with pytest.raises(UserError, match=r"protocol\.two_modules\.sample_steps: must be in 1 … hold_steps"):
        load_identify_protocol(bad)


@pytest.mark.parametrize("modules", [1, 2])
def test_the_statics_jacobian_matches_finite_differences(modules, mesh1, mesh2):
    model = ReducedModel(
        mesh1 if modules == 1 else mesh2, MechanicsConfig(material="neohookean", young_kpa=30.0, rtol=1e-11)
    )
    n = 3 * modules
    loads = [np.zeros(n), np.r_[120.0, 30.0, 0.0, [0.0] * (n - 3)], np.r_[40.0, 40.0, 150.0, [60.0] * (n - 3)]]
    holds = [HoldSample(i, "hold", p, np.zeros(3), np.zeros(3), 1, np.zeros((1, 3))) for i, p in enumerate(loads)]
    pred = HoldPredictor(model, holds, use_middle=modules == 2)
    gains = np.linspace(0.9, 1.1, n)
    x = StaticParams(31.0, gains, np.array([0.03, -0.02]), np.array([0.5, -0.3, 0.2])).pack()
    _, J = pred.predict(x)
    assert J.shape == (len(holds) * 3 * modules, len(x)) and np.linalg.norm(J[:, 0]) > 1e-2  # E matters
    assert np.linalg.norm(J[:, 1 + n]) > 1e-2  # so does the mounting rotation
    for j in range(len(x)):
        h = 1e-6 if 1 + n <= j < 3 + n else 1e-5
        e = np.zeros(len(x))
        e[j] = h
        fd = (pred.predict(x + e)[0] - pred.predict(x - e)[0]) / (2 * h)
        assert np.allclose(J[:, j], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max() + 1e-9), j


def test_an_identified_calibration_makes_the_controller_model_mounted(tmp_path, mesh1):
    cal = tmp_path / "cal.yaml"
    doc = {
        "young_kpa": 31.0,
        "material": "neohookean",
        "pair_gains": [1.05, 0.95, 1.0],
        "mounting": {"rotation_deg": [1.5, -0.5], "offset_mm": [0.2, -0.1, 0.3]},
        "settings": {"modules": 1, "mesh": "coarse"},
    }
    cal.write_text(yaml.safe_dump(doc))
    setup = controller_setup(1, calibration=str(cal), controller_model="plain")
    mech = setup.mechanics
    mount = Mounting((1.5, -0.5), (0.2, -0.1, 0.3))
    assert mech.material == "neohookean" and mech.young_kpa == 31.0 and mech.pair_efficiency == (1.05, 0.95, 1.0)
    assert np.allclose(mech.gravity_direction, mount.matrix().T @ [0, 0, 1]) and mech.gravity_direction[2] < 1
    model = setup.build(mesh1)
    assert isinstance(model, MountedModel) and setup.describe()["mounting"] == mount.describe()
    plain = ReducedModel(mesh1, mech)
    p = np.array([80.0, 0.0, 20.0])
    assert np.allclose(model.solve(p).tip, mount.apply(plain.solve(p).tip), atol=1e-9)
    lin, lin0 = model.linearization(), plain.linearization()
    assert np.allclose(lin.W_ea, mount.matrix() @ lin0.W_ea) and np.allclose(lin.W_aa, lin0.W_aa)
    for key, bad, msg in [
        ("pair_gains", [1.0, 1.0], "pair_gains: expected a list of 3"),
        ("material", "rubber", "material: must be 'linear' or 'neohookean'"),
        ("mounting", {"rotation_deg": [50.0, 0.0]}, "mounting.rotation_deg: must be below 45"),
    ]:
        cal.write_text(yaml.safe_dump({**doc, key: bad}))
        with pytest.raises(UserError, match=msg):
            controller_setup(1, calibration=str(cal))


@pytest.mark.slow
def test_an_identified_calibration_mounts_the_hyper_reduced_model_too(tmp_path, mesh1, monkeypatch):
    """The run's default controller model on an identified calibration: mounted outputs, node
    positions mapped only when read (the hyper-reduced result computes them lazily)."""
    from softbot_cli.models.reduced.hyper import HyperReducedModel

    monkeypatch.setenv("SOFTBOT_CACHE_DIR", str(tmp_path))
    cal = tmp_path / "cal.yaml"
    mount = {"rotation_deg": [1.5, -0.5], "offset_mm": [0.2, -0.1, 0.3]}
    doc = {"young_kpa": 31.0, "pair_gains": [1.05, 0.95, 1.0], "mounting": mount, "settings": {"modules": 1}}
    cal.write_text(yaml.safe_dump(doc))
    setup = controller_setup(1, "coarse", str(cal), "hyper")
    model = setup.build(mesh1)
    assert isinstance(model, MountedModel) and isinstance(model.model, HyperReducedModel)
    res = model.solve(np.array([80.0, 0.0, 20.0]))
    m, inner = Mounting((1.5, -0.5), (0.2, -0.1, 0.3)), model.model
    positions = inner.beam.positions(inner.state)
    assert np.allclose(res.x, m.apply(positions), atol=1e-12)
    assert np.allclose(res.tip, m.apply(inner.observers["tip"](positions)), atol=1e-9)


def test_identify_never_overwrites_a_calibration_without_force(tmp_path):
    out = tmp_path / "cal.yaml"
    out.write_text("young_kpa: 1.0\n")
    code, _, err = _softbot("identify", "--plant", "reduced", "--out", str(out))
    assert code == 2 and "exists (use --force" in err and out.read_text() == "young_kpa: 1.0\n"


def test_a_log_that_is_not_an_identification_run_exits_2(tmp_path):
    log = write_synthetic_log(tmp_path / "exp2.mcap", "exp2")
    code, _, err = _softbot("identify", "--from-log", str(log), "--out", str(tmp_path / "c.yaml"))
    assert code == 2 and "not an identification run" in err and "exp2" in err
    assert not (tmp_path / "c.yaml").exists()


def test_the_workflow_checks_every_input_before_the_run_and_fits_nothing_when_interrupted(tmp_path, monkeypatch):
    """identify_rig (campaigns/identify.py), called directly: an existing calibration or log is
    refused before the plant starts; an interrupted run writes no calibration."""
    import softbot_cli.experiment.identification as identification

    runs: list[Path] = []

    def interrupted(plant: Any, opts: IdentifyRunOptions) -> IdentifyRunSummary:
        runs.append(opts.out)
        return IdentifyRunSummary(str(opts.out), "reduced", 3, 0.1, interrupted=True)

    monkeypatch.setattr(identification, "run_identification", interrupted)
    rig = str(_rig(tmp_path / "rig.yaml"))
    out, log = tmp_path / "cal.yaml", tmp_path / "run.mcap"
    opts = IdentifyOptions(plant="reduced", rig=rig, out=out, log=log, model_mesh="coarse", progress=False)
    for existing, flag in ((out, "--out"), (log, "--log")):
        existing.write_text("taken\n")
        with pytest.raises(UserError, match=f"{flag}: .* exists"):
            identify_rig(opts)
        existing.unlink()
    with pytest.raises(UserError, match="--log: expected a .mcap"):
        identify_rig(replace(opts, log=tmp_path / "run.txt"))
    assert runs == []
    outcome = identify_rig(opts)
    assert runs == [log] and outcome.interrupted and outcome.document is None and not out.exists()


class _FaultyPlant(SimulatedPlant):
    def step(self, command_kpa, dt):
        if self.t > 1.0:
            raise RuntimeFault("board: watchdog tripped")
        return super().step(command_kpa, dt)


def test_a_fault_vents_and_an_unfinished_log_is_refused(tmp_path):
    plant = _FaultyPlant("reduced", 1, 0, VirtualRigConfig(mesh="coarse", tracker_noise_mm=0.0))
    log = tmp_path / "run.mcap"
    with pytest.raises(RuntimeFault, match="watchdog tripped.*pressures vented"):
        run_identification(plant, IdentifyRunOptions(out=log, progress=False))
    events = [e["event"] for e in read_log(log).events]
    assert events[-2:] == ["vented", "fault"] and not plant.regulator.applied.any()
    code, _, err = _softbot("identify", "--from-log", str(log), "--out", str(tmp_path / "c.yaml"))
    assert code == 2 and "ended with 'fault'" in err


# --------------------------------------------------------------------------------------------
# identification of changed rigs (slow: a run and two fits each)
# --------------------------------------------------------------------------------------------

CHANGED = {
    "tracker_noise_mm": 0.0,
    "pair_efficiency": [1.12, 0.9, 1.0],
    "tilt_deg": 1.6,
    "tilt_axis": [0.6, 0.8, 0.0],
    "regulator_tau_s": 0.25,
}


@pytest.fixture(scope="module")
def changed_rig(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("changed")
    summary, cal, log = _identify(tmp, **CHANGED)
    return summary, cal, log, load(VirtualRigConfig, tmp / "rig.yaml")


@pytest.mark.slow
def test_the_identified_parameters_follow_the_rig(changed_rig):
    summary, cal, log, cfg = changed_rig
    det = {k: v["value"] for k, v in summary["determined"].items()}
    eff = np.asarray(cfg.pair_efficiency)
    assert np.allclose([det[f"gain_ratio[{k}]"] for k in range(3)], eff / eff.mean(), rtol=0.03)
    assert np.allclose([det["rotation_deg[x]"], det["rotation_deg[y]"]], _truth_rotation_deg(cfg), atol=0.2)
    assert np.allclose(summary["actuators"]["tau_s"], cfg.regulator_tau_s, rtol=0.05)
    young = plant_young("reduced", 1, None)[0]  # the rig's E: its calibration's
    assert det["young_over_mean_gain_kpa"] == pytest.approx(young / eff.mean(), rel=0.01)
    assert summary["material"] == "neohookean"
    rms = summary["materials"]
    assert rms["neohookean"]["residual_rms_mm"] < rms["linear"]["residual_rms_mm"]
    saved = yaml.safe_load(cal.read_text())
    assert saved["provenance"]["log"] == str(log) and len(saved["provenance"]["sha256"]) == 64
    events = [e["event"] for e in read_log(log).events]
    assert events[-2:] == ["vented", "experiment_end"]  # the stop path of every run
    assert read_log(log).messages["/pressure/command"][-1]["kpa"] == [0.0, 0.0, 0.0]
    # the log names the protocol file and the rig file it ran, by absolute path and hash
    meta = read_log(log).meta
    for key, path in (
        ("experiment_file", data_dir("experiments") / "identify.yaml"),
        ("rig_file", log.parent / "rig.yaml"),
    ):
        assert meta[key] == {"file": str(path.absolute()), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


@pytest.mark.slow
def test_the_identified_model_predicts_held_out_pressures(changed_rig):
    _, cal, _, cfg = changed_rig
    plant = SimulatedPlant("reduced", 1, 0, cfg)
    model = controller_setup(1, calibration=str(cal), controller_model="plain").build()
    before = controller_setup(1, mesh="coarse", controller_model="plain").build()  # the default calibration
    err, err0 = [], []
    for p in map(np.array, HELD_OUT_KPA):
        truth = plant.R_tilt @ plant.model.solve(p).tip
        err.append(np.linalg.norm(model.solve(p).tip - truth))
        err0.append(np.linalg.norm(before.solve(p).tip - truth))
    assert max(err) < 0.5 and max(err0) > 2.0, (err, err0)


@pytest.mark.slow
def test_the_workflow_fits_a_log_without_the_truth_to_the_calibration_the_command_writes(changed_rig, tmp_path):
    """identify_rig on the changed rig's log stripped of its /truth topics and of the plant's
    description (read → fit → write, no run) gives the calibration `softbot identify` wrote after
    its run: the fit reads neither the truth nor the plant, and records the command line it is
    given and the log it read."""
    summary, cal, log, _ = changed_rig
    run = read_log(log)
    blind = tmp_path / "blind.mcap"
    with LogWriter(blind, {**run.meta, "plant": {"kind": "reduced"}}) as w:
        for topic, msgs in run.messages.items():
            if not topic.startswith("/truth"):
                for m in msgs:
                    w.write(topic, m["t"], m)
    assert "/truth" not in read_log(blind).messages
    out = tmp_path / "direct.yaml"
    outcome = identify_rig(IdentifyOptions(from_log=blind, out=out, model_mesh="coarse", command=("direct",)))
    assert outcome.run is None and not outcome.interrupted and outcome.path == out
    direct, by_command = yaml.safe_load(out.read_text()), yaml.safe_load(cal.read_text())
    assert direct["provenance"]["command"] == ["direct"] and by_command["provenance"]["command"][0] == "softbot"
    assert direct["provenance"]["log"] == str(blind)
    assert direct["provenance"]["sha256"] == hashlib.sha256(blind.read_bytes()).hexdigest()
    assert direct["settings"] == {**by_command["settings"], "against": str(blind)}
    assert direct["material"] == by_command["material"]
    got, want = outcome.summary()["determined"], summary["determined"]
    assert got.keys() == want.keys()
    for k, v in want.items():  # the same fit (to the round-off of the parallel element sums)
        assert got[k]["value"] == pytest.approx(v["value"], rel=1e-6, abs=1e-8), k


@pytest.mark.slow
def test_a_truncated_identification_log_exits_2(changed_rig, tmp_path):
    _, _, log, _ = changed_rig
    cut = tmp_path / "cut.mcap"
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    code, _, err = _softbot("identify", "--from-log", str(cut), "--out", str(tmp_path / "c.yaml"))
    assert code == 2 and "truncated" in err and not (tmp_path / "c.yaml").exists()
    with pytest.raises(UserError, match="truncated"):
        read_identification(cut)


@pytest.mark.slow
def test_standard_errors_cover_the_truth_under_tracker_noise(tmp_path):
    summary, _, _ = _identify(tmp_path, tracker_noise_mm=0.25)
    cfg = VirtualRigConfig()  # the frozen differences of rig-virtual
    eff = np.asarray(cfg.pair_efficiency)
    truth = {f"gain_ratio[{k}]": eff[k] / eff.mean() for k in range(3)}
    truth.update({"rotation_deg[x]": _truth_rotation_deg(cfg)[0], "rotation_deg[y]": _truth_rotation_deg(cfg)[1]})
    truth.update({f"offset_mm[{a}]": 0.0 for a in "xyz"})
    det = summary["determined"]
    for k, v in truth.items():
        est, std = det[k]["value"], det[k]["std"]
        assert 0 < std and abs(est - v) <= 3 * std, (k, est, std, v)
    assert det["gain_ratio[0]"]["std"] < 0.02 and det["rotation_deg[x]"]["std"] < 0.25  # informative
