"""The deformable-section kinematics (models/reduced/sections.py, section_modes.py, deformable.py).

Measured when the tests were written (coarse mesh, one module, linear material, E = 100 kPa,
the full FEM with fibers): tip difference to the full FEM in the three calibration tests
(elongation, one pair, two pairs) — rigid model 3.65 / 11.4 / 9.33 mm; sections with the uniform
in-plane strain only 3.70 / 11.4 / 9.32 (no better); affine, anticlastic, chamber shapes and three
POD modes 0.045 / 0.085 / 0.143 mm.
"""

from __future__ import annotations

import numpy as np
import pytest

from softbot_cli.errors import UserError
from softbot_cli.models.base import solve_from_rest
from softbot_cli.models.full import FullModel
from softbot_cli.models.loadcases import calibration_cases
from softbot_cli.models.reduced.deformable import SectionModel
from softbot_cli.models.reduced.model import ReducedModel
from softbot_cli.models.reduced.section_modes import build_modes, check_basis
from softbot_cli.models.reduced.sections import SectionMapping
from softbot_cli.models.system import MechanicsConfig

ANALYTIC = ("affine", "anticlastic")  # modes that need no full-FEM solve
LEARNED = ("affine", "anticlastic", "chambers", "pod3")  # rest responses only


def _random_state(mapping: SectionMapping, seed: int = 0, scale: float = 0.05):
    rng = np.random.default_rng(seed)
    return mapping.retract(mapping.rest_state(), rng.normal(size=mapping.n_dofs) * scale)


def test_jacobian_and_geometric_term_match_finite_differences(mesh1):
    mapping = SectionMapping(mesh1.nodes, build_modes(mesh1, MechanicsConfig(), ANALYTIC))
    state = _random_state(mapping)
    f = np.random.default_rng(1).normal(size=(mesh1.n_nodes, 3))
    u, RPhi = mapping.arms(state)
    J = mapping.jacobian(u, RPhi).toarray()
    G = mapping.geometric(state, u, f)
    assert np.allclose(mapping.generalized(u, RPhi, f), J.T @ f.ravel(), rtol=1e-12, atol=1e-9)
    e = 1e-6
    Jfd, Gfd = np.zeros_like(J), np.zeros_like(G)
    for j in range(mapping.n_dofs):
        d = np.zeros(mapping.n_dofs)
        d[j] = e
        plus, minus = mapping.retract(state, d), mapping.retract(state, -d)
        Jfd[:, j] = (mapping.positions(plus) - mapping.positions(minus)).ravel() / (2 * e)
        tau = [mapping.generalized(*mapping.arms(s), f) for s in (plus, minus)]
        Gfd[:, j] = (tau[0] - tau[1]) / (2 * e)
    assert np.abs(J - Jfd).max() < 1e-7 * np.abs(Jfd).max()
    assert np.abs(G - Gfd).max() < 1e-7 * np.abs(Gfd).max()
    # the retraction and the increment are inverse to each other
    other = _random_state(mapping, seed=2)
    back = mapping.retract(state, mapping.increment(state, other))
    assert np.allclose(back.t, other.t) and np.allclose(back.R, other.R) and np.allclose(back.c, other.c)


def test_a_mesh_without_layers_is_refused(mesh1):
    rng = np.random.default_rng(0)
    nodes = mesh1.nodes + rng.normal(scale=0.01, size=mesh1.nodes.shape) * np.array([0, 0, 1.0])
    with pytest.raises(UserError, match="layered mesh"):
        SectionMapping(nodes, np.zeros((len(nodes), 3, 0)))
    with pytest.raises(UserError, match="unknown section mode set 'pod0'"):
        check_basis(("affine", "pod0"))


def test_rigid_sections_reproduce_the_rigid_beam_at_rest_and_in_rigid_motion(mesh1):
    mapping = SectionMapping(mesh1.nodes, build_modes(mesh1, MechanicsConfig(), ANALYTIC))
    assert np.allclose(mapping.positions(mapping.rest_state()), mesh1.nodes, rtol=0, atol=1e-12)
    # every free frame moved by the same rigid motion, no amplitudes: the layers move rigidly
    rot = np.array([0.0, 0.1, 0.0])
    dq = np.zeros((mapping.n_frames - 1, mapping.width))
    dq[:, 3:6] = rot
    x = mapping.positions(mapping.retract(mapping.rest_state(), dq.ravel()))
    layer = np.flatnonzero(mapping.frame_of_node == 3)
    d = np.linalg.norm(x[layer][:, None] - x[layer][None], axis=-1)
    d0 = np.linalg.norm(mesh1.nodes[layer][:, None] - mesh1.nodes[layer][None], axis=-1)
    assert np.allclose(d, d0, atol=1e-12)


@pytest.fixture(scope="module")
def learned(mesh1):
    return SectionModel(mesh1, MechanicsConfig(young_kpa=100.0, rtol=1e-10), basis=LEARNED)


def test_deformable_sections_free_the_model_of_locking(mesh1, learned):
    """Same mesh, same E = 100 kPa, no calibration: the rigid model is millimetres off the full FEM
    in every calibration test, the deformable sections a tenth of a millimetre."""
    cfg = MechanicsConfig(young_kpa=100.0)
    full, rigid = FullModel(mesh1, cfg), ReducedModel(mesh1, cfg)
    for name, p in calibration_cases(1).items():
        tips = [solve_from_rest(m, p).tip for m in (full, rigid, learned)]
        assert np.linalg.norm(tips[1] - tips[0]) > 3.0, name
        assert np.linalg.norm(tips[2] - tips[0]) < 0.2, name


