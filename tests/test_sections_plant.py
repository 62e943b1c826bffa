"""The reduced plant on deformable sections (`reduced_kinematics: sections` in a rig file): the
virtual rig's frozen differences on the hyper-reduced deformable-section model, fitted with the
rig's material on first use. It lands where the full-FEM virtual rig does; the rigid-section reduced
plant, at its locking-compensated E, does not. `coarse`, the shipped calibrations."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from softbot_cli.calibration.store import find_calibration
from softbot_cli.config import load
from softbot_cli.plants.simulated import SimulatedPlant, VirtualRigConfig
from softbot_cli.resources import data_dir

pytestmark = pytest.mark.slow

RIG = VirtualRigConfig(mesh="coarse", tracker_noise_mm=0.0, regulator_tau_s=0.0)  # no lag: the commanded pressures
COMMANDS_KPA = ([150.0, 0.0, 0.0], [0.0, 120.0, 60.0], [100.0, 100.0, 100.0])


def _truth_tips(kind: str, config: VirtualRigConfig) -> tuple[np.ndarray, SimulatedPlant]:
    plant = SimulatedPlant(kind, 1, 0, config)
    plant.start()
    tips = [plant.step(np.array(p), 0.1).truth_tip for p in COMMANDS_KPA]
    return np.array(tips), plant


def test_the_sections_plant_lands_where_the_full_fem_rig_does_and_the_rigid_one_does_not() -> None:
    virtual, _ = _truth_tips("virtual", RIG)
    rigid, _ = _truth_tips("reduced", RIG)
    sections, plant = _truth_tips("reduced", replace(RIG, reduced_kinematics="sections"))
    off_sections = np.linalg.norm(sections - virtual, axis=1)
    off_rigid = np.linalg.norm(rigid - virtual, axis=1)
    assert np.all(off_sections < 0.2), off_sections  # bending 17 mm, elongation 6 mm
    assert np.all(off_rigid[:2] > 10 * off_sections[:2]), (off_rigid, off_sections)
    meta = plant.describe()
    assert meta["reduced_kinematics"] == "sections" and "deformable sections" in meta["model"]
    assert meta["young_kpa"] == find_calibration(1, None, "sections").young_kpa  # the physical E, not 29 kPa
    assert meta["mesh"] == "coarse" and meta["material"] == "neohookean"


def test_the_shipped_rig_file_changes_only_the_kinematics() -> None:
    shipped = load(VirtualRigConfig, data_dir("experiments") / "rig-sections.yaml")
    assert shipped == replace(
        load(VirtualRigConfig, data_dir("experiments") / "rig-virtual.yaml"), reduced_kinematics="sections"
    )


def test_the_converged_mesh_rig_changes_only_the_mesh() -> None:
    """rig-converged: the virtual rig on `medium`'s section with 1.5 mm layers and equal-area
    chamber polygons (docs/convergence.md §1.1), every frozen difference the virtual rig's."""
    from softbot_cli.mesh.presets import get_preset

    shipped = load(VirtualRigConfig, data_dir("experiments") / "rig-converged.yaml")
    virtual = load(VirtualRigConfig, data_dir("experiments") / "rig-virtual.yaml")
    assert shipped == replace(virtual, mesh="medium:dz=1.5,equal_area=1")
    preset, medium = get_preset(shipped.mesh), get_preset("medium")
    assert preset.equal_area and preset.dz == 1.5 and replace(preset, dz=medium.dz, equal_area=False) == medium
