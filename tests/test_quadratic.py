"""Quadratic (10-node) tetrahedra: shape functions, curved cavity surfaces, the second-order robot
mesh and the full model on it (MeshPreset.order = 2)."""

from __future__ import annotations

import numpy as np
import pytest
from fem_fixtures import box_mesh, element_forces_tangents

from softbot_cli.errors import UserError
from softbot_cli.fem.cavity import volume, volume_gradient, volume_hessian
from softbot_cli.fem.corotational import Corotational
from softbot_cli.fem.material_kernels import MATERIAL_COROTATIONAL, MATERIAL_NEOHOOKEAN
from softbot_cli.fem.neohookean import NeoHookean
from softbot_cli.fem.quadratic import TET10_EDGES, TET_N, jacobian_ratio_bound, tet10_rest
from softbot_cli.fem.tet import lame
from softbot_cli.mesh.presets import get_preset
from softbot_cli.mesh.quadratic import MIN_JACOBIAN_RATIO, straight_tet10
from softbot_cli.mesh.resolve import build_mesh
from softbot_cli.models.full import FullModel
from softbot_cli.models.system import ForceSystem, MechanicsConfig
from softbot_cli.robot.geometry import RobotGeometry, chamber_centres
from softbot_cli.units import KPA

pytestmark = pytest.mark.slow  # physics and end-to-end checks: `make test`, not `make test-fast`

E, NU = 100.0 * KPA, 0.45
FACES = ((0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2))  # outward faces of a positive tet


def curved_box(seed: int = 0, bend: float = 0.08):
    """A 2×2×2 box of 48 tets with mid nodes, warped by a smooth map (curved elements)."""
    X, tets = box_mesh(2, size=2.0, jitter=0.1, seed=seed)
    nodes, tets10, _ = straight_tet10(X, tets)
    nodes = nodes + bend * np.stack([np.sin(nodes[:, 1]), nodes[:, 0] * nodes[:, 2] / 4, np.cos(nodes[:, 0])], 1)
    return nodes, tets10


def tet10_faces(tets10: np.ndarray) -> np.ndarray:
    """The 4 faces of each tet as outward 6-node triangles (T, 6)."""
    k = {tuple(sorted(e)): 4 + i for i, e in enumerate(TET10_EDGES)}
    local = np.array(
        [[a, b, c, k[tuple(sorted((a, b)))], k[tuple(sorted((b, c)))], k[tuple(sorted((c, a)))]] for a, b, c in FACES]
    )
    return tets10[:, local].reshape(-1, 6)


def test_affine_motion_gives_uniform_deformation_gradient_on_curved_elements():
    nodes, tets10 = curved_box()
    rest = tet10_rest(nodes, tets10)
    A = np.array([[0.01, 0.02, -0.01], [0.0, -0.015, 0.005], [0.03, 0.0, 0.02]])
    x = nodes @ (np.eye(3) + A).T + np.array([1.0, -2.0, 0.5])
    F = np.einsum("mai,maj->mij", rest.expand(x[tets10]), rest.grad)
    np.testing.assert_allclose(F, np.broadcast_to(np.eye(3) + A, F.shape), atol=1e-12)
    # and the quadrature weights sum to the volume: a straight element's is its corner tet's
    Xs, tets = box_mesh(2, size=2.0)
    ns, t10, _ = straight_tet10(Xs, tets)
    assert tet10_rest(ns, t10).volume.sum() == pytest.approx(8.0, rel=1e-12)


def test_quadratic_field_is_exact_on_straight_elements():
    """P2 reproduces u = quadratic: F at every quadrature point equals the analytic gradient."""
    X, tets = box_mesh(2, size=2.0, jitter=0.1, seed=3)
    nodes, tets10, _ = straight_tet10(X, tets)
    rest = tet10_rest(nodes, tets10)

    def u(p):
        return 0.01 * np.stack([p[..., 0] ** 2, p[..., 1] * p[..., 2], p[..., 0] * p[..., 2]], -1)

    def grad_u(p):
        G = np.zeros(p.shape[:-1] + (3, 3))
        G[..., 0, 0] = 2 * p[..., 0]
        G[..., 1, 1], G[..., 1, 2] = p[..., 2], p[..., 1]
        G[..., 2, 0], G[..., 2, 2] = p[..., 2], p[..., 0]
        return 0.01 * G

    F = np.einsum("mai,maj->mij", rest.expand((nodes + u(nodes))[tets10]), rest.grad)
    points = np.einsum("qa,mai->mqi", TET_N, nodes[tets10]).reshape(-1, 3)  # the quadrature points
    np.testing.assert_allclose(F, np.eye(3) + grad_u(points), atol=1e-13)


@pytest.mark.parametrize("cls", [Corotational, NeoHookean])
def test_rigid_motion_gives_zero_force_on_curved_elements(cls):
    nodes, tets10 = curved_box()
    mat = cls(tet10_rest(nodes, tets10), E, NU)
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, c, s], [0, -s, c]])
    f, _ = mat.force((nodes @ R.T + 3.0)[tets10], False)
    assert np.abs(f).max() < 1e-12 * E


