"""The hyper-reduced deformable-section model (models/reduced/deformable_hyper.py).

With every tetrahedron sampled at weight 1 the sampled body must be the plain model exactly —
gravity through one point per frame, fibers, cavities and effectors included; with an ECSW fit
it must follow the plain model closely with a fraction of the elements. The fit is block by
block (one sparse NNLS per pair of adjacent frames, hyper.blockwise_ecsw_fit). Measured for the
shipped calibrations' fits on `coarse` (deformable_hyper.TRAINING, block tolerance 3e-3): one
module 1100 of 6930 tets, calibration-test tips within 0.009 / 0.013 / 0.003 mm of the plain
model; two modules 2348 of 13860, 0.010 / 0.009 / 0.020 mm.
"""

from __future__ import annotations

import numpy as np
import pytest

from softbot_cli.models.base import solve_from_rest
from softbot_cli.models.loadcases import calibration_cases
from softbot_cli.models.reduced.deformable import SectionModel
from softbot_cli.models.reduced.deformable_hyper import (
    HyperSectionModel,
    fitted_reduction,
    frame_pairs,
    pair_contributions,
)
from softbot_cli.models.reduced.hyper import HyperReduction, TrainingSet, blockwise_ecsw_fit, sparse_nnls
from softbot_cli.models.system import MechanicsConfig

BASIS = ("affine", "anticlastic", "chambers", "pod3")
CONFIG = MechanicsConfig(young_kpa=100.0, rtol=1e-10)


@pytest.fixture(scope="module")
def plain(mesh1):
    return SectionModel(mesh1, CONFIG, basis=BASIS)


def _state(model, seed=0, scale=0.05):
    rng = np.random.default_rng(seed)
    mp = model.mapping
    return mp.retract(mp.rest_state(), scale * rng.standard_normal(mp.n_dofs))


def test_every_element_at_weight_one_is_the_plain_model(mesh1, plain):
    M = len(mesh1.tets)
    whole = HyperReduction(np.arange(M), np.ones(M), M, M, 0, 0.0, 0.0)
    h = HyperSectionModel(mesh1, CONFIG, basis=BASIS, reduction=whole)
    assert h.body.n_nodes == mesh1.n_nodes + h.mapping.n_frames  # every node, one gravity point per frame
    for m in (plain, h):
        m.system.set_pressures(np.array([120.0, 0.0, 40.0]))
    s = _state(plain)
    a, b = plain._evaluate(s, True), h._evaluate(s, True)
    assert np.abs(b.rho - a.rho).max() <= 1e-9 * np.abs(a.rho).max()
    assert np.abs(b.T - a.T).max() <= 1e-9 * np.abs(a.T).max()
    r_plain, r_hyper = (solve_from_rest(m, [100.0, 0.0, 0.0]) for m in (plain, h))
    assert np.linalg.norm(r_hyper.tip - r_plain.tip) < 1e-8
    assert np.abs(r_hyper.x - r_plain.x).max() < 1e-8  # the mesh's positions from the full mapping
    da, db = plain.load_sensitivities()["tip"], h.load_sensitivities()["tip"]
    for a, b in zip(da, db, strict=True):  # to 1e-9 of each sensitivity's scale, as the residual and tangent
        assert np.abs(b - a).max() <= 1e-9 * np.abs(a).max()
    wa, wb = plain.linearization().W_ea, h.linearization().W_ea
    assert np.abs(wb - wa).max() <= 1e-8 * np.abs(wa).max()


def test_sparse_nnls_run_to_the_end_is_scipys_nnls_optimum():
    """Each block's fit is this NNLS; with no tolerance to stop at it ends at the NNLS optimum,
    on problems whose optimum has a residual (b outside the cone of A's columns)."""
    from scipy.optimize import nnls

    rng = np.random.default_rng(1)
    for m, n in ((60, 25), (90, 60), (300, 200)):
        A = rng.normal(size=(m, n))
        b = rng.normal(size=m)
        x = sparse_nnls(A, b, 0.0)
        x_ref, res = nnls(A, b, maxiter=50 * n)
        assert res > 1e-3 * np.linalg.norm(b)  # a residual at the optimum
        assert np.all(x >= 0)
        assert abs(np.linalg.norm(A @ x - b) - res) <= 1e-10 * np.linalg.norm(b)
        assert np.abs(x - x_ref).max() <= 1e-8 * max(1.0, np.abs(x_ref).max())