def test_linearization_and_young_sensitivity_match_finite_differences(learned):
    m = learned
    p = np.array([40.0, 10.0, 0.0])
    m.reset()
    m.solve(p, warm_start=False)
    state = m.state
    lin = m.linearization()
    dE = m.tip_sensitivity_to_young()
    h = 0.5
    W = np.zeros((3, 3))
    for k in range(3):
        tips = []
        for s in (1, -1):
            m.state = state
            tips.append(m.solve(p + s * h * np.eye(3)[k]).tip)
        W[:, k] = (tips[0] - tips[1]) / (2 * h)
    assert np.abs(lin.W_ea - W).max() < 1e-4 * np.abs(W).max()
    tips = []
    for s in (1, -1):
        m.set_young(100.0 + s * 0.1)
        m.state = state
        tips.append(m.solve(p).tip)
    m.set_young(100.0)
    fd = (tips[0] - tips[1]) / 0.2
    assert np.abs(dE - fd).max() < 1e-4 * np.abs(fd).max()
    assert np.allclose(lin.W_aa, lin.W_aa.T) and np.all(np.linalg.eigvalsh(lin.W_aa) > 0)


def test_projected_stiffness_equals_the_sparse_product(mesh1, learned):
    m = learned
    state = _random_state(m.mapping, seed=3, scale=0.02)
    u, RPhi = m.mapping.arms(state)
    _, K = m.compiled.assemble(m.mapping.positions(state, u), True)
    J = m.mapping.jacobian(u, RPhi)[m.free]
    ref = (J.T @ (K @ J)).toarray()
    assert np.abs(m._stiffness(K, m.mapping.node_blocks(u, RPhi)) - ref).max() < 1e-10 * np.abs(ref).max()


def test_calibrated_and_run_from_the_command_line(run_main, tmp_path, monkeypatch):
    """`softbot calibrate --reduced-kinematics sections` fits a physical E (the full FEM's 100 kPa
    within 20 %; the rigid model's is 29 kPa) and records the kinematics; `softbot run` controls
    with that model, and refuses it under a rigid calibration."""
    import json

    import yaml

    from softbot_cli.resources import data_dir

    monkeypatch.setenv("SOFTBOT_CACHE_DIR", str(tmp_path / "cache"))
    cal = tmp_path / "sections.yaml"
    code, out, err = run_main(
        "calibrate", "--mesh", "coarse", "--reduced-kinematics", "sections", "--out", str(cal), "--json"
    )
    assert code == 0, err
    fit = json.loads(out)
    assert 80.0 < fit["young_kpa"] < 120.0 and max(fit["errors_after_mm"].values()) < 0.25
    assert yaml.safe_load(cal.read_text())["settings"]["kinematics"] == "sections"
    assert list((tmp_path / "cache").glob("sections-*.npz"))  # the section modes, built once and kept
    tips = {}
    for model, extra in (("full", []), ("reduced", ["--reduced-kinematics", "sections", "--calibration", str(cal)])):
        code, out, err = run_main(
            "simulate", "--model", model, "--mesh", "coarse", "--pressure", "120,0,40", "--json", *extra
        )
        assert code == 0, err
        tips[model] = np.array(json.loads(out)["tip"])
    assert json.loads(out)["kinematics"] == "sections"
    assert np.linalg.norm(tips["reduced"] - tips["full"]) < 0.25  # a load case it was not fitted on
    exp = yaml.safe_load((data_dir("experiments") / "exp2.yaml").read_text())
    exp["protocol"].update(lead_in_steps=3, laps=1, trajectories=exp["protocol"]["trajectories"][:1])
    exp["protocol"]["trajectories"][0]["steps_per_lap"] = 6
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(exp))
    common = ["run", "exp2", "--config", str(tmp_path / "tiny.yaml"), "--plant", "reduced", "--mesh", "coarse"]
    common += ["--model-mesh", "coarse", "--no-progress", "--reduced-kinematics", "sections", "--jobs", "1"]
    common += ["--allow-unreachable"]  # a lap of 6 steps is faster than the rate limit allows
    code, out, err = run_main(*common, "--calibration", str(cal), "--out", str(tmp_path / "run.mcap"), "--json")
    assert code == 0, err
    assert json.loads(out)["steps"] == 9
    from softbot_cli.logs.mcap import read_log

    meta = read_log(tmp_path / "run.mcap").meta
    assert meta["model"]["kinematics"] == "sections" and meta["model"]["controller_model"] == "plain"


def test_the_band_solver_equals_a_dense_solve(learned):
    from softbot_cli.models.reduced.sections import band_lu, band_solve

    m = learned
    m.reset()
    m.solve(np.array([60.0, 0.0, 20.0]), warm_start=False)
    pt = m._evaluate(m.state, True)
    bw = 2 * m.mapping.width - 1
    i, j = np.nonzero(pt.T)
    assert np.abs(i - j).max() <= bw  # neighbouring frames only
    LU = pt.T.copy()
    assert band_lu(LU, bw) > 1e-8
    b = np.random.default_rng(0).normal(size=(m.n_dofs, 2))
    assert np.allclose(band_solve(LU, bw, b), np.linalg.solve(pt.T, b), rtol=1e-9, atol=1e-12)