@pytest.mark.parametrize("cls", [Corotational, NeoHookean])
def test_tet10_tangent_matches_finite_differences(cls):
    nodes, tets10 = curved_box(seed=1)
    tets10 = tets10[:6]
    mat = cls(tet10_rest(nodes, tets10), E, NU)
    rng = np.random.default_rng(2)
    x = (nodes + 0.05 * rng.standard_normal(nodes.shape))[tets10]
    f, K = mat.force(x)
    h = 1e-6
    K_fd = np.empty_like(K)
    for col in range(30):
        d = np.zeros(30)
        d[col] = h
        d = d.reshape(10, 3)
        K_fd[:, :, col] = ((mat.force(x + d, False)[0] - mat.force(x - d, False)[0]) / (2 * h)).reshape(6, 30)
    np.testing.assert_allclose(K, K_fd, atol=1e-6 * np.abs(K).max())
    np.testing.assert_allclose(K, np.swapaxes(K, 1, 2), atol=1e-10 * np.abs(K).max())


@pytest.mark.parametrize("code", [MATERIAL_COROTATIONAL, MATERIAL_NEOHOOKEAN])
def test_compiled_tet10_kernel_equals_reference(code):
    nodes, tets10 = curved_box(seed=4)
    rest = tet10_rest(nodes, tets10)
    cls = Corotational if code == MATERIAL_COROTATIONAL else NeoHookean
    x = nodes + 0.05 * np.random.default_rng(5).standard_normal(nodes.shape)
    f_ref, K_ref = cls(rest, E, NU).force(x[tets10])
    f, K, bad = element_forces_tangents(code, x, tets10, rest, *lame(E, NU))
    assert bad == 0
    np.testing.assert_allclose(f, f_ref, atol=1e-11 * np.abs(f_ref).max())
    np.testing.assert_allclose(K, K_ref, atol=1e-11 * np.abs(K_ref).max())


def test_tri6_volume_of_a_closed_curved_surface():
    """Faces of tet10s bound their union; a quadratic map x = X + c X₀² e₀ keeps the surface
    quadratic, and the volume is ∫ (1 + 2c X₀) dV = V + 2c ∫X₀ dV exactly."""
    X, tets = box_mesh(2, size=2.0)
    nodes, tets10, _ = straight_tet10(X, tets)
    tri = tet10_faces(tets10)  # interior faces cancel in pairs
    c = 0.1
    mapped = nodes + c * np.column_stack([nodes[:, 0] ** 2, 0 * nodes[:, 0], 0 * nodes[:, 0]])
    assert volume(nodes[tri]) == pytest.approx(8.0, rel=1e-12)
    assert volume(mapped[tri]) == pytest.approx(8.0 + 2 * c * 8.0 * 1.0, rel=1e-12)  # ∫X₀ dV = 8 · 1


def test_tri6_volume_gradient_and_hessian_match_finite_differences():
    nodes, tets10 = curved_box(seed=6)
    x = nodes[tet10_faces(tets10[:3])]
    g, H = volume_gradient(x), volume_hessian(x)
    h = 1e-6
    for t in range(len(x)):
        xt = x[t : t + 1].reshape(1, 18)
        for k in range(18):
            d = np.zeros((1, 18))
            d[0, k] = h
            vp, vm = (xt + d).reshape(1, 6, 3), (xt - d).reshape(1, 6, 3)
            assert (volume(vp) - volume(vm)) / (2 * h) == pytest.approx(g[t].ravel()[k], abs=1e-8)
            fd = (volume_gradient(vp) - volume_gradient(vm)).ravel() / (2 * h)
            np.testing.assert_allclose(H[t][:, k], fd, atol=1e-8)


def test_consistent_body_load_sums_to_the_volume():
    nodes, tets10 = curved_box()
    rest = tet10_rest(nodes, tets10)
    w = rest.nodal_volumes(tets10, len(nodes))
    assert w.sum() == pytest.approx(rest.volume.sum(), rel=1e-12)
    Xs, ts = box_mesh(1)
    ns, t10, _ = straight_tet10(Xs, ts)
    r = tet10_rest(ns, t10[:1])
    w1 = r.nodal_volumes(t10[:1], len(ns))
    V = r.volume.sum()
    np.testing.assert_allclose(w1[t10[0, :4]], -V / 20, rtol=1e-12)
    np.testing.assert_allclose(w1[t10[0, 4:]], V / 5, rtol=1e-12)


# --- the robot on the second-order mesh ---------------------------------------------------------


@pytest.fixture(scope="module")
def robot2():
    return build_mesh(RobotGeometry(n_modules=1), "coarse:order=2")


