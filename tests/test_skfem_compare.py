"""Independent check of the full FEM against scikit-fem's linear elasticity on the same mesh.

The same coarse one-module tetrahedra go into skfem.MeshTet; scikit-fem assembles the P1 vector
linear-elasticity stiffness (Lamé parameters from E = 100 kPa, ν = 0.45), the clamp (mesh.fixed) is a
homogeneous Dirichlet condition, and the load is the pressure as nodal forces p ∂V/∂x at rest
(ForceSystem.pair_volume_gradients). Gravity is off in both. The fiber springs, which scikit-fem
does not have, are either off in both or added to the scikit-fem system as their rest stiffness
k n nᵀ per segment.

What must agree, and why:
- The tangent at rest: FullModel.linearization() at rest gives W_ea = H_e K0⁻¹ H_aᵀ, and at rest
  the corotational tangent is exactly the linear stiffness K0, so each column must equal the
  scikit-fem solution for one kPa in that pair to solver round-off (rtol 1e-8).
- The tip under a small pressure: FullModel is geometrically nonlinear (corotational elements,
  follower pressure), scikit-fem is linear, so they differ by O(p). Measured on this mesh: with the
  fibers the difference is 0.15 % at 1 kPa. Without fibers the thin chamber walls balloon (hoop
  strain ≈ 1 % per kPa), and the bending, a small difference of the wall's expansion and the
  Poisson shortening, is far more nonlinear: 4.2 % at 1 kPa, 0.42 % at 0.1 kPa, i.e. proportional to
  p (1.0042, 1.0125, 1.042, 1.130 times the linear tip at 0.1, 0.3, 1, 3 kPa). So the unreinforced
  case is compared at 0.1 kPa, and the test also checks that the difference halves when p halves,
  which separates a nonlinearity from a discretisation mismatch (that would not vanish as p → 0).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import skfem
from skfem.models.elasticity import lame_parameters, linear_elasticity

from softbot_cli.mesh.resolve import build_mesh
from softbot_cli.models.full import FullModel
from softbot_cli.models.system import ForceSystem, MechanicsConfig
from softbot_cli.numerics.linsolve import factorize
from softbot_cli.robot.geometry import RobotGeometry
from softbot_cli.units import KPA

pytestmark = pytest.mark.slow  # physics and end-to-end checks: `make test`, not `make test-fast`

E_KPA, NU = 100.0, 0.45


@pytest.fixture(scope="module")
def mesh():
    return build_mesh(RobotGeometry(n_modules=1), "coarse")


@pytest.fixture(scope="module")
def elasticity(mesh):
    """scikit-fem basis and linear-elasticity stiffness on our nodes and tets."""
    m = skfem.MeshTet(np.ascontiguousarray(mesh.nodes.T, dtype=float), np.ascontiguousarray(mesh.tets.T))
    basis = skfem.Basis(m, skfem.ElementVector(skfem.ElementTetP1()))
    lam, mu = lame_parameters(E_KPA * KPA, NU)
    return basis, linear_elasticity(lam, mu).assemble(basis)


def spring_stiffness(mesh, dof: np.ndarray, k: float) -> sp.csr_matrix:
    """Rest tangent of the fiber springs (tension 0: k n nᵀ blocks) in scikit-fem's dof numbering."""
    a, b = mesh.fibers[:, 0], mesh.fibers[:, 1]
    d = mesh.nodes[b] - mesh.nodes[a]
    n = d / np.linalg.norm(d, axis=1)[:, None]
    B = k * np.einsum("ei,ej->eij", n, n)
    rows, cols, vals = [], [], []
    for p, q, s in ((a, a, 1.0), (b, b, 1.0), (a, b, -1.0), (b, a, -1.0)):
        for i in range(3):
            for j in range(3):
                rows.append(dof[i, p])
                cols.append(dof[j, q])
                vals.append(s * B[:, i, j])
    n_dofs = 3 * mesh.n_nodes
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_dofs, n_dofs))


