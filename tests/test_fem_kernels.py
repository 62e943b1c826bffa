"""Finite-difference and invariance checks of every FEM kernel."""

import numpy as np
import pytest
from fem_fixtures import boundary_triangles, box_mesh

from softbot_cli.fem import cavity
from softbot_cli.fem.corotational import Corotational
from softbot_cli.fem.neohookean import NeoHookean
from softbot_cli.fem.springs import Springs
from softbot_cli.fem.tet import deformation_gradient, isotropic_stiffness, lame, tet_rest

E, NU = 0.1, 0.45


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.fixture
def mesh():
    return box_mesh(2, 2.0, jitter=0.15)


def nh_energy(mat: NeoHookean, x_elem):
    F = deformation_gradient(x_elem, mat.rest.grad)
    J = np.linalg.det(F)
    I1 = np.einsum("mij,mij->m", F, F)
    psi = mat.mu / 2 * (I1 - 3) - mat.mu * np.log(J) + mat.lam / 2 * np.log(J) ** 2
    return float(np.sum(psi * mat.rest.volume))


def perturbed(X, rng, scale=0.08):
    return X + scale * rng.normal(size=X.shape)


def test_neohookean_force_is_energy_gradient(mesh):
    X, tets = mesh
    rng = np.random.default_rng(1)
    mat = NeoHookean(tet_rest(X, tets), E, NU)
    x = perturbed(X, rng)[tets]
    f, _ = mat.force(x, False)
    h = 1e-6
    fd = np.zeros_like(x)
    for a in range(4):
        for i in range(3):
            xp, xm = x.copy(), x.copy()
            xp[:, a, i] += h
            xm[:, a, i] -= h
            # energy per element: use elementwise sums by evaluating each element separately
            Fp = deformation_gradient(xp, mat.rest.grad)
            Fm = deformation_gradient(xm, mat.rest.grad)

            def psi(F):
                J = np.linalg.det(F)
                return (
                    mat.mu / 2 * (np.einsum("mij,mij->m", F, F) - 3) - mat.mu * np.log(J) + mat.lam / 2 * np.log(J) ** 2
                ) * mat.rest.volume

            fd[:, a, i] = (psi(Fp) - psi(Fm)) / (2 * h)
    assert np.allclose(f, fd, rtol=1e-6, atol=1e-10 * np.abs(f).max())


def fd_tangent(field, x, h=1e-6):
    """Central differences of element forces: (E, m, m)."""
    E_, n, _ = x.shape
    K = np.zeros((E_, 3 * n, 3 * n))
    for b in range(n):
        for k in range(3):
            xp, xm = x.copy(), x.copy()
            xp[:, b, k] += h
            xm[:, b, k] -= h
            K[:, :, 3 * b + k] = ((field.force(xp, False)[0] - field.force(xm, False)[0]) / (2 * h)).reshape(E_, -1)
    return K


def test_neohookean_tangent_is_consistent(mesh):
    X, tets = mesh
    rng = np.random.default_rng(2)
    mat = NeoHookean(tet_rest(X, tets), E, NU)
    x = perturbed(X, rng)[tets]
    _, K = mat.force(x)
    Kfd = fd_tangent(mat, x)
    assert np.allclose(K, Kfd, rtol=1e-5, atol=1e-8 * np.abs(K).max())
    assert np.allclose(K, np.swapaxes(K, 1, 2), atol=1e-12 * np.abs(K).max())


def test_small_strain_limit_matches_linear_elasticity(mesh):
    X, tets = mesh
    rest = tet_rest(X, tets)
    mu, lam = lame(E, NU)
    K0 = isotropic_stiffness(rest.grad, rest.volume, mu, lam)
    rng = np.random.default_rng(3)
    u = 1e-7 * rng.normal(size=X.shape)
    for mat in (NeoHookean(rest, E, NU), Corotational(rest, E, NU)):
        f, K = mat.force((X + u)[tets])
        flin = np.einsum("mpq,mq->mp", K0, u[tets].reshape(len(tets), 12)).reshape(f.shape)
        assert np.allclose(f, flin, rtol=1e-5, atol=1e-6 * np.abs(flin).max())
        _, Krest = mat.force(X[tets])
        assert np.allclose(Krest, K0, atol=1e-10 * np.abs(K0).max())


def test_corotational_rotation_invariance(mesh):
    X, tets = mesh
    rng = np.random.default_rng(4)
    mat = Corotational(tet_rest(X, tets), E, NU)
    x = perturbed(X, rng, 0.05)
    Q = random_rotation(rng)
    c = rng.normal(size=3)
    f1, K1 = mat.force(x[tets])
    f2, K2 = mat.force((x @ Q.T + c)[tets])
    assert np.allclose(f2, f1 @ Q.T, atol=1e-12)
    Qb = np.kron(np.eye(4), Q)
    assert np.allclose(K2, Qb @ K1 @ Qb.T, atol=1e-12)