def test_jacobian_ratio_bound_of_straight_distorted_and_folded_elements():
    X, tets = box_mesh(2, size=2.0, jitter=0.1, seed=1)
    nodes, tets10, _ = straight_tet10(X, tets)
    np.testing.assert_allclose(jacobian_ratio_bound(nodes[tets10]), 1.0, rtol=1e-10)  # det J constant
    # slide the mid node of edge 0–1 towards corner 0: the edge's map x(s) has x'(0) ∝ 4f − 1 at
    # fraction f, so the element folds at corner 0 once f < 1/4
    e = nodes[tets10[0]]
    bounds = []
    for f in (0.5, 0.4, 0.2):
        moved = e.copy()
        moved[4] = e[0] + f * (e[1] - e[0])
        bounds.append(jacobian_ratio_bound(moved[None])[0])
    assert bounds[0] == pytest.approx(1.0) and 0 < bounds[1] < 1 and bounds[2] < 0


def test_second_order_mesh_has_curved_exact_cavities_and_ringed_walls():
    medium2 = build_mesh(RobotGeometry(n_modules=1), "medium:order=2")
    g = medium2.geometry
    z0, z1 = g.chamber_z_range(0)
    exact = np.pi * (g.chamber_inner_diameter / 2) ** 2 * (z1 - z0)
    linear = build_mesh(g, "medium")
    for c2, c1 in zip(medium2.cavities, linear.cavities):
        assert c2.triangles.shape[1] == 6
        assert abs(volume(medium2.nodes[c2.triangles]) / exact - 1) < 5e-4  # inscribed 12-gons: −4.5 %
        assert volume(linear.nodes[c1.triangles]) / exact < 0.96
        wall = np.unique(c2.triangles[np.ptp(medium2.nodes[c2.triangles[:, :3], 2], axis=1) > 1e-9])
        assert np.isin(wall, medium2.fibers).all()  # every node of the cavity wall is on a fiber ring
    # every mid node of the chamber loops lies on the circle: none had to be straightened
    c = chamber_centres(g)[0]
    t = medium2.cavities[0].triangles
    mids = medium2.nodes[t[:, 3:]].reshape(-1, 3)
    r = np.hypot(mids[:, 0] - c[0], mids[:, 1] - c[1])
    on = np.abs(r - g.chamber_inner_diameter / 2) < 1e-9
    assert on.sum() > len(mids) / 3  # the horizontal and slanted wall edges (vertical ones too: same x-y)
    assert jacobian_ratio_bound(medium2.nodes[medium2.tets]).min() >= MIN_JACOBIAN_RATIO


def test_arcs_that_would_fold_elements_are_straightened(robot2):
    """On coarse (6 segments per chamber circle, one tet across the 0.5 mm wall) the arc midpoints
    fold elements (1404 of 6930 with det J ≤ 0 somewhere): those edges stay straight, so every
    element is valid and the cavities are the linear mesh's hexagonal prisms."""
    assert jacobian_ratio_bound(robot2.nodes[robot2.tets]).min() >= MIN_JACOBIAN_RATIO
    linear = build_mesh(robot2.geometry, "coarse")
    for c2, c1 in zip(robot2.cavities, linear.cavities):
        assert volume(robot2.nodes[c2.triangles]) == pytest.approx(volume(linear.nodes[c1.triangles]), rel=1e-9)
    assert np.all(tet10_rest(robot2.nodes, robot2.tets).volume > 0)


def test_order_2_preset_spec_and_its_errors():
    assert get_preset("coarse:order=2").order == 2
    with pytest.raises(UserError, match="order"):
        get_preset("coarse:order=3")
    with pytest.raises(UserError, match="equal_area"):
        get_preset("coarse:order=2,equal_area=1")


def test_reduced_model_refuses_a_quadratic_mesh(robot2):
    from softbot_cli.models.reduced.model import ReducedModel  # noqa: PLC0415

    with pytest.raises(UserError, match="linear-tetrahedra"):
        ReducedModel(robot2)


def test_full_model_on_quadratic_mesh_bends_towards_the_pair_and_weighs_right(robot2):
    system = ForceSystem(robot2, MechanicsConfig(), fibers=True)
    linear = ForceSystem(build_mesh(robot2.geometry, "coarse"), MechanicsConfig(), fibers=True)
    assert system.weights.sum(axis=0)[2] == pytest.approx(linear.weights.sum(axis=0)[2], rel=0.02)
    model = FullModel(robot2, MechanicsConfig(gravity=False))
    W = model.linearization().W_ea
    for k in range(3):
        angle = np.degrees(np.arctan2(W[1, k], W[0, k])) % 360
        assert abs((angle - (120 * k + 180) + 180) % 360 - 180) < 2.0
    # compiled assembly equals the reference numpy kernels on the quadratic mesh
    x = robot2.nodes + 0.01 * np.random.default_rng(0).standard_normal(robot2.nodes.shape)
    model.system.set_pressures(np.array([30.0, 0.0, 10.0]))
    r1, K1 = model.evaluate(x)
    r2, K2 = model.evaluate_reference(x)
    np.testing.assert_allclose(r1, r2, atol=1e-10 * np.abs(r2).max())
    assert abs(K1 - K2).max() < 1e-10 * abs(K2).max()
