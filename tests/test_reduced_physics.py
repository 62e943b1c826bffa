"""Physics of the beam-reduced model (docs/design.md §7) on the coarse mesh, and how it relates to the full
model.

Measured when the tests were written (coarse mesh, linear material, E = 100 kPa):
- the three pairs at 60 kPa bend towards 120°·k + 180° within 0.06°, |tip − rest| equal to 1e-12;
- frame refinement, pair 0, on a mesh with a layer every 2.5 mm: the tip moves by 5.8 % of its
  displacement from 10 → 5 mm frames and by 1.6 % from 5 → 2.5 mm (60 kPa), i.e. it converges,
  the increments shrinking ~3.5× per halving; gravity alone: tip sag 0.035 mm (full: 0.112 mm);
- reduced / full tip ratio for bending (5 kPa, 2.5 mm frames, full model with the default fibers):
  0.33 at ν = 0.45, 0.79 at ν = 0.3, 0.96 at ν = 0.15, 0.999 at ν = 0 (the test checks the two ends). The rigid cross-sections
  forbid every in-plane strain (Poisson contraction, the chamber walls' expansion); for a nearly
  incompressible material that constraint is expensive (a laterally constrained strip is stiffer
  by (1−ν)/((1+ν)(1−2ν)) = 3.8 at ν = 0.45), at ν = 0 it costs nothing, and the reduced model then
  reproduces the full one. This is why the calibrated reduced E is far below the full model's
  100 kPa on our meshes.
"""

from __future__ import annotations

import numpy as np
import pytest

from softbot_cli.mesh.resolve import build_mesh
from softbot_cli.models.full import FullModel
from softbot_cli.models.reduced.model import ReducedModel
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.robot.geometry import RobotGeometry

NO_GRAVITY = MechanicsConfig(gravity=False)


def direction_deg(d: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(d[1], d[0])) % 360.0)


def angle_between_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def unit(n: int, k: int, value: float = 1.0) -> np.ndarray:
    p = np.zeros(n)
    p[k] = value
    return p


def solve(model, pressures) -> np.ndarray:
    """Tip displacement (mm) from the rest tip after a converged solve."""
    res = model.solve(np.asarray(pressures, dtype=float))
    assert res.converged and res.residual <= res.tolerance
    return res.tip - np.array([0.0, 0.0, model.mesh.geometry.tip_z])


@pytest.fixture(scope="module")
def mesh():
    return build_mesh(RobotGeometry(n_modules=1), "coarse")


@pytest.fixture(scope="module")
def mesh_fine_frames():
    """Coarse section, but a mesh layer every 2.5 mm, so frames at 10, 5 and 2.5 mm all sit on layers."""
    return build_mesh(RobotGeometry(n_modules=1, frame_spacing=2.5), "coarse")


# --- rest ---------------------------------------------------------------------------------


def test_no_pressure_no_gravity_stays_at_rest(mesh):
    model = ReducedModel(mesh, MechanicsConfig(gravity=False, max_iterations=1))
    res = model.solve(np.zeros(3))
    assert res.converged
    np.testing.assert_allclose(res.tip, [0.0, 0.0, 50.0], atol=1e-12)


def test_rest_is_an_equilibrium_and_gravity_sags_along_plus_z(mesh):
    model = ReducedModel(mesh, NO_GRAVITY)
    r = model.residual(model.beam.rest_state())
    assert np.abs(r).max() < 1e-12  # generalised forces at rest: round-off only
    u = solve(ReducedModel(mesh, MechanicsConfig(gravity=True)), np.zeros(3))
    assert 0.0 < u[2] < 0.2  # tiny: measured 0.035 mm (full model 0.112 mm: rigid sections are stiffer)
    assert np.hypot(u[0], u[1]) < 1e-9


# --- symmetry ------------------------------------------------------------------------------


def test_the_three_pairs_bend_symmetrically(mesh):
    g = mesh.geometry
    model = ReducedModel(mesh, NO_GRAVITY)
    tips = []
    for k in range(3):
        model.reset()
        u = solve(model, unit(3, k, 60.0))
        assert angle_between_deg(direction_deg(u), g.pair_bend_direction_deg(k)) < 2.0, (k, direction_deg(u))
        assert np.hypot(u[0], u[1]) > 1.0  # measured 2.5 mm
        tips.append(np.linalg.norm(u))
    np.testing.assert_allclose(tips, tips[0], rtol=0.01)


# --- frames and the full model ------------------------------------------------------------------


def test_tip_converges_as_the_frames_are_refined(mesh_fine_frames):
    tips = {}
    for spacing in (10.0, 5.0, 2.5):
        model = ReducedModel(mesh_fine_frames, NO_GRAVITY, frame_spacing=spacing)
        assert len(model.frame_z) == round(50 / spacing) + 1
        tips[spacing] = solve(model, unit(3, 0, 60.0))
    d1 = np.linalg.norm(tips[10.0] - tips[5.0])
    d2 = np.linalg.norm(tips[5.0] - tips[2.5])
    size = np.linalg.norm(tips[2.5])
    assert d2 < 0.5 * d1, (d1, d2)  # measured ratio 3.5
    assert d2 < 0.03 * size, (d2, size)  # measured 1.6 %
    # more frames = more freedom: the beam gets softer, never stiffer
    assert abs(tips[10.0][0]) < abs(tips[5.0][0]) < abs(tips[2.5][0])


