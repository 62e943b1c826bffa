"""The reduced-coordinate step of the hyper-reduced deformable-section model
(models/reduced/deformable_step.py, section_kernels.py).

Its residual and tangent must be the nodal evaluation's (SectionModel._evaluate: every node of the
body mapped, the body's CSR tangent projected) to round-off — with every element at weight 1, the
plain model's — its tangent the residual's derivative, its band LU with Broyden updates the dense
solve, and its equilibria the plain model's to the Newton tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

from softbot_cli.models.base import solve_from_rest
from softbot_cli.models.reduced.deformable import SectionModel
from softbot_cli.models.reduced.deformable_hyper import HyperSectionModel
from softbot_cli.models.reduced.deformable_step import BandTangent
from softbot_cli.models.reduced.hyper import HyperReduction
from softbot_cli.models.system import MechanicsConfig

BASIS = ("affine", "anticlastic", "chambers", "pod3")
CONFIG = MechanicsConfig(young_kpa=100.0, rtol=1e-10)
PRESSURES = np.array([120.0, 0.0, 40.0])


def _whole(mesh) -> HyperReduction:
    M = len(mesh.tets)
    return HyperReduction(np.arange(M), np.ones(M), M, M, 0, 0.0, 0.0)


def _sampled(mesh, seed=1) -> HyperReduction:
    rng = np.random.default_rng(seed)
    M = len(mesh.tets)
    idx = np.sort(rng.choice(M, M // 5, replace=False))
    return HyperReduction(idx, rng.uniform(0.5, 8.0, len(idx)), M, M, 0, 0.0, 0.0)


@pytest.fixture(scope="module")
def plain(mesh1):
    return SectionModel(mesh1, CONFIG, basis=BASIS)


@pytest.fixture(scope="module")
def whole(mesh1):
    return HyperSectionModel(mesh1, CONFIG, basis=BASIS, reduction=_whole(mesh1))


def _state(model, seed=0, scale=0.05):
    rng = np.random.default_rng(seed)
    mp = model.mapping
    return mp.retract(mp.rest_state(), scale * rng.standard_normal(mp.n_dofs))


def _relative(a, b) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def test_every_element_at_weight_one_is_the_plain_model(plain, whole):
    for m in (plain, whole):
        m.system.set_pressures(PRESSURES)
    s = _state(plain)
    ref = plain._evaluate(s, True)
    assert _relative(whole.fast_residual(s), ref.rho) <= 1e-9
    assert _relative(whole.fast_tangent_matrix(s), ref.T) <= 1e-9
    r_plain, r_fast = (solve_from_rest(m, [100.0, 0.0, 0.0]) for m in (plain, whole))
    assert r_fast.converged and np.linalg.norm(r_fast.tip - r_plain.tip) < 1e-8
    wa, wb = plain.linearization(), whole.linearization()
    assert _relative(wb.W_ea, wa.W_ea) <= 1e-8 and _relative(wb.W_aa, wa.W_aa) <= 1e-8


@pytest.mark.parametrize("material", ["linear", "neohookean"])
def test_a_sampled_body_matches_its_nodal_evaluation(mesh1, material):
    """Weighted elements, fibers, cavities and gravity points: the reduced-coordinate passes equal
    SectionModel's nodal evaluation of the same body."""
    config = MechanicsConfig(young_kpa=100.0, material=material)
    h = HyperSectionModel(mesh1, config, basis=BASIS, reduction=_sampled(mesh1))
    h.system.set_pressures(PRESSURES)
    s = _state(h, seed=3, scale=0.03)
    ref = h._evaluate(s, True)
    assert _relative(h.fast_residual(s), ref.rho) <= 1e-9
    assert _relative(h.fast_tangent_matrix(s), ref.T) <= 1e-9


def test_the_tangent_is_the_residuals_derivative(whole):
    """T = −∂ρ/∂q by central differences along random directions (ρ(q ⊕ δq) ≈ ρ − T δq)."""
    whole.system.set_pressures(PRESSURES)
    s = _state(whole, seed=5)
    T = whole.fast_tangent_matrix(s)
    rng = np.random.default_rng(7)
    mp = whole.mapping
    for _ in range(3):
        v = rng.standard_normal(mp.n_dofs)
        eps = 1e-6
        fd = (whole.fast_residual(mp.retract(s, -eps * v)) - whole.fast_residual(mp.retract(s, eps * v))) / (2 * eps)
        assert np.linalg.norm(fd - T @ v) <= 1e-6 * np.linalg.norm(T @ v)


def test_the_band_factorisation_and_its_updates_solve_as_dense(whole):
    whole.system.set_pressures(PRESSURES)
    s = _state(whole, seed=9)
    tg = BandTangent(s, whole.fast_tangent_matrix(s), 2 * whole.mapping.width - 1)
    rng = np.random.default_rng(11)
    b = rng.standard_normal((whole.n_dofs, 3))
    assert _relative(tg.solve(b), np.linalg.solve(tg.T, b)) <= 1e-9
    # Broyden: the updated tangent maps each step d to its y (the last exactly, T' d = y) and is
    # the rank-one update T + (y − T d) dᵀ / dᵀd of the dense matrix
    d, y = rng.standard_normal(whole.n_dofs), tg.T @ rng.standard_normal(whole.n_dofs)
    up = tg.secant(d, y)
    assert up.state is None and up.updates == 1
    assert np.linalg.norm(up.solve(y) - d) <= 1e-9 * np.linalg.norm(d)
    dense = tg.T + np.outer(y - tg.T @ d, d) / (d @ d)
    assert _relative(up.solve(b), np.linalg.solve(dense, b)) <= 1e-8
