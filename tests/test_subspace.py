"""The deformable-section model in a subspace of its coordinates (models/reduced/subspace.py).

With the whole basis (V = I) and every tetrahedron, fiber and triangle at weight 1 it must be the
plain model in exponential coordinates: its residual Bᵀρ, its equilibria and its W_ea, W_aa the
plain model's; its tangent must be its residual's derivative (the exponential map's curvature
included) with any basis and weights; weighted fibers and triangles must enter the reduced-coordinate
passes as the nodal evaluation sees them; and the fit must reproduce the plain model.
"""

from __future__ import annotations

import numpy as np
import pytest

from softbot_cli.fem.elements import rest_data
from softbot_cli.models.base import solve_from_rest, solve_ramped
from softbot_cli.models.reduced.deformable import SectionModel
from softbot_cli.models.reduced.deformable_hyper import HyperSectionModel, sampled_body
from softbot_cli.models.reduced.hyper import SHIPPED, HyperReduction, TrainingSet
from softbot_cli.models.reduced.subspace import (
    SubspaceReduction,
    SubspaceSectionModel,
    exponential_coordinates,
    fit_subspace,
)
from softbot_cli.models.system import ForceSystem, MechanicsConfig, node_masses

BASIS = ("affine", "anticlastic", "chambers", "pod3")
CONFIG = MechanicsConfig(young_kpa=100.0, rtol=1e-12)
PRESSURES = np.array([120.0, 0.0, 40.0])


def _all(mesh, V) -> SubspaceReduction:
    M, nf = len(mesh.tets), len(mesh.fibers)
    nt = sum(len(c.triangles) for c in mesh.cavities)
    return SubspaceReduction(V, np.arange(M), np.ones(M), np.arange(nf), np.ones(nf), np.arange(nt), np.ones(nt))