@pytest.fixture(scope="module")
def reduced_over_full(mesh_fine_frames):
    """{ν: reduced tip x / full tip x} for 5 kPa in pair 0, 2.5 mm frames, gravity off."""
    p = unit(3, 0, 5.0)
    out = {}
    for nu in (0.45, 0.0):
        cfg = MechanicsConfig(gravity=False, poisson=nu)
        full = solve(FullModel(mesh_fine_frames, cfg), p)
        red = solve(ReducedModel(mesh_fine_frames, cfg, frame_spacing=2.5), p)
        assert full[0] < 0 and red[0] < 0
        out[nu] = red[0] / full[0]
    return out


@pytest.mark.slow
def test_reduced_approaches_full_as_poisson_ratio_goes_to_zero(reduced_over_full):
    ratio = reduced_over_full
    assert ratio[0.45] < 0.5, ratio  # measured 0.33: rigid sections stiffen a nearly incompressible robot
    assert ratio[0.0] == pytest.approx(1.0, abs=0.02)  # and cost nothing at ν = 0


# --- sensitivities -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def loaded(mesh):
    """A reduced model at a bent equilibrium (20, 5, 0 kPa, gravity on, rtol 1e-10)."""
    model = ReducedModel(mesh, MechanicsConfig(gravity=True, rtol=1e-10))
    p0 = np.array([20.0, 5.0, 0.0])
    solve(model, p0)
    return model, p0


def test_linearization_W_ea_equals_finite_differences(loaded):
    model, p0 = loaded
    model.solve(p0)
    W = model.linearization().W_ea
    h = 0.5
    fd = np.column_stack(
        [(solve(model, p0 + unit(3, k, h)) - solve(model, p0 - unit(3, k, h))) / (2 * h) for k in range(3)]
    )
    np.testing.assert_allclose(W, fd, rtol=1e-4, atol=1e-5 * np.abs(fd).max())


def test_tip_sensitivity_to_young_equals_finite_difference(loaded):
    model, p0 = loaded
    E0 = model.system.young_kpa
    model.solve(p0)
    dtip = model.tip_sensitivity_to_young()
    h = 1.0
    try:
        model.set_young(E0 + h)
        plus = solve(model, p0)
        model.set_young(E0 - h)
        minus = solve(model, p0)
    finally:
        model.set_young(E0)
        model.solve(p0)
    fd = (plus - minus) / (2 * h)
    assert np.linalg.norm(fd) > 1e-3  # a stiffer robot bends less: the derivative is not small
    np.testing.assert_allclose(dtip, fd, rtol=1e-3, atol=1e-4 * np.abs(fd).max())


@pytest.mark.parametrize("material", ["linear", "neohookean"])
def test_a_restored_snapshot_is_the_state_evaluated_afresh_at_the_new_young_and_gravity(mesh, material):
    """`restore` rescales the snapshot's element pass to today's E and recomputes the weights: its
    residual and tangent equal a fresh element pass at that state, for another E and mounting."""
    model = ReducedModel(mesh, MechanicsConfig(material=material, gravity=True))
    p = np.array([30.0, 10.0, 0.0])
    model.solve(p)
    model.linearization()  # the snapshot then carries the tangent's element pass
    snap = model.snapshot()
    state = snap[0]
    model.set_young(model.system.young_kpa * 1.7)
    model.set_gravity_direction((0.05, -0.03, 1.0))
    model.restore(snap)
    assert model.state is state
    passes = dict(model.passes)
    restored_r, restored_T = model.residual(state), model.tangent(state).T
    assert model.passes == passes  # neither needed an element pass
    model._eval, model._tangent = None, None  # a fresh pass at the same state, E and gravity
    fresh_r, fresh_T = model.residual(state), model.tangent(state).T
    np.testing.assert_allclose(restored_r, fresh_r, rtol=1e-12, atol=1e-12 * np.abs(fresh_r).max())
    np.testing.assert_allclose(restored_T, fresh_T, rtol=1e-12, atol=1e-12 * np.abs(fresh_T).max())
    assert model.passes != passes  # that one was a fresh element pass
    assert np.abs(fresh_r).max() > 1e-6  # away from equilibrium under the new E: the check can fail


def test_a_copied_model_shares_its_read_only_elements_and_solves_alike(mesh):
    """The reach check drives a deep copy of the controller's model: the copy keeps the read-only
    element set (one specialisation of the compiled element kernel, not two) and lands on the
    original's equilibrium."""
    import copy

    from softbot_cli.models.reduced import projection_kernels

    model = ReducedModel(mesh, MechanicsConfig(material="neohookean"))
    twin = copy.deepcopy(model)
    assert twin._elements is model._elements and not twin._elements.tets.flags.writeable
    assert twin.system is not model.system  # the rest is copied: the twin's solves leave the model alone
    p = np.array([60.0, 0.0, 20.0])
    tip = model.solve(p).tip
    compiled = len(projection_kernels.project_tets.signatures)
    assert np.array_equal(twin.solve(p).tip, tip)
    assert len(projection_kernels.project_tets.signatures) == compiled