def test_the_pair_contributions_are_each_elements_generalized_force(mesh1, plain):
    """τ_e on its block's rows is J_eᵀ g_e, and the blocks' rows scatter the elements' sum into
    the model's generalised elastic force."""
    s = _state(plain, seed=2)
    mp = plain.mapping
    block, rows = frame_pairs(plain)
    fo = mp.frame_of_node[mesh1.tets]
    assert np.all((fo == block[:, None]) | (fo == block[:, None] + 1))
    T = pair_contributions(plain, s, block)
    u, RPhi = mp.arms(s)
    g = plain.system.elastic_local(mp.positions(s, u))
    J = mp.jacobian(u, RPhi).toarray()  # (3N, n_q)
    for e in (0, len(mesh1.tets) // 2, len(mesh1.tets) - 1):
        nodes = mesh1.tets[e]
        tau = J[(3 * nodes[:, None] + np.arange(3)).ravel()].T @ g[e].ravel()
        r = rows[block[e]]
        assert np.allclose(T[e, r >= 0], tau[r[r >= 0]], rtol=1e-12, atol=1e-12 * np.abs(tau).max())
        assert np.all(np.delete(tau, r[r >= 0]) == 0.0) and np.all(T[e, r < 0] == 0.0)
    total = np.zeros(mp.n_dofs)
    np.add.at(total, rows[block][rows[block] >= 0], T[rows[block] >= 0])
    ref = mp.generalized(u, RPhi, plain.assembler.vector([g]))
    assert np.abs(total - ref).max() <= 1e-10 * np.abs(ref).max()


def test_the_blockwise_fit_keeps_elements_in_every_pair_of_frames(mesh1, plain):
    """Candidates are drawn per block, so every pair of adjacent frames has candidates and keeps
    elements, however few candidates in all; each block's force is met to the tolerance."""
    block, _ = frame_pairs(plain)
    states = [(None, _state(plain, seed=k, scale=0.02)) for k in range(4)]
    T = {id(st): pair_contributions(plain, st, block) for _, st in states}
    n_blocks = int(block.max()) + 1
    few = blockwise_ecsw_fit(lambda st: T[id(st)], states, block, TrainingSet(tolerance=1e-3, max_candidates=300))
    assert few.n_candidates <= 300 + n_blocks and np.all(few.weights > 0)
    assert np.all(np.bincount(block[few.elements], minlength=n_blocks) > 0)
    tol = 1e-3
    red = blockwise_ecsw_fit(lambda st: T[id(st)], states, block, TrainingSet(tolerance=tol, max_candidates=len(block)))
    assert red.info["blocks"] == n_blocks and np.all(np.bincount(block[red.elements], minlength=n_blocks) > 0)
    assert red.n_candidates == len(block) and len(red.elements) < len(block) // 2
    assert red.info["block_residual_max"] <= tol and red.relative_residual <= tol
    W = np.zeros(len(block))
    W[red.elements] = red.weights
    for _, st in states:  # each state's block forces from the weights, within the stacked bound
        for b in range(n_blocks):
            Tb = T[id(st)][block == b]
            err = np.linalg.norm(W[block == b] @ Tb - Tb.sum(axis=0))
            assert err <= tol * np.sqrt(len(states)) * np.linalg.norm(Tb.sum(axis=0))


def test_an_ecsw_fit_follows_the_plain_model_with_few_elements(mesh1, plain, tmp_path):
    config = MechanicsConfig(young_kpa=100.0)
    training = TrainingSet(n_random=8, tolerance=3e-3, max_candidates=len(mesh1.tets))
    red = fitted_reduction(mesh1, config, BASIS, training, tmp_path)
    assert len(red.elements) < 0.2 * len(mesh1.tets) and red.relative_residual <= 3e-3
    again = fitted_reduction(mesh1, config, BASIS, training, tmp_path)  # read back from the cache
    assert np.array_equal(again.elements, red.elements) and again.info["cache"].startswith(str(tmp_path))
    h = HyperSectionModel(mesh1, config, basis=BASIS, reduction=red)
    ref = SectionModel(mesh1, config, basis=BASIS)
    for name, p in calibration_cases(1).items():
        tips = [solve_from_rest(m, p).tip for m in (ref, h)]
        assert np.linalg.norm(tips[1] - tips[0]) < 0.05, name  # of tip motions of 5–20 mm


@pytest.mark.slow
def test_a_two_module_fit_follows_the_plain_model(mesh2, tmp_path):
    """Two modules: the fit the size's training set gives keeps every pair of frames and puts
    the calibration tests' tips within 0.05 mm of the plain model's (tip motions of 10–45 mm)."""
    config = MechanicsConfig(young_kpa=100.0)
    training = TrainingSet(n_random=8, tolerance=3e-3, max_candidates=len(mesh2.tets))
    red = fitted_reduction(mesh2, config, BASIS, training, tmp_path)
    h = HyperSectionModel(mesh2, config, basis=BASIS, reduction=red)
    ref = SectionModel(mesh2, config, basis=BASIS)
    block, _ = frame_pairs(ref)
    assert np.all(np.bincount(block[red.elements], minlength=red.info["blocks"]) > 0)
    assert len(red.elements) < 0.25 * len(mesh2.tets)
    for name, p in calibration_cases(2, mesh2.n_pairs).items():
        tips = [solve_from_rest(m, p).tip for m in (ref, h)]
        assert np.linalg.norm(tips[1] - tips[0]) < 0.05, name


def test_the_shipped_calibrations_come_with_their_fits():
    """`softbot run --reduced-kinematics sections --controller-model hyper` on the shipped
    calibrations, one and two modules, `medium` and `coarse`, trains nothing."""
    from softbot_cli.calibration.setup import controller_setup
    from softbot_cli.mesh.resolve import resolve_mesh
    from softbot_cli.models.reduced.deformable_hyper import TRAINING, reduction_key
    from softbot_cli.models.reduced.hyper import SHIPPED
    from softbot_cli.models.reduced.section_modes import DEFAULT_BASIS

    for n in (1, 2):
        for mesh in (None, "coarse"):
            setup = controller_setup(n, mesh, kinematics="sections", controller_model="hyper")
            m = resolve_mesh(n, setup.mesh)
            key = reduction_key(m, setup.mechanics, setup.basis or DEFAULT_BASIS[n], TRAINING[n])
            path = SHIPPED / f"sections-hyper-{key}.npz"
            assert path.exists(), (n, setup.mesh)
            red = HyperReduction.load(path)
            assert red.n_elements_total == len(m.tets) and red.relative_residual <= TRAINING[n].tolerance