def _sampled(mesh, V, seed=1) -> SubspaceReduction:
    rng = np.random.default_rng(seed)
    pick = lambda n: np.sort(rng.choice(n, n // 4, replace=False))  # noqa: E731
    M, nf = len(mesh.tets), len(mesh.fibers)
    nt = sum(len(c.triangles) for c in mesh.cavities)
    e, f, t = pick(M), pick(nf), pick(nt)
    w = lambda a: rng.uniform(0.5, 6.0, len(a))  # noqa: E731
    return SubspaceReduction(V, e, w(e), f, w(f), t, w(t))


@pytest.fixture(scope="module")
def plain(mesh1):
    return SectionModel(mesh1, CONFIG, basis=BASIS)


@pytest.fixture(scope="module")
def whole(mesh1, plain):
    return SubspaceSectionModel(mesh1, CONFIG, basis=BASIS, reduction=_all(mesh1, np.eye(plain.n_dofs)))


def _relative(a, b) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def test_the_whole_basis_at_weight_one_is_the_plain_model(plain, whole):
    rng = np.random.default_rng(0)
    z = 0.05 * rng.standard_normal(whole.subspace.rank)
    state = whole.subspace.state(plain.mapping.rest_state(), z)
    assert np.allclose(exponential_coordinates(plain.mapping, state), z, atol=1e-12)
    for m in (plain, whole):
        m.system.set_pressures(PRESSURES)
    B, _ = whole.subspace.jacobian(z)
    assert _relative(whole._z_residual(z), B.T @ plain._evaluate(state, False).rho) <= 1e-9
    r_plain, r_sub = (solve_from_rest(m, [100.0, 0.0, 60.0]) for m in (plain, whole))
    assert r_sub.converged and np.linalg.norm(r_sub.tip - r_plain.tip) < 1e-8
    wa, wb = plain.linearization(), whole.linearization()
    assert _relative(wb.W_ea, wa.W_ea) <= 1e-8 and _relative(wb.W_aa, wa.W_aa) <= 1e-8


def test_the_tangent_is_the_residuals_derivative(mesh1, plain):
    """T_z = −∂ρ_z/∂z by central differences, for a random basis and sampled, weighted forces, at
    rotations of about 0.3 rad (where the exponential map's curvature term matters)."""
    rng = np.random.default_rng(3)
    V = np.linalg.qr(rng.standard_normal((plain.n_dofs, 12)))[0]
    m = SubspaceSectionModel(mesh1, CONFIG, basis=BASIS, reduction=_sampled(mesh1, V))
    m.system.set_pressures(PRESSURES)
    z = 0.3 * rng.standard_normal(12)
    T = m._z_tangent(z).T
    for _ in range(3):
        v = rng.standard_normal(12)
        eps = 1e-6
        fd = (m._z_residual(z - eps * v) - m._z_residual(z + eps * v)) / (2 * eps)
        assert np.linalg.norm(fd - T @ v) <= 1e-6 * np.linalg.norm(T @ v)
    assert np.linalg.norm(m.subspace.curvature(m.subspace.jacobian(z)[1], m.fast_residual(m._state(z)))) > 0


def test_the_sensitivity_to_e_is_the_tips_derivative(mesh1, plain):
    """d tip/dE (the calibration's Gauss–Newton step) by central differences of E."""
    rng = np.random.default_rng(4)
    V = np.linalg.qr(rng.standard_normal((plain.n_dofs, 20)))[0]
    m = SubspaceSectionModel(mesh1, CONFIG, basis=BASIS, reduction=_sampled(mesh1, V, seed=2))
    assert m.n_dofs == 20
    tips = []
    for E in (99.0, 101.0, 100.0):
        m.set_young(E)
        m.reset()
        tips.append(solve_ramped(m, [80.0, 0.0, 30.0]).tip)
    fd = (tips[1] - tips[0]) / 2.0
    assert np.linalg.norm(m.tip_sensitivity_to_young() - fd) <= 1e-3 * np.linalg.norm(fd)


def test_weighted_fibers_and_triangles_enter_as_the_nodal_evaluation_sees_them(mesh1):
    """The reduced-coordinate residual and tangent of a body with weighted fibers and triangles equal
    SectionModel's nodal evaluation of the same body (ForceSystem's weights)."""
    red = _sampled(mesh1, np.eye(1))
    h = HyperSectionModel(
        mesh1, CONFIG, basis=BASIS, reduction=HyperReduction(red.elements, red.weights, 0, 0, 0, 0.0, 0.0)
    )
    masses = node_masses(rest_data(mesh1.nodes, mesh1.tets), mesh1.tets, mesh1.n_nodes, CONFIG.density_kg_m3)
    body, modes, body_masses, obs = sampled_body(mesh1, h.full_mapping, masses, h.reduction, red.fibers, red.triangles)
    system = ForceSystem(
        body, CONFIG, element_weights=red.weights, fiber_weights=red.fiber_weights,
        triangle_weights=red.triangle_weights, nodal_masses=body_masses,
    )  # fmt: skip
    h._attach(body, type(h.mapping)(body.nodes, modes), system, obs)
    h._setup_step()
    h.system.set_pressures(PRESSURES)
    rng = np.random.default_rng(5)
    s = h.mapping.retract(h.mapping.rest_state(), 0.03 * rng.standard_normal(h.n_dofs))
    ref = h._evaluate(s, True)
    assert _relative(h.fast_residual(s), ref.rho) <= 1e-9
    assert _relative(h.fast_tangent_matrix(s), ref.T) <= 1e-9


def test_the_shipped_fit_reproduces_the_plain_model():
    """The shipped fit of the shipped calibration (`coarse`, one module: `softbot run
    --reduced-kinematics sections --controller-model hyper`) keeps a fraction of the forces and a
    basis far smaller than the coordinates, and its tips and W_ea follow the plain model's at
    pressures it was not trained on."""
    from softbot_cli.calibration.setup import controller_setup

    setup = controller_setup(1, "coarse", kinematics="sections", controller_model="hyper")
    m = setup.build()
    plain = SectionModel(m.mesh, setup.mechanics, basis=m.basis)
    red = m.reduction
    assert red.info["cache"].startswith(str(SHIPPED))
    assert red.V.shape[1] < plain.n_dofs / 8 and all(v <= 1e-5 for v in red.info["residuals"].values())
    assert len(red.elements) < len(m.mesh.tets) / 10 and len(red.fibers) < len(m.mesh.fibers)
    for p in ([100.0, 100.0, 100.0], [200.0, 0.0, 0.0], [150.0, 60.0, 0.0], [30.0, 0.0, 180.0]):
        plain.reset()
        m.reset()
        rp, rs = solve_ramped(plain, p), solve_ramped(m, p)
        assert np.linalg.norm(rs.tip - rp.tip) < 0.02
        wp, ws = plain.linearization(), m.linearization()
        assert _relative(ws.W_ea, wp.W_ea) < 0.01


def test_the_shipped_calibrations_come_with_their_fits():
    """One and two modules, `medium` and `coarse`: the controller's sections model trains nothing."""
    from softbot_cli.calibration.setup import controller_setup
    from softbot_cli.mesh.resolve import resolve_mesh
    from softbot_cli.models.reduced.section_modes import DEFAULT_BASIS
    from softbot_cli.models.reduced.subspace import fit_key

    for n in (1, 2):
        for mesh in (None, "coarse"):
            setup = controller_setup(n, mesh, kinematics="sections", controller_model="hyper")
            m = resolve_mesh(n, setup.mesh)
            key = fit_key(m, setup.mechanics, setup.basis or DEFAULT_BASIS[n], TrainingSet())
            assert (SHIPPED / f"sections-subspace-{key}.npz").exists(), (n, setup.mesh)


def test_a_small_fit_meets_its_tolerances(mesh1):
    """fit_subspace on a few training states: each ECSW problem stops at its tolerance and keeps
    a subset; the basis is M-orthonormal."""
    from softbot_cli.models.reduced.subspace import TOLERANCE, nodal_metric

    plain = SectionModel(mesh1, MechanicsConfig(young_kpa=100.0), basis=BASIS)
    red = fit_subspace(plain, TrainingSet(n_random=1))
    assert all(red.info["residuals"][k] <= TOLERANCE[k] for k in TOLERANCE)
    assert 0 < len(red.triangles) < sum(len(c.triangles) for c in mesh1.cavities)
    M = nodal_metric(plain.mapping)
    assert np.allclose(red.V.T @ M @ red.V, np.eye(red.V.shape[1]), atol=1e-8)