@pytest.mark.parametrize("cls", [Corotational, NeoHookean])
def test_rigid_motion_gives_zero_force(mesh, cls):
    X, tets = mesh
    rng = np.random.default_rng(5)
    mat = cls(tet_rest(X, tets), E, NU)
    Q = random_rotation(rng)
    f, _ = mat.force((X @ Q.T + rng.normal(size=3))[tets])
    assert np.abs(f).max() < 1e-12


@pytest.mark.parametrize("cls", [Corotational, NeoHookean])
def test_patch_uniform_strain_balances_interior_nodes(cls):
    X, tets = box_mesh(3, 3.0, jitter=0.2, seed=7)
    rest = tet_rest(X, tets)
    mat = cls(rest, E, NU)
    Fh = np.array([[1.05, 0.02, -0.01], [0.01, 0.97, 0.03], [0.0, -0.02, 1.04]])
    x = X @ Fh.T
    f, _ = mat.force(x[tets])
    nodal = np.zeros_like(X)
    np.add.at(nodal, tets, f)
    interior = np.all((X > 1e-9) & (X < 3.0 - 1e-9), axis=1)
    assert interior.sum() == 8
    scale = np.abs(nodal[~interior]).max()
    assert scale > 0
    assert np.abs(nodal[interior]).max() < 1e-12 * scale
    # every element has the same deformation gradient
    F = deformation_gradient(x[tets], rest.grad)
    assert np.allclose(F, Fh, atol=1e-12)


def test_springs_force_and_tangent():
    rng = np.random.default_rng(6)
    x = rng.normal(size=(20, 2, 3))
    l0 = np.linalg.norm(x[:, 1] - x[:, 0], axis=1) * rng.uniform(0.8, 1.2, 20)
    s = Springs(l0, 100.0)
    f, K = s.force(x)
    length = np.linalg.norm(x[:, 1] - x[:, 0], axis=1)
    W = lambda y: 0.5 * 100.0 * (np.linalg.norm(y[:, 1] - y[:, 0], axis=1) - l0) ** 2
    h = 1e-6
    for a in range(2):
        for i in range(3):
            xp, xm = x.copy(), x.copy()
            xp[:, a, i] += h
            xm[:, a, i] -= h
            assert np.allclose(f[:, a, i], (W(xp) - W(xm)) / (2 * h), rtol=1e-6, atol=1e-7)
    assert np.allclose(K, fd_tangent(s, x), rtol=1e-6, atol=1e-6)
    assert np.allclose(np.abs(f[:, 1]).sum(1) > 0, length != l0)


def test_cavity_volume_of_closed_surface_is_exact():
    X, tets = box_mesh(2, 2.0)
    tris = boundary_triangles(tets)
    assert cavity.volume(X[tris]) == pytest.approx(8.0, rel=1e-12)
    # translation invariance and a sheared cube (volume preserved by simple shear)
    S = np.array([[1, 0.3, 0], [0, 1, 0], [0, 0, 1.0]])
    assert cavity.volume((X @ S.T + [3, -2, 1])[tris]) == pytest.approx(8.0, rel=1e-12)
    # a scaled box
    assert cavity.volume((X * [1.0, 2.0, 0.5])[tris]) == pytest.approx(8.0, rel=1e-12)


def test_cavity_gradient_and_hessian_match_finite_differences():
    X, tets = box_mesh(2, 2.0)
    tris = boundary_triangles(tets)
    rng = np.random.default_rng(8)
    x = X + 0.05 * rng.normal(size=X.shape)
    grad_nodal = np.zeros_like(x)
    np.add.at(grad_nodal, tris, cavity.volume_gradient(x[tris]))
    h = 1e-3  # V is linear in each single coordinate: central differences are exact up to round-off
    for n in rng.choice(len(x), 6, replace=False):
        for i in range(3):
            xp, xm = x.copy(), x.copy()
            xp[n, i] += h
            xm[n, i] -= h
            fd = (cavity.volume(xp[tris]) - cavity.volume(xm[tris])) / (2 * h)
            assert grad_nodal[n, i] == pytest.approx(fd, rel=1e-9, abs=1e-12)
    pressure = cavity.CavityPressure(np.full(len(tris), 0.2))
    _, H = pressure.force(x[tris])
    assert np.allclose(H, fd_tangent(pressure, x[tris]), atol=1e-8)


def test_corotational_consistent_tangent_matches_finite_differences(mesh):
    X, tets = mesh
    rng = np.random.default_rng(9)
    Q = random_rotation(rng)
    x = (perturbed(X, rng, 0.08) @ Q.T)[tets]  # finite strain and a large rotation
    mat = Corotational(tet_rest(X, tets), E, NU)
    _, K = mat.force(x)
    Kfd = fd_tangent(mat, x)
    assert np.allclose(K, Kfd, rtol=1e-5, atol=1e-7 * np.abs(K).max())
    # the approximate tangent R K0 Rᵀ differs from it away from the small-strain limit
    _, Kapprox = Corotational(mat.rest, E, NU, tangent="approximate").force(x)
    assert np.abs(Kapprox - Kfd).max() > 1e-3 * np.abs(K).max()
