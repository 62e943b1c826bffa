"""The hyper-reduced model as the controller's model (models/reduced/hyper.py, cavity.py,
compiled.py): its reduced terms against the plain model's, its fit and cache, that it reproduces
the plain model along the experiments' paths and in the calibration tests, that no per-step work
touches the full mesh, and its selection through `softbot run --controller-model` and
`softbot bench --control`."""

from __future__ import annotations

import numpy as np
import pytest

from softbot_cli.models.reduced.hyper import (
    SHIPPED,
    HyperReducedModel,
    HyperReduction,
    TrainingSet,
    compare_to_plain,
    fitted_reduction,
    reduction_key,
    sparse_nnls,
)
from softbot_cli.models.reduced.model import ReducedModel
from softbot_cli.models.system import MechanicsConfig

CFG = MechanicsConfig(material="linear", young_kpa=30.0)
TIP_TOL_MM = 0.05


def bent(model, scale: float = 0.7):
    rng = np.random.default_rng(3)
    dq = np.zeros(model.n_dofs)
    for j in range(model.n_dofs // 6):
        dq[6 * j : 6 * j + 3] = scale * np.array([0.1 * j, -0.05 * j, 0.02 * j]) + 0.01 * rng.normal(size=3)
        dq[6 * j + 3 : 6 * j + 6] = scale * np.array([0.015 * j, 0.01 * j, 0.004 * j]) + 0.002 * rng.normal(size=3)
    return model.beam.retract(model.beam.rest_state(), dq)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """An empty cache and no shipped fits: the fits this module's models build are trained here."""
    from softbot_cli.models.reduced import hyper as hyper_mod

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(hyper_mod, "SHIPPED", tmp_path_factory.mktemp("no-shipped-fits"))
        yield tmp_path_factory.mktemp("hyper-cache")


def controller_mechanics(n: int) -> MechanicsConfig:
    from softbot_cli.calibration.setup import controller_setup

    return controller_setup(n, "coarse").mechanics


@pytest.fixture(scope="module")
def models(mesh1, mesh2, cache):
    """(plain, hyper) controller models per module count on `coarse` (calibrated E): one module's
    fit trained here, into the cache the setup, run and bench tests below share; two modules' the
    shipped fit a run on `coarse` uses."""
    out = {}
    for n, m in ((1, mesh1), (2, mesh2)):
        mech = controller_mechanics(n)
        plain = ReducedModel(m, mech)
        if n == 1:
            out[n] = (plain, HyperReducedModel(m, mech, cache=cache))
            continue
        shipped = HyperReduction.load(SHIPPED / f"hyper-{reduction_key(m, mech, plain.frame_z, TrainingSet())}.npz")
        out[n] = (plain, HyperReducedModel(m, mech, reduction=shipped))
    return out


def rel(a, b) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


# --- the reduced terms are the plain model's terms ------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2])
def test_every_reduced_term_equals_the_plain_model_with_all_elements_sampled(n, mesh1, mesh2):
    mesh = mesh1 if n == 1 else mesh2
    plain = ReducedModel(mesh, CFG)
    everything = HyperReduction(np.arange(len(mesh.tets)), np.ones(len(mesh.tets)), len(mesh.tets), 0, 0, 0.0, 0.0)
    hyp = HyperReducedModel(mesh, CFG, reduction=everything)
    p = np.linspace(30.0, 220.0, mesh.n_pairs)
    for m in (plain, hyp):
        m.system.set_pressures(p)
    state = bent(plain)
    fp, fh = plain._frames(state), hyp._frames(state)
    for name in ("t", "R", "B", "T"):
        assert np.abs(getattr(fp, name) - getattr(fh, name)).max() < 1e-13, name
    cav_p, cav_h = plain._cavity_pass(fp, True), hyp._cavity_pass(fh, True)
    for a, b in zip(cav_h, cav_p):
        assert rel(a, b) < 1e-11  # moment tensors instead of triangles: round-off only
    rng = np.random.default_rng(1)
    K = rng.normal(size=(plain.groups.n_pairs, 6, 6))
    M = rng.normal(size=(plain.groups.n_groups, 3, 3))
    assert rel(hyp._assemble_tangent(state, fh, K, M), plain._assemble_tangent(state, fp, K, M)) < 1e-13
    r_p, T_p = plain.evaluate(state)
    r_h, T_h = hyp.evaluate(state)
    assert rel(r_h, r_p) < 1e-11 and rel(T_h, T_p) < 1e-12
    dq = 0.1 * rng.normal(size=plain.n_dofs)
    s_p, s_h = plain.beam.retract(state, dq), hyp._retract(state, dq)
    assert np.abs(s_p.R - s_h.R).max() < 1e-14 and np.abs(s_p.t - s_h.t).max() < 1e-13
    assert np.abs(hyp._increment(state, s_p) - plain._increment(state, s_p)).max() < 1e-13
    for key in plain.observers:
        assert np.abs(hyp._point(key, fh) - plain._point(key, fp)).max() < 1e-12
        assert rel(hyp._effector_rows(key, fh), plain._effector_rows(key, fp)) < 1e-13
    # x of the hyper model's frames: only the sampled elements' nodes (here all of them)
    assert fh.x.shape == (len(np.unique(mesh.tets)), 3)


@pytest.mark.slow
def test_no_per_step_work_touches_the_full_mesh(models, monkeypatch):
    from softbot_cli.models import effectors
    from softbot_cli.models.reduced import projection, projection_kernels

    plain, hyp = models[1]
    hyp.reset()
    hyp.solve(np.zeros(3))
    hyp.linearization()

    def forbidden(*a, **k):
        raise AssertionError("a full-mesh pass in the control step")

    monkeypatch.setattr(projection_kernels, "project_triangles", forbidden)
    monkeypatch.setattr(projection, "rigid_positions", forbidden)
    monkeypatch.setattr(hyp.beam, "positions", forbidden)
    monkeypatch.setattr(hyp.beam, "jacobian", forbidden)
    monkeypatch.setattr(effectors.PointObserver, "__call__", forbidden)
    for p in ([40.0, 0.0, 10.0], [80.0, 0.0, 20.0], [120.0, 30.0, 0.0]):
        lin = hyp.linearization()
        res = hyp.solve(np.array(p))
        assert res.converged and lin.W_ea.shape == (3, 3)
    assert hyp._eval is not None and len(hyp._eval.frames.x) == len(hyp._nodes) < 0.5 * plain.mesh.n_nodes
    monkeypatch.undo()
    assert np.abs(hyp.observers["tip"](res.x) - res.tip).max() < 1e-12  # x on request, consistent with the tip


# --- the fit, the training set, the cache ------------------------------------------------------------------


def test_sparse_nnls_stops_at_its_tolerance_with_few_columns():
    from scipy.optimize import nnls

    rng = np.random.default_rng(0)
    A = np.abs(rng.normal(size=(40, 300)))
    x_true = np.zeros(300)
    x_true[rng.choice(300, 12, replace=False)] = rng.uniform(0.5, 2.0, 12)
    b = A @ x_true
    counts = []
    for tol in (1e-1, 1e-2, 1e-8):
        x = sparse_nnls(A, b, tol)
        assert np.all(x >= 0) and np.linalg.norm(A @ x - b) <= tol * np.linalg.norm(b)
        counts.append(np.count_nonzero(x))
    assert counts == sorted(counts) and counts[0] < counts[-1] <= A.shape[0]  # looser: fewer columns
    x_ref, res = nnls(A, b)
    assert res < 1e-8 * np.linalg.norm(b)  # the same problem, solved exactly by scipy too


def test_training_set_covers_the_protocols_pressure_range():
    from softbot_cli.control.qp import QPSettings
    from softbot_cli.experiment.protocol import load_experiment

    for n_pairs in (3, 6):
        ps = np.array(TrainingSet().pressures(n_pairs))
        assert np.all(ps >= 0)
        for exp in ("exp1", "exp2", "exp3"):
            qp = load_experiment(exp).controller.qp
            assert ps.max() >= qp.p_max_kpa and QPSettings().p_max_kpa <= ps.max()
        assert np.all(ps.max(axis=0) >= 0.9 * TrainingSet().p_max_kpa)  # every pair near the top
        assert (ps == 0).any(axis=1).sum() > len(ps) // 3  # sparse patterns: one-sided bends


@pytest.mark.slow
def test_the_fit_is_cached_by_mesh_mechanics_and_training_set(models, mesh1, cache, monkeypatch):
    _, hyp = models[1]
    cfg = controller_mechanics(1)
    plain = ReducedModel(mesh1, cfg)
    key = reduction_key(mesh1, cfg, plain.frame_z, TrainingSet())
    assert (cache / f"hyper-{key}.npz").exists()
    # a second model reads the cache: no training
    from softbot_cli.models.reduced import hyper as hyper_mod

    monkeypatch.setattr(hyper_mod, "training_states", lambda *a, **k: pytest.fail("trained again"))
    again = HyperReducedModel(mesh1, cfg, cache=cache)
    assert np.array_equal(again.reduction.elements, hyp.reduction.elements)
    assert np.array_equal(again.reduction.weights, hyp.reduction.weights)
    assert again.describe()["cache"].endswith(".npz") and again.describe()["training"]["p_max_kpa"] == 250.0
    other_e = MechanicsConfig(material="linear", young_kpa=cfg.young_kpa + 1.0)
    assert key != reduction_key(mesh1, other_e, plain.frame_z, TrainingSet())
    assert key != reduction_key(mesh1, cfg, plain.frame_z, TrainingSet(seed=1))
    assert key != reduction_key(mesh1, cfg, plain.frame_z[::2], TrainingSet())
    monkeypatch.undo()
    # an unreadable cache file is refitted and replaced
    bad = cache / f"hyper-{key}.npz"
    assert bad.exists()
    saved = bad.read_bytes()
    bad.write_bytes(b"not an npz")
    red = fitted_reduction(mesh1, cfg, None, TrainingSet(), cache)
    assert red.relative_residual <= TrainingSet().tolerance and len(red.elements) > 0
    stored = HyperReduction.load(bad)  # replaced by the refit (the parallel solves may round it apart)
    assert np.array_equal(stored.elements, red.elements) and np.array_equal(stored.weights, red.weights)
    bad.write_bytes(saved)


# --- it reproduces the plain model -------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 2])
def test_calibration_tests_tips_within_0_05_mm_of_the_plain_model(models, n):
    plain, hyp = models[n]
    diffs = compare_to_plain(plain, hyp)
    assert len(diffs) == 3 and max(diffs.values()) < TIP_TOL_MM, diffs
    assert len(hyp.reduction.elements) < 0.2 * len(plain.mesh.tets)


def _open_loop_commands(plain, exp, laps: int = 1, stride: int = 1):
    """Targets and commands of the protocol's open-loop run on the plain model (ControlLoop)."""
    from softbot_cli.campaigns.controlbench import run_loop
    from softbot_cli.experiment.protocol import targets

    ys = np.array([t.desired for t in targets(exp, None, laps)])[::stride]
    out = run_loop(plain, exp, ys, "open")
    return out["_commands"], out["_tips"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["exp1", "exp2", "exp3"])
def test_tips_within_0_05_mm_of_the_plain_model_along_every_experiment_path(models, name):
    from softbot_cli.campaigns.controlbench import replay
    from softbot_cli.experiment.protocol import load_experiment

    exp = load_experiment(name)
    plain, hyp = models[exp.protocol.modules]
    commands, tips = _open_loop_commands(plain, exp, stride=2 if name == "exp1" else 1)
    assert commands.max() > 100.0  # the paths do bend the robot
    d = np.linalg.norm(replay(hyp, commands) - tips, axis=1)
    assert d.max() < TIP_TOL_MM, (name, d.max())


# --- selection: setup, run, meta, bench ---------------------------------------------------------------------


def test_controller_setup_builds_the_chosen_model(monkeypatch, cache):
    from softbot_cli.calibration.setup import controller_setup
    from softbot_cli.errors import UserError

    monkeypatch.setenv("SOFTBOT_CACHE_DIR", str(cache))
    plain = controller_setup(1, "coarse", controller_model="plain")
    assert plain.controller_model == "plain" and type(plain.build()) is ReducedModel
    setup = controller_setup(1, "coarse", controller_model="hyper")
    model = setup.build()
    assert isinstance(model, HyperReducedModel)
    desc = setup.describe(model.mesh, model)
    assert desc["controller_model"] == "hyper"
    assert desc["reduction"]["elements"] == len(model.reduction.elements)
    assert desc["reduction"]["training"]["p_max_kpa"] == 250.0
    with pytest.raises(UserError, match="controller model"):
        controller_setup(1, "coarse", controller_model="fast")


@pytest.mark.slow
def test_run_uses_the_hyper_controller_model_by_default_and_records_it_in_meta(run_main, tmp_path, monkeypatch, cache):
    from softbot_cli.calibration.setup import DEFAULT_CONTROLLER_MODEL
    from softbot_cli.experiment.runner import RunOptions
    from softbot_cli.logs.mcap import read_log

    assert RunOptions().controller_model is None and DEFAULT_CONTROLLER_MODEL["rigid"] == "hyper"
    monkeypatch.setenv("SOFTBOT_CACHE_DIR", str(cache))
    out = tmp_path / "hyper.mcap"
    code, _, err = run_main(
        "run", "exp2", "--plant", "reduced", "--trajectory", "C40", "--laps", "1", "--mesh", "coarse",
        "--model-mesh", "coarse", "--out", str(out), "--no-progress", "--allow-unreachable",
    )  # fmt: skip
    assert code == 0, err
    meta = read_log(out).meta
    assert meta["model"]["controller_model"] == "hyper"
    assert meta["model"]["reduction"]["elements"] > 0 and meta["model"]["reduction"]["training_states"] > 1
    code, _, err = run_main("run", "exp2", "--controller-model", "fast", "--out", str(tmp_path / "x.mcap"))
    assert code == 2 and "fast" in err


def test_bench_control_reports_both_models(monkeypatch, cache):
    from softbot_cli.campaigns.controlbench import control_bench, human

    monkeypatch.setenv("SOFTBOT_CACHE_DIR", str(cache))
    r = control_bench((1,), steps=12, mesh="coarse", rig_repetitions=0)
    row = r["results"]["1"]
    assert set(row["models"]) == {"plain", "hyper"}
    for desc in row["models"].values():
        for loop in ("closed", "open"):
            s = desc[loop]["step_ms"]
            assert 0 < s["median"] <= s["p99"] <= s["max"] and desc[loop]["steps"] == 12
    assert row["tip_difference_mm"]["max"] < TIP_TOL_MM
    assert "hyper" in human(r) and r["machine"]["load_average"] is not None


def test_bench_control_times_the_loop_on_the_emulated_rig(tmp_path):
    import yaml

    from softbot_cli.campaigns.controlbench import human, rig_jitter
    from softbot_cli.resources import data_dir

    rig = yaml.safe_load((data_dir("experiments") / "rig-emulated.yaml").read_text())
    rig["emulator"].update(physics="linear", speed=20)  # 400 steps in about 2 s of wall time
    rig["safety"].update(max_position_age_s=2.0)
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(rig))
    r = rig_jitter(1, "plain", rig=str(path), mesh="coarse")
    t = r["timing"]
    assert r["steps"] == t["steps"] == 400 and t["period_target_ms"] == pytest.approx(5.0)
    assert t["period_ms"]["median"] > 0 and 0 <= t["deadline_missed"] <= 400
    assert r["met"] == (t["deadline_missed"] == 0 and abs(t["period_ms"]["p99"] - 5.0) <= 5.0)
    text = human(
        {
            "steps": 0,
            "mesh": "coarse",
            "machine": {"load_average_before": 0, "load_average": 0},
            "results": {},
            "rig": r,
        }
    )
    assert "deadlines missed" in text and ("met" in text)
