"""Physics of the full FEM model on the coarse mesh (docs/design.md §2, §5).

Linear (corotational) material, E = 100 kPa, ν = 0.45, default fibers (100 N/mm per segment) unless
a test says otherwise; gravity off except in the gravity test. Solved models are module-scoped
fixtures: the 50 → 100 → 200 kPa ladder in pair 0 (warm-started load steps) serves the direction,
hoop-strain and Neo-Hookean tests.

Numbers measured on this mesh (the asserts below state the margins):
- pair k at 50 kPa bends towards 120°·k + 180° within 0.11°; the three pairs give the same
  |tip − rest| to 1e-9; two modules: pair 3 at 10 kPa within 0.18°, and the small-pressure tip
  directions (W_ea columns at rest) of pairs 3–5 within 0.2°;
- superposition at 2 kPa: relative error 0.29 %, equal to the single-pair self-nonlinearity
  ‖tip(2p) − 2 tip(p)‖ / ‖2 tip(p)‖ = 0.29 %, and both double at 4 kPa (second-order effects);
- hoop strain of pair 0's fiber segments (chamber mid-region) at 200 kPa: 0.96 % mean, 0.97 % max;
  at 50 kPa 0.22 % with fibers; without fibers 9.7 % (mean) already at 10 kPa;
- Neo-Hookean vs linear tip: 0.13 % apart at 2 kPa, 3.3 % at 50 kPa, 6.6 % at 100 kPa;
- gravity, no pressure: tip sag +0.112 mm, 0.85 × the uniform-bar estimate ρ g L² / (2E).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from softbot_cli.fem.gravity import STANDARD_GRAVITY
from softbot_cli.models.full import FullModel
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.robot.geometry import chamber_centres

pytestmark = pytest.mark.slow  # physics and end-to-end checks: `make test`, not `make test-fast`

NO_GRAVITY = MechanicsConfig(gravity=False)
LADDER_KPA = (50.0, 100.0, 200.0)


def direction_deg(d: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(d[1], d[0])) % 360.0)


def angle_between_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def solve(model: FullModel, pressures) -> np.ndarray:
    """Tip displacement (mm) from the rest tip after a converged solve."""
    res = model.solve(np.asarray(pressures, dtype=float))
    assert res.converged and res.residual <= res.tolerance
    return res.tip - np.array([0.0, 0.0, model.mesh.geometry.tip_z])


def fresh(mesh, config: MechanicsConfig = NO_GRAVITY) -> FullModel:
    return FullModel(mesh, config)


def rotated_state(mesh, x: np.ndarray, deg: float) -> np.ndarray:
    """x rotated by `deg` about the robot axis, as a state of the same mesh: node i's position goes
    to the node at R·X_i (the generated mesh is D3-symmetric; a warm start, nothing more — Newton
    still has to bring the residual of the new load below tolerance)."""
    t = np.radians(deg)
    R = np.array([[np.cos(t), -np.sin(t), 0.0], [np.sin(t), np.cos(t), 0.0], [0.0, 0.0, 1.0]])
    dist, image = cKDTree(mesh.nodes).query(mesh.nodes @ R.T)
    assert dist.max() < 1e-9  # the node set is symmetric
    out = np.empty_like(x)
    out[image] = x @ R.T
    return out


def unit(n: int, k: int, value: float = 1.0) -> np.ndarray:
    p = np.zeros(n)
    p[k] = value
    return p


def hoop_segments(mesh, pair: int) -> np.ndarray:
    """Fiber segments (chamber boundary loop edges) of `pair`'s chambers in the chamber mid-region
    (more than 10 mm from either cap, away from the cap's end effects)."""
    g = mesh.geometry
    mid = mesh.nodes[mesh.fibers].mean(axis=1)
    centres = chamber_centres(g)
    local = np.argmin(np.linalg.norm(mid[:, None, :2] - centres[None], axis=2), axis=1)
    module = np.zeros(len(mid), dtype=int)
    for m in range(g.n_modules):
        module[mid[:, 2] > g.module_z_range(m)[0]] = m
    chamber = module * g.chambers_per_module + local
    in_pair = np.array([g.pair_of_chamber(int(c)) == pair for c in chamber])
    z0, z1 = g.chamber_z_range(0)
    sel = in_pair & (module == 0) & (mid[:, 2] > z0 + 10) & (mid[:, 2] < z1 - 10)
    assert sel.sum() >= 24  # several planes of both chambers of the pair
    return mesh.fibers[sel]


def hoop_strain(mesh, x: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Relative length change of each segment."""
    l0 = np.linalg.norm(mesh.nodes[segments[:, 1]] - mesh.nodes[segments[:, 0]], axis=1)
    return np.linalg.norm(x[segments[:, 1]] - x[segments[:, 0]], axis=1) / l0 - 1.0


@pytest.fixture(scope="module")
def ladder(mesh1):
    """Pair 0 through 50, 100, 200 kPa, warm-started: {pressure: (tip displacement, x)}."""
    model = fresh(mesh1)
    out = {}
    for p in LADDER_KPA:
        u = solve(model, unit(3, 0, p))
        out[p] = (u, model.x.copy())
    return out


@pytest.fixture(scope="module")
def small(mesh1):
    """Tip displacements at small pressures from rest (rtol 1e-9, so solver error ≪ nonlinearity)."""
    cfg = MechanicsConfig(gravity=False, rtol=1e-9)
    loads = {"a": [2.0, 0.0, 0.0], "b": [0.0, 2.0, 0.0], "ab": [2.0, 2.0, 0.0], "2a": [4.0, 0.0, 0.0]}
    return {k: solve(fresh(mesh1, cfg), p) for k, p in loads.items()}


# --- bending directions ---------------------------------------------------------------------


def test_each_pair_bends_the_tip_away_from_itself(mesh1, ladder):
    """Pair 0 from rest; pairs 1 and 2 warm-started from pair 0's equilibrium rotated by 120°·k
    (cheap when the answer is that rotation, which is what D3 symmetry predicts; a mislabelled
    pair or cavity would send Newton elsewhere)."""
    g = mesh1.geometry
    tips = {0: ladder[50.0][0]}
    model = fresh(mesh1)
    for k in (1, 2):
        model.x = rotated_state(mesh1, ladder[50.0][1], 120.0 * k)
        tips[k] = solve(model, unit(3, k, 50.0))
    for k, u in tips.items():
        assert angle_between_deg(direction_deg(u), g.pair_bend_direction_deg(k)) < 2.0, (k, direction_deg(u))
        assert np.hypot(u[0], u[1]) > 3.0  # a real bend (measured 5.3 mm at 50 kPa)
    # D3 symmetry of the design: the three pairs bend equally far
    mags = [np.linalg.norm(tips[k]) for k in range(3)]
    np.testing.assert_allclose(mags, mags[0], rtol=1e-6)


def test_second_module_pairs_bend_the_tip_the_same_ways(mesh2):
    """Pair 3 by a nonlinear solve from rest (10 kPa), pairs 4 and 5 warm-started from its rotated
    equilibrium; and pairs 0–5 in the small-pressure limit, the columns of W_ea at rest."""
    g = mesh2.geometry
    model = fresh(mesh2)
    W = model.linearization().W_ea  # fresh model: rest state, zero pressure
    for k in range(6):
        assert g.pair_bend_direction_deg(k) == g.pair_bend_direction_deg(k % 3)
        assert angle_between_deg(direction_deg(W[:, k]), g.pair_bend_direction_deg(k)) < 2.0, (
            k,
            direction_deg(W[:, k]),
        )
    # module 1's bend also tilts module 2 (longer lever): its pairs move the tip more than module 2's
    assert np.all(np.hypot(W[0, 3:], W[1, 3:]) < np.hypot(W[0, :3], W[1, :3]))
    u3 = solve(model, unit(6, 3, 10.0))
    x3 = model.x.copy()
    for k in (3, 4, 5):
        if k > 3:
            model.x = rotated_state(mesh2, x3, 120.0 * (k - 3))
        u = solve(model, unit(6, k, 10.0))
        assert angle_between_deg(direction_deg(u), g.pair_bend_direction_deg(k)) < 2.0, (k, direction_deg(u))
        assert np.hypot(u[0], u[1]) > 0.5  # measured 1.36 mm
        np.testing.assert_allclose(np.linalg.norm(u), np.linalg.norm(u3), rtol=1e-6)
        # module 2's chambers load module 1 with nothing but internal forces: the middle hardly moves
        mid = model.observers["middle"](model.x) - np.array([0.0, 0.0, g.middle_z])
        assert np.linalg.norm(mid) < 0.01 * np.linalg.norm(u)


def test_equal_pressure_in_all_pairs_elongates_without_bending(mesh1):
    u = solve(fresh(mesh1), np.full(3, 30.0))
    assert u[2] > 0.5  # measured +1.5 mm
    assert np.hypot(u[0], u[1]) < 1e-6 * u[2]  # D3-symmetric mesh and load: no bend at all


# --- small loads: superposition --------------------------------------------------------------


def test_small_loads_superpose_to_within_the_measured_nonlinearity(small):
    """tip(p_a + p_b) − tip0 ≈ (tip(p_a) − tip0) + (tip(p_b) − tip0), gravity off.

    Tolerance derived from the model's own nonlinearity at the same load level: the superposition
    error of two 2 kPa loads is a second-order (mixed) term, of the size of the single-load
    self-nonlinearity δ = ‖tip(2p_a) − 2 tip(p_a)‖ / ‖2 tip(p_a)‖ (measured 0.29 % vs 0.29 %), so we
    require the relative error to be at most 2 δ, and δ itself (a property of the model, not of the
    test) to be below 1 %."""
    a, b, ab, a2 = small["a"], small["b"], small["ab"], small["2a"]
    err = np.linalg.norm(ab - (a + b)) / np.linalg.norm(a + b)
    delta = np.linalg.norm(a2 - 2 * a) / np.linalg.norm(2 * a)
    assert delta < 0.01
    assert err <= 2 * delta, (err, delta)
    assert np.linalg.norm(a) > 0.1  # measured 0.21 mm: the test is not vacuous


# --- no load, gravity -------------------------------------------------------------------------


def test_no_pressure_no_gravity_stays_at_rest(mesh1):
    model = FullModel(mesh1, MechanicsConfig(gravity=False, max_iterations=1))
    res = model.solve(np.zeros(3))
    assert res.converged
    np.testing.assert_allclose(res.x, mesh1.nodes, atol=1e-12)
    np.testing.assert_allclose(res.tip, [0.0, 0.0, 50.0], atol=1e-12)


def test_no_pressure_no_gravity_leaves_the_rest_state_in_equilibrium(mesh1):
    """The rest state is an equilibrium to round-off (force ~1e-14 N)."""
    model = fresh(mesh1)
    r, _ = model.evaluate(mesh1.nodes.copy())
    assert np.abs(r).max() < 1e-12


def test_gravity_makes_the_hanging_robot_sag_a_little_along_plus_z(mesh1):
    g = mesh1.geometry
    cfg = MechanicsConfig(gravity=True)
    u = solve(fresh(mesh1, cfg), np.zeros(3))
    # uniform hanging bar of the free length L: δ = ρ g L² / (2E); the clamp's lateral restraint
    # stiffens, the solid caps add weight: measured 0.85 of it
    L = g.tip_z
    bar = cfg.density_kg_m3 * 1e-12 * STANDARD_GRAVITY * L**2 / (2 * cfg.young_kpa * 1e-3)
    assert 0.7 * bar < u[2] < 1.0 * bar, (u[2], bar)
    assert np.hypot(u[0], u[1]) < 1e-9  # straight down the axis


# --- fibers: hoop strain -------------------------------------------------------------------


def test_default_fibers_keep_hoop_strain_below_one_percent_at_200_kpa(mesh1, ladder):
    seg = hoop_segments(mesh1, 0)
    e200 = hoop_strain(mesh1, ladder[200.0][1], seg)
    assert e200.max() < 0.01, e200.max()  # docs/design.md §5; measured 0.97 % max, 0.96 % mean
    assert e200.min() > 0.0  # the walls do expand (pressure inside)
    # hoop strain grows about linearly with pressure: the fibers carry the hoop load
    e50 = hoop_strain(mesh1, ladder[50.0][1], seg)
    assert e200.mean() / e50.mean() == pytest.approx(4.0, rel=0.15)


def test_without_fibers_the_chamber_walls_balloon(mesh1, ladder):
    """Fibers off: at only 10 kPa the mean hoop strain is 9.7 %, ~40× the fibered walls' strain at
    five times the pressure (0.22 % at 50 kPa; the fibered strain is linear in p, see above, so
    ~200× at equal pressure). (Unreinforced, Newton finds no equilibrium beyond ~75 kPa.)"""
    seg = hoop_segments(mesh1, 0)
    model = fresh(mesh1, MechanicsConfig(gravity=False, fiber_stiffness_n_per_mm=0.0))
    assert model.system.springs is None
    solve(model, unit(3, 0, 10.0))
    bare = hoop_strain(mesh1, model.x, seg).mean()
    fibered = hoop_strain(mesh1, ladder[50.0][1], seg).mean()
    assert bare > 0.05, bare
    assert bare > 20 * fibered, (bare, fibered)


# --- materials ----------------------------------------------------------------------------


def test_neo_hookean_agrees_with_linear_at_small_pressure_and_not_at_large(mesh1, small, ladder):
    """Neo-Hookean at 2 kPa from rest; at 50 and 100 kPa warm-started from the linear material's
    equilibrium (a few Newton iterations instead of a load ladder)."""
    model = fresh(mesh1, MechanicsConfig(gravity=False, material="neohookean", rtol=1e-9))
    nh = {2.0: solve(model, unit(3, 0, 2.0))}
    for p in (50.0, 100.0):
        model.x = ladder[p][1].copy()
        nh[p] = solve(model, unit(3, 0, p))

    def rel(a, b):
        return np.linalg.norm(a - b) / np.linalg.norm(b)

    d2, d50, d100 = rel(nh[2.0], small["a"]), rel(nh[50.0], ladder[50.0][0]), rel(nh[100.0], ladder[100.0][0])
    assert d2 < 0.01, d2  # measured 0.13 %: same small-strain limit (same E, ν)
    assert d50 > 0.015, d50  # measured 3.3 %
    assert d100 > 0.04 and d100 > 1.5 * d50, (d50, d100)  # measured 6.6 %: grows with the load


# --- linearisation ------------------------------------------------------------------------


def test_linearization_W_ea_equals_finite_differences(mesh1):
    """At a bent, loaded equilibrium (20, 5, 0 kPa): W_ea[:, k] = ∂tip/∂p_k by central differences
    (δ = 0.5 kPa, warm-started solves at rtol 1e-10)."""
    model = FullModel(mesh1, MechanicsConfig(gravity=True, rtol=1e-10))
    p0 = np.array([20.0, 5.0, 0.0])
    solve(model, p0)
    W = model.linearization().W_ea
    h = 0.5
    fd = np.column_stack(
        [(solve(model, p0 + unit(3, k, h)) - solve(model, p0 - unit(3, k, h))) / (2 * h) for k in range(3)]
    )
    np.testing.assert_allclose(W, fd, rtol=1e-4, atol=1e-5 * np.abs(fd).max())
