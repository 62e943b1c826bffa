"""The fast paths equal the reference formulation.

Compiled element kernels (fem/kernels.py, fem/material_kernels.py) against the numpy kernels; the full model's one-pass
assembly against Assembler.vector/matrix; the reduced model's projection onto rigid node groups
against J, the sparse 3N × 3N K and Jᵀ K J + G; statics, linearisations and the calibration
derivative against the same quantities computed from the reference path. Everything to 1e-10
relative (max |a − b| / max |b|) unless a solver tolerance is involved, where the bound is stated.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp
from fem_fixtures import box_mesh, element_forces_tangents

from softbot_cli.errors import ConvergenceError
from softbot_cli.fem.corotational import Corotational
from softbot_cli.fem.material_kernels import MATERIAL_COROTATIONAL, MATERIAL_NEOHOOKEAN
from softbot_cli.fem.neohookean import NeoHookean
from softbot_cli.fem.tet import lame, tet_rest
from softbot_cli.mesh.resolve import resolve_mesh
from softbot_cli.models.full import FullModel
from softbot_cli.models.reduced.model import ReducedModel
from softbot_cli.models.reduced.rotations import exp_so3
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.numerics import linsolve
from softbot_cli.numerics.newton import modified_newton, newton
from softbot_cli.units import KPA

pytestmark = pytest.mark.slow  # physics and end-to-end checks: `make test`, not `make test-fast`

E, NU = 0.1, 0.45
MATERIALS = {
    "linear": (Corotational, MATERIAL_COROTATIONAL),
    "neohookean": (NeoHookean, MATERIAL_NEOHOOKEAN),
}


def rel(a, b) -> float:
    a = a.toarray() if sp.issparse(a) else np.asarray(a)
    b = b.toarray() if sp.issparse(b) else np.asarray(b)
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.fixture(scope="module")
def coarse():
    return resolve_mesh(1, "coarse")


def bent_state(model: ReducedModel, scale: float = 1.0):
    """A deformed beam state: bending, twist and stretch growing along the robot."""
    rng = np.random.default_rng(3)
    dq = np.zeros(model.n_dofs)
    for j in range(model.n_dofs // 6):
        dq[6 * j : 6 * j + 3] = scale * np.array([0.1 * j, -0.05 * j, 0.02 * j]) + 0.01 * rng.normal(size=3)
        dq[6 * j + 3 : 6 * j + 6] = scale * np.array([0.015 * j, 0.01 * j, 0.004 * j]) + 0.002 * rng.normal(size=3)
    return model.beam.retract(model.beam.rest_state(), dq)


# --- element kernels -----------------------------------------------------------------------------


@pytest.mark.parametrize("material", list(MATERIALS))
def test_element_kernels_match_the_numpy_reference(material):
    X, tets = box_mesh(3, 2.0, jitter=0.15)
    rng = np.random.default_rng(4)
    x = (X + 0.1 * rng.normal(size=X.shape)) @ exp_so3(np.array([0.9, -1.7, 0.4])).T  # strain + rotation
    rest = tet_rest(X, tets)
    cls, code = MATERIALS[material]
    f_ref, K_ref = cls(rest, E, NU).force(x[tets])
    f, K, bad = element_forces_tangents(code, x, tets, rest, *lame(E, NU))
    assert bad == 0 and rel(f, f_ref) < 1e-10 and rel(K, K_ref) < 1e-10


def test_corotational_kernel_handles_inverted_elements_like_the_reference():
    X, tets = box_mesh(2, 2.0, jitter=0.1)
    x = X.copy()
    x[:, 2] *= -1.0  # every element inverted: the polar factor needs the reflection fix
    x = (x + 0.05 * np.random.default_rng(8).normal(size=x.shape)) @ exp_so3(np.array([0.3, 0.2, -0.5])).T
    rest = tet_rest(X, tets)
    f_ref, K_ref = Corotational(rest, E, NU).force(x[tets])
    f, K, bad = element_forces_tangents(MATERIAL_COROTATIONAL, x, tets, rest, *lame(E, NU))
    assert bad == 0 and rel(f, f_ref) < 1e-10 and rel(K, K_ref) < 1e-10


def test_neohookean_kernel_reports_inverted_elements():
    X, tets = box_mesh(2, 2.0)
    x = X.copy()
    x[:, 2] *= -1.0
    rest = tet_rest(X, tets)
    assert element_forces_tangents(MATERIAL_NEOHOOKEAN, x, tets, rest, *lame(E, NU))[2] == len(tets)


# --- full model -------------------------------------------------------------------------------------


@pytest.mark.parametrize("material", list(MATERIALS))
def test_full_assembly_matches_the_reference(coarse, material):
    model = FullModel(coarse, MechanicsConfig(material=material))
    model.system.set_pressures(np.array([150.0, 40.0, 0.0]))
    x = coarse.nodes + 0.05 * np.random.default_rng(5).normal(size=coarse.nodes.shape)
    r, K = model.evaluate(x)
    r_ref, K_ref = model.evaluate_reference(x)
    assert rel(r, r_ref) < 1e-10 and rel(K, K_ref) < 1e-10
    assert rel(model.residual(x), r_ref) < 1e-10
    assert abs(K - K.T).max() < 1e-12 * abs(K).max()  # every field is a potential: symmetric tangent


def test_full_solve_with_factorisation_reuse_matches_plain_newton_on_the_reference(coarse):
    cfg = MechanicsConfig(rtol=1e-11)
    p = np.array([60.0, 0.0, 20.0])
    fast = FullModel(coarse, cfg)
    res = fast.solve(p)
    assert res.converged and fast.last_newton.tangents < res.iterations  # factorisations were reused
    ref = FullModel(coarse, cfg, solver="superlu")
    ref.system.set_pressures(p)

    def step(K, r):
        return linsolve.factorize(K, "superlu")(r)

    out = newton(coarse.nodes.copy(), ref.evaluate_reference, step, ref._retract, ref.tolerance())
    tip_ref = ref.observers["tip"](out.state)
    disp = np.linalg.norm(tip_ref - [0, 0, coarse.geometry.tip_z])
    assert np.linalg.norm(res.tip - tip_ref) < 1e-8 * disp


def test_full_linearization_matches_a_reference_solve(coarse):
    model = FullModel(coarse, MechanicsConfig())
    model.solve(np.array([40.0, 0.0, 0.0]))
    lin = model.linearization()
    _, K = model.evaluate_reference(model.x)
    free = model.assembler.free
    Ha = model.system.pair_volume_gradients(model.x).reshape(3, -1)[:, free]
    sol = linsolve.factorize(K, "superlu")(np.ascontiguousarray(Ha.T))
    H = model.observers["tip"].matrix(coarse.n_nodes)[:, free]
    assert rel(lin.W_ea, np.asarray(H @ sol) * KPA) < 1e-9
    W_aa = Ha @ sol * KPA
    assert rel(lin.W_aa, 0.5 * (W_aa + W_aa.T)) < 1e-9


# --- reduced model ------------------------------------------------------------------------------------


@pytest.mark.parametrize("material", list(MATERIALS))
def test_reduced_evaluate_matches_j_transpose_k_j(coarse, material):
    model = ReducedModel(coarse, MechanicsConfig(material=material))
    model.system.set_pressures(np.array([150.0, 40.0, 0.0]))
    state = bent_state(model)
    r, T = model.evaluate(state)
    r_ref, T_ref = model.evaluate_reference(state)
    assert rel(r, r_ref) < 1e-10 and rel(T, T_ref) < 1e-10
    # pressure-only change: recombined from the stored per-pair cavity terms, no element pass
    passes = dict(model.passes)
    model.system.set_pressures(np.array([0.0, 90.0, 30.0]))
    r2, T2 = model.evaluate(state)
    assert model.passes == passes
    r2_ref, T2_ref = model.evaluate_reference(state)
    assert rel(r2, r2_ref) < 1e-10 and rel(T2, T2_ref) < 1e-10


def test_reduced_projection_on_an_unlayered_mesh(coarse):
    """Nodes off the layer planes: every node its own group, elements spanning 4 groups."""
    rng = np.random.default_rng(6)
    z = coarse.nodes[:, 2]
    free = (z > 0.5) & (z < coarse.geometry.tip_z - 0.5)
    nodes = coarse.nodes.copy()
    nodes[free, 2] += rng.uniform(-0.05, 0.05, free.sum())
    mesh = dataclasses.replace(coarse, nodes=nodes)
    model = ReducedModel(mesh, MechanicsConfig())
    assert model.groups.n_groups > 0.5 * mesh.n_nodes and model.groups.tet_tables[1].max() == 4
    model.system.set_pressures(np.array([100.0, 0.0, 50.0]))
    state = bent_state(model)
    r, T = model.evaluate(state)
    r_ref, T_ref = model.evaluate_reference(state)
    assert rel(r, r_ref) < 1e-10 and rel(T, T_ref) < 1e-10


def test_reduced_tangent_is_the_derivative_of_the_residual(coarse):
    model = ReducedModel(coarse, MechanicsConfig())
    model.system.set_pressures(np.array([120.0, 0.0, 30.0]))
    state = bent_state(model, 0.5)
    T = model.tangent(state).T
    h = 1e-6
    fd = np.empty_like(T)
    for j in range(model.n_dofs):
        e = np.zeros(model.n_dofs)
        e[j] = h
        fd[:, j] = -(model.residual(model.beam.retract(state, e)) - model.residual(model.beam.retract(state, -e))) / (
            2 * h
        )
    assert rel(T, fd) < 1e-6


def test_reduced_statics_linearization_and_young_derivative_match_the_reference(coarse):
    cfg = MechanicsConfig(rtol=1e-11)
    p = np.array([150.0, 30.0, 0.0])
    fast = ReducedModel(coarse, cfg)
    res = fast.solve(p)
    ref = ReducedModel(coarse, cfg)
    res_ref = ref.solve_reference(p)
    disp = np.linalg.norm(res_ref.tip - [0, 0, coarse.geometry.tip_z])
    assert np.linalg.norm(res.tip - res_ref.tip) < 1e-10 * disp

    # W_ea, W_aa and dtip/dE at the fast solution, from the reference tangent and J
    lin = fast.linearization()
    dtip = fast.tip_sensitivity_to_young()
    state = fast.state
    _, T = fast.evaluate_reference(state)
    J = fast.beam.jacobian(state)
    x = fast.beam.positions(state)
    Ha = fast.system.pair_volume_gradients(x).reshape(3, -1)
    HaJ = np.asarray(J.T @ Ha.T).T
    sol = np.linalg.solve(T, HaJ.T)
    He = fast.observers["tip"].matrix(coarse.n_nodes)
    assert rel(lin.W_ea, np.asarray(He @ (J @ sol)) * KPA) < 1e-10
    W_aa = HaJ @ sol * KPA
    assert rel(lin.W_aa, 0.5 * (W_aa + W_aa.T)) < 1e-10
    loc = fast.system.elastic_local(x)
    f_el = np.bincount(
        (3 * coarse.tets[:, :, None] + np.arange(3)).ravel(), weights=loc.ravel(), minlength=coarse.n_dofs
    )
    dq = -np.linalg.solve(T, J.T @ (f_el / fast.system.young_kpa))
    assert rel(dtip, np.asarray(He @ (J @ dq)).ravel()) < 1e-10


def test_reduced_warm_started_steps_track_the_reference(coarse):
    """A few control-like steps (predictor, reused tangents, Broyden) land where plain Newton on
    the reference formulation lands."""
    cfg = MechanicsConfig(rtol=1e-10)
    fast, ref = ReducedModel(coarse, cfg), ReducedModel(coarse, cfg)
    for p in ([20.0, 0.0, 0.0], [30.0, 5.0, 0.0], [38.0, 12.0, 0.0], [44.0, 20.0, 0.0], [30.0, 30.0, 10.0]):
        fast.linearization()
        res = fast.solve(np.array(p))
        res_ref = ref.solve_reference(np.array(p))
        assert res.converged
        assert np.linalg.norm(res.tip - res_ref.tip) < 1e-8


def test_secant_updates_keep_the_factorisation_and_solve_the_updated_matrix():
    """Broyden updates of the reduced tangent by Sherman–Morrison: solves agree with a dense solve
    of the primal update T' = T + (y − T d) dᵀ/dᵀd, which maps d to y, with no new LU."""
    from softbot_cli.models.reduced.model import _Tangent

    rng = np.random.default_rng(3)
    n = 12
    tg = _Tangent(None, np.zeros(3), rng.normal(size=(n, n)) + n * np.eye(n))
    b = rng.normal(size=(n, 2))
    tg.solve(b)
    lu = tg._lu
    for _ in range(3):
        d, y = rng.normal(size=n), rng.normal(size=n) + 5.0 * rng.normal(size=n)
        tg = tg.secant(d, y)
        assert tg._lu is lu and tg.state is None
        np.testing.assert_allclose(tg.matrix @ d, y, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(tg.solve(b), np.linalg.solve(tg.matrix, b), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tg.solve(b[:, 0]), np.linalg.solve(tg.matrix, b[:, 0]), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("kind, budget", [("reduced", 4), ("full", 16)])
def test_failed_newton_falls_back_to_load_steps(coarse, kind, budget):
    """A 200 kPa jump from rest with a small iteration budget fails in one step (the full model
    needs 27 iterations, the reduced 8); the pressure change is then retried in load steps and
    lands on the same equilibrium."""
    cls = ReducedModel if kind == "reduced" else FullModel
    tight = cls(coarse, MechanicsConfig(max_iterations=budget))
    res = tight.solve(np.array([200.0, 0.0, 0.0]))
    assert res.converged and tight.load_step_retries == 1
    ref = cls(coarse, MechanicsConfig())
    for p in (50.0, 100.0, 150.0, 200.0):
        res_ref = ref.solve(np.array([p, 0.0, 0.0]))
    assert np.linalg.norm(res.tip - res_ref.tip) < 1e-4


# --- solvers --------------------------------------------------------------------------------------------


def test_sparse_backends_solve_the_fem_tangent(coarse):
    model = FullModel(coarse, MechanicsConfig())
    model.system.set_pressures(np.array([100.0, 0.0, 0.0]))
    _, K = model.evaluate(coarse.nodes)
    b = np.random.default_rng(7).normal(size=K.shape[0])
    for name in linsolve.available():
        solver = linsolve.SparseSolver(name)
        solve = solver.factorize(K)
        x = solve(b)
        assert np.linalg.norm(K @ x - b) < 1e-9 * np.linalg.norm(b), name
        X = solve(np.column_stack([b, 2 * b]))
        assert np.abs(X[:, 1] - 2 * x).max() < 1e-8 * np.abs(x).max(), name
        if name.startswith("pardiso"):  # symbolic analysis reused; an old factorisation is refused
            solve2 = solver.factorize(K * 2.0)
            assert np.abs(solve2(b) - 0.5 * x).max() < 1e-8 * np.abs(x).max()
            with pytest.raises(linsolve.StaleFactorization):
                solve(b)


def test_modified_newton_reuses_updates_and_refreshes_tangents():
    """F(u) = u + 0.3 u³ − c (componentwise): converges; tangent evaluations counted."""
    c = np.array([1.0, -2.0, 0.5])
    calls = {"tangent": 0}

    def residual(u):
        return -(u + 0.3 * u**3 - c)

    def tangent(u):
        calls["tangent"] += 1
        return np.diag(1.0 + 0.9 * u**2)

    def secant(T, d, r_old, r_new):
        return T + np.outer((r_old - r_new) - T @ d, d / (d @ d))

    def step(T, r):
        return np.linalg.solve(T, r)

    u0 = np.zeros(3)
    res = modified_newton(
        u0, residual, tangent, step, lambda u, d: u + d, 1e-12, tangent0=np.eye(3), secant=secant, tangent_cost=4.0
    )
    assert res.converged and np.abs(residual(res.state)).max() < 1e-12
    assert res.tangents == calls["tangent"] < res.iterations
    with pytest.raises(ConvergenceError):
        modified_newton(u0, residual, tangent, step, lambda u, d: u + d, 1e-12, max_iterations=1, tangent0=np.eye(3))


# --- hyper-reduced extra mode -------------------------------------------------------------------------


def test_hyper_reduced_model_keeps_the_calibration_tips_within_0_1_mm(coarse):
    from softbot_cli.models.reduced.hyper import HyperReducedModel, compare_to_plain

    cfg = MechanicsConfig()
    plain = ReducedModel(coarse, cfg)
    hyper = HyperReducedModel(coarse, cfg)
    red = hyper.reduction
    assert len(red.elements) < 0.25 * len(coarse.tets) and np.all(red.weights > 0)
    assert red.relative_residual < 1e-3
    diffs = compare_to_plain(plain, hyper)
    assert set(diffs) == {"elongation_all_pairs_100kpa", "one_pair_200kpa", "two_pairs_150kpa"}
    assert max(diffs.values()) < 0.1, diffs
    # its tangent is the exact derivative of its own residual
    hyper.system.set_pressures(np.array([120.0, 0.0, 30.0]))
    state = bent_state(hyper, 0.5)
    T = hyper.tangent(state).T
    e = np.zeros(hyper.n_dofs)
    e[-2] = 1e-6
    col = -(hyper.residual(hyper.beam.retract(state, e)) - hyper.residual(hyper.beam.retract(state, -e))) / 2e-6
    assert np.abs(T[:, -2] - col).max() < 1e-6 * np.abs(col).max()


# --- extrapolated starts along a pressure path -----------------------------------------------------


def test_trajectory_predictor_extrapolates_smooth_paths_and_declines_jumps():
    from softbot_cli.numerics.newton import TrajectoryPredictor

    pred = TrajectoryPredictor()
    path = lambda s: np.array([s, s * s, 1.0])  # noqa: E731  (a quadratic path in the step index)
    assert pred.predict(path(0.0)) is None  # no history
    for s in range(3):
        pred.remember(path(float(s)), 10.0 * path(float(s)))
    assert np.allclose(pred.weights(path(3.0)), [3.0, -3.0, 1.0])
    assert np.allclose(pred.predict(path(3.0)), 10.0 * path(3.0))  # exact on a quadratic path
    assert pred.weights(np.array([2.0, 4.0, 1.0])) is None  # no change since the last solve
    assert pred.predict(np.array([-5.0, 0.0, 1.0])) is None  # a jump no extrapolation predicts
    pred.reset()
    assert pred.predict(path(3.0)) is None


def test_trajectory_predictor_follows_noisy_paths_by_secant_planes():
    from softbot_cli.numerics.newton import TrajectoryPredictor

    rng = np.random.default_rng(0)
    A = rng.normal(size=(5, 3))  # a linear response x = A p: secant planes reproduce it exactly
    pred = TrajectoryPredictor()
    ps = [np.array([50.0, 50.0, 50.0]) + rng.normal(scale=3.0, size=3) for _ in range(4)]
    for p in ps:
        pred.remember(p, A @ p)
    new = ps[-1] + 0.5 * (ps[-2] - ps[-1]) + 0.3 * (ps[-3] - ps[-1])  # not on any polynomial
    w = pred.weights(new)
    assert w is not None and abs(w.sum() - 1.0) < 1e-12 and len(w) == 3 and not np.allclose(w, pred.COEFFS[1])
    assert np.allclose(pred.predict(new), A @ new)


def _smooth_path(n: int) -> list[np.ndarray]:
    t = np.arange(1, n + 1) * 0.1
    return [np.array([40.0 + 20.0 * np.sin(2.0 * s), 40.0 + 20.0 * np.cos(2.0 * s), 20.0]) for s in t]


@pytest.mark.parametrize("kind", ["full", "reduced"])
def test_extrapolated_starts_are_closer_and_land_on_the_same_equilibria(coarse, kind):
    """Along a smooth pressure path the extrapolated start is much closer to the next equilibrium
    than the last equilibrium is, and solving from it lands on the same equilibrium. (Iteration
    counts are not compared: the tangent-refresh rule uses measured timings.)"""
    cfg = MechanicsConfig(material="neohookean", rtol=1e-10)
    models = {}
    for on in (True, False):
        m = FullModel(coarse, cfg) if kind == "full" else ReducedModel(coarse, cfg)
        if kind == "full":
            m.predictor = on
        else:
            m.extrapolate = on
        m.solve(np.array([40.0, 60.0, 20.0]))
        models[on] = m

    def positions(m):
        return m.x.copy() if kind == "full" else m.beam.positions(m.state)

    ratios = []
    for i, p in enumerate(_smooth_path(8)):
        m = models[True]
        before = positions(m)
        guess = m._predictor.predict(p) if kind == "full" else m._extrapolated(p)
        tips = {on: mm.solve(p).tip for on, mm in models.items()}
        assert np.linalg.norm(tips[True] - tips[False]) < 1e-6
        if i >= 3:  # three solutions along the path: the quadratic extrapolation is available
            assert guess is not None
            g = guess if kind == "full" else m.beam.positions(guess)
            after = positions(m)
            ratios.append(np.linalg.norm(g - after) / np.linalg.norm(before - after))
    assert max(ratios) < 0.3, ratios


def test_after_a_hard_solve_the_controller_model_starts_at_the_extrapolation(coarse):
    """With the exact tangent at hand (a controller linearises at every solution) the solve's first
    step is exact, but on a hard stretch of the path — the lead-in's ramp from rest — the
    extrapolation of the last solutions is far closer. A solve that needs HARD_ITERATIONS or more
    marks the path as hard; the next one then starts at the extrapolation if its residual is at
    most half the first step's, and lands on the same equilibrium."""
    from softbot_cli.models.reduced.model import HARD_ITERATIONS

    models = {on: ReducedModel(coarse, MechanicsConfig()) for on in (True, False)}
    ramp = [k * np.array([4.0, 12.0, 12.0]) for k in range(1, 6)]
    tips = {}
    for on, m in models.items():
        m.extrapolate = on
        m.solve(np.zeros(3))
        for i, p in enumerate(ramp):
            if i == len(ramp) - 1:
                m._extrapolating = True  # as after a hard solve
            m.linearization()
            tips[on] = m.solve(p).tip
    on, off = models[True], models[False]
    assert on.last_newton.history[0] < 0.1 * off.last_newton.history[0]
    assert on._extrapolating  # started at the extrapolation: the path stays marked
    assert np.linalg.norm(tips[True] - tips[False]) < 1e-4
    off.linearization()
    off.solve(np.array([150.0, 20.0, 20.0]))  # a jump: a hard solve from the exact first step
    assert off.last_newton.iterations >= HARD_ITERATIONS and off._extrapolating