@pytest.fixture(scope="module", params=[0.0, 100.0], ids=["no-fibers", "fibers-in-both"])
def skfem_solution(request, mesh, elasticity):
    """fiber stiffness and a function: pair pressures (kPa) -> linear tip displacement (mm)."""
    k_fiber = request.param
    basis, K = elasticity
    dof = basis.nodal_dofs  # (3, N): scikit-fem dof of component c at node n
    if k_fiber > 0:
        K = K + spring_stiffness(mesh, dof, k_fiber)
    D = dof[:, mesh.fixed].ravel()
    A, _, _, interior = skfem.condense(K, np.zeros(basis.N), D=D)
    lu = spla.splu(sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A")
    H = ForceSystem(mesh, MechanicsConfig(gravity=False), fibers=False).pair_volume_gradients(mesh.nodes)  # mm²
    tip = mesh.tip_nodes()

    def tip_displacement(pressures_kpa) -> np.ndarray:
        f_nodal = np.einsum("k,knc->nc", np.asarray(pressures_kpa, float) * KPA, H)
        f = np.zeros(basis.N)
        f[dof.T.ravel()] = f_nodal.ravel()
        u = np.zeros(basis.N)
        u[interior] = lu.solve(f[interior])
        return u[dof.T][tip].mean(axis=0)

    return k_fiber, tip_displacement


def full_model(mesh, k_fiber: float) -> FullModel:
    return FullModel(
        mesh, MechanicsConfig(gravity=False, fiber_stiffness_n_per_mm=k_fiber, rtol=1e-9), solver="superlu"
    )


def full_tip_displacement(mesh, k_fiber: float, pressures_kpa) -> np.ndarray:
    res = full_model(mesh, k_fiber).solve(np.asarray(pressures_kpa, float))
    assert res.converged
    return res.tip - np.array([0.0, 0.0, mesh.geometry.tip_z])


def test_rest_tangent_is_the_scikit_fem_stiffness(mesh, skfem_solution):
    k_fiber, skfem_tip = skfem_solution
    W = full_model(mesh, k_fiber).linearization().W_ea  # fresh model: at rest, zero pressure; mm/kPa
    for k in range(mesh.n_pairs):
        np.testing.assert_allclose(W[:, k], skfem_tip(np.eye(mesh.n_pairs)[k]), rtol=1e-8, atol=1e-10 * np.abs(W).max())


def test_tip_under_small_pressure_matches_scikit_fem(mesh, skfem_solution):
    k_fiber, skfem_tip = skfem_solution
    p_kpa = 1.0 if k_fiber > 0 else 0.1  # see the module docstring for the unreinforced case
    p = np.array([p_kpa, 0.0, 0.0])
    u_sk = skfem_tip(p)
    u_ours = full_tip_displacement(mesh, k_fiber, p)
    rel = np.linalg.norm(u_ours - u_sk) / np.linalg.norm(u_sk)
    print(f"fibers {k_fiber:g} N/mm, {p_kpa:g} kPa: skfem {u_sk}, ours {u_ours}, relative difference {rel:.2e}")
    assert u_sk[0] < 0 and abs(u_sk[0]) > 10 * abs(u_sk[1])  # bends away from pair 0, towards −x
    assert rel < 0.02  # the bound of docs/design.md §21
    assert rel < (0.005 if k_fiber > 0 else 0.01)  # measured 0.15 % / 0.42 %: ≪ 1 % as expected
    # the difference is the geometric nonlinearity, O(p): half the pressure, half the difference
    u_half = full_tip_displacement(mesh, k_fiber, p / 2)
    rel_half = np.linalg.norm(u_half - u_sk / 2) / np.linalg.norm(u_sk / 2)
    assert rel_half == pytest.approx(rel / 2, rel=0.1)


# --- quadratic tetrahedra (MeshPreset.order = 2) ------------------------------------------------


def test_quadratic_rest_tangent_is_the_scikit_fem_p2_stiffness():
    """coarse:order=2 (10-node tets, curved on the outer wall, lumen and slots) in skfem.MeshTet2
    with ElementTetP2, its mid nodes moved onto ours; scikit-fem's degree-2 rule is the same 4-point
    rule, so the stiffness, and W_ea for one kPa per pair with the fiber springs in both, must agree
    to the round-off of the direct solves (the same sparse solver on either matrix: ≈ 2e-10 of ‖W‖
    on the near-zero lateral component)."""
    from skfem.mesh import MeshTet2  # noqa: PLC0415

    from softbot_cli.mesh.quadratic import straight_tet10  # noqa: PLC0415

    mesh = build_mesh(RobotGeometry(n_modules=1), "coarse:order=2")
    n_corner = int(mesh.tets[:, :4].max()) + 1
    _, _, edges = straight_tet10(mesh.nodes[:n_corner], mesh.tets[:, :4])
    m1 = skfem.MeshTet(np.ascontiguousarray(mesh.nodes[:n_corner].T), np.ascontiguousarray(mesh.tets[:, :4].T))
    m2 = MeshTet2.from_mesh(m1)
    mid = edges.of(m2.edges[0], m2.edges[1])  # our mid node of each scikit-fem edge
    doflocs = m2.doflocs.copy()
    doflocs[:, n_corner:] = mesh.nodes[mid].T
    m2 = MeshTet2(doflocs, m2.t)
    basis = skfem.Basis(m2, skfem.ElementVector(skfem.ElementTetP2()), intorder=2)
    assert basis.quadrature[0].shape[1] == 4
    dof = np.empty((3, mesh.n_nodes), dtype=np.int64)  # scikit-fem dof of component c at our node n
    dof[:, :n_corner] = basis.nodal_dofs
    dof[:, mid] = basis.edge_dofs
    np.testing.assert_allclose(basis.doflocs[:, dof[0]], mesh.nodes.T, atol=1e-12)
    lam, mu = lame_parameters(E_KPA * KPA, NU)
    K = linear_elasticity(lam, mu).assemble(basis) + spring_stiffness(mesh, dof, 100.0)
    A, _, _, interior = skfem.condense(K, np.zeros(basis.N), D=dof[:, mesh.fixed].ravel())
    H = ForceSystem(mesh, MechanicsConfig(gravity=False), fibers=False).pair_volume_gradients(mesh.nodes)
    f = np.zeros((basis.N, mesh.n_pairs))
    f[dof.T.ravel()] = H.reshape(mesh.n_pairs, -1).T * KPA
    u = np.zeros((basis.N, mesh.n_pairs))
    u[interior] = factorize(sp.csr_matrix(A))(f[interior])
    W_sk = u[dof.T][mesh.tip_nodes()].mean(axis=0) * 1.0  # (3, pairs), mm per kPa
    W = FullModel(mesh, MechanicsConfig(gravity=False, fiber_stiffness_n_per_mm=100.0)).linearization().W_ea
    np.testing.assert_allclose(W, W_sk, rtol=1e-8, atol=1e-9 * np.abs(W).max())
