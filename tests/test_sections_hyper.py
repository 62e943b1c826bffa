"""The hyper-reduced deformable-section model (models/reduced/deformable_hyper.py).

With every tetrahedron sampled at weight 1 the sampled body must be the plain model exactly —
gravity through one point per frame, fibers, cavities and effectors included; with an ECSW fit
it must follow the plain model closely with a fraction of the elements. Measured when the test
was written (coarse, 8 random training states, tolerance 1e-3): 1068 of 6930 tets, calibration-test
tips within 0.020 / 0.073 / 0.053 mm of the plain model.
"""

from __future__ import annotations

import numpy as np
import pytest

from softbot_cli.models.base import solve_ramped
from softbot_cli.models.loadcases import calibration_cases
from softbot_cli.models.reduced.deformable import SectionModel
from softbot_cli.models.reduced.deformable_hyper import HyperSectionModel, fitted_reduction
from softbot_cli.models.reduced.hyper import HyperReduction, TrainingSet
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
    for m in (plain, h):
        m.reset()
        m.system.set_pressures(np.zeros(3))
    r_plain, r_hyper = (solve_ramped(m, [100.0, 0.0, 0.0]) for m in (plain, h))
    assert np.linalg.norm(r_hyper.tip - r_plain.tip) < 1e-8
    assert np.abs(r_hyper.x - r_plain.x).max() < 1e-8  # the mesh's positions from the full mapping
    da, db = plain.load_sensitivities()["tip"], h.load_sensitivities()["tip"]
    assert np.allclose(db[0], da[0], rtol=1e-8, atol=1e-12) and np.allclose(db[1], da[1], rtol=1e-8, atol=1e-9)
    wa, wb = plain.linearization().W_ea, h.linearization().W_ea
    assert np.abs(wb - wa).max() <= 1e-8 * np.abs(wa).max()


def test_an_ecsw_fit_follows_the_plain_model_with_few_elements(mesh1, plain, tmp_path):
    config = MechanicsConfig(young_kpa=100.0)
    training = TrainingSet(n_random=8, tolerance=1e-3)
    red = fitted_reduction(mesh1, config, BASIS, training, tmp_path)
    assert len(red.elements) < 0.2 * len(mesh1.tets) and red.relative_residual <= 1e-3
    again = fitted_reduction(mesh1, config, BASIS, training, tmp_path)  # read back from the cache
    assert np.array_equal(again.elements, red.elements) and again.info["cache"].startswith(str(tmp_path))
    h = HyperSectionModel(mesh1, config, basis=BASIS, reduction=red)
    ref = SectionModel(mesh1, config, basis=BASIS)
    for name, p in calibration_cases(1).items():
        tips = []
        for m in (ref, h):
            m.reset()
            m.system.set_pressures(np.zeros(3))
            tips.append(solve_ramped(m, p).tip)
        assert np.linalg.norm(tips[1] - tips[0]) < 0.1, name  # of tip motions of 5–20 mm


def test_the_shipped_one_module_calibration_comes_with_its_fit():
    """`softbot run --reduced-kinematics sections --controller-model hyper` on the shipped
    one-module calibration trains nothing."""
    from softbot_cli.calibration.setup import controller_setup
    from softbot_cli.mesh.resolve import resolve_mesh
    from softbot_cli.models.reduced.deformable_hyper import TRAINING, reduction_key
    from softbot_cli.models.reduced.hyper import SHIPPED
    from softbot_cli.models.reduced.section_modes import DEFAULT_BASIS

    for n in (1,):
        setup = controller_setup(n, kinematics="sections", controller_model="hyper")
        key = reduction_key(resolve_mesh(n, setup.mesh), setup.mechanics, setup.basis or DEFAULT_BASIS[n], TRAINING[n])
        assert (SHIPPED / f"sections-hyper-{key}.npz").exists(), n
