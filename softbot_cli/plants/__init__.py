"""Plants: what produces the measured position (virtual rig, reduced rig, real hardware)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from softbot_cli.config import load
from softbot_cli.errors import UserError
from softbot_cli.plants.base import Measurement, Plant
from softbot_cli.resources import EXPERIMENTS, find


def virtual_rig_config(path: str | Path | None = None):
    """The simulated rigs' frozen differences: from `path`, else the shipped rig-virtual.yaml
    (the frozen defaults of VirtualRigConfig)."""
    from softbot_cli.plants.simulated import VirtualRigConfig

    if path is not None:
        return load(VirtualRigConfig, find(EXPERIMENTS, path, "rig file", prefix="rig-"))
    return load(VirtualRigConfig, find(EXPERIMENTS, "rig-virtual"))


def rig_file(kind: str, rig: str | Path | None = None) -> Path | None:
    """The rig file a `kind` plant reads for `rig` (a path or a shipped rig's name; None: the
    shipped rig-virtual of the simulated plants, no file for the hardware plant)."""
    if rig is not None:
        return find(EXPERIMENTS, rig, "rig file", prefix="rig-")
    return find(EXPERIMENTS, "rig-virtual") if kind in ("virtual", "reduced") else None


def make_plant(
    kind: str,
    n_modules: int,
    seed: int = 0,
    rig: str | Path | None = None,
    mesh: str | None = None,
    robot: str | None = None,
) -> Plant:
    """`virtual` (full FEM robot), `reduced` (reduced-model robot) or `hardware` (needs `rig`);
    `robot`: a robot design (file or shipped stem; None: the paper's robot of `n_modules`)."""
    if kind in ("virtual", "reduced"):
        from softbot_cli.plants.simulated import SimulatedPlant

        return SimulatedPlant(kind, n_modules, seed, virtual_rig_config(rig), mesh=mesh, robot=robot)  # type: ignore[arg-type]
    if kind == "hardware":
        if rig is None:
            raise UserError("--plant hardware needs --rig FILE (the shipped rig-example is a template)")
        design = None
        if robot is not None:
            from softbot_cli.robot.description import resolve_design

            design = resolve_design(robot, n_modules)
        from softbot_cli.plants.hardware import make_hardware_plant

        return make_hardware_plant(str(rig), n_modules, robot=None if design is None or design.is_paper else design)
    raise UserError(f"unknown plant {kind!r} (valid: virtual, reduced, hardware)")


def emulator_physics(
    n_modules: int, mesh: str = "coarse", robot: Any = None
) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray | None]]:
    """Physics for the hardware emulators: applied pressures (kPa, one per actuator in the robot's
    order) -> (tip, middle) in the experiment frame, from the reduced-model rig (tilt and pair
    efficiencies included, no noise: the emulated tracker adds its own). `robot`: a robot design
    (robot/description.py Design; None: the paper's robot)."""
    from softbot_cli.plants.simulated import SimulatedPlant

    design = None if robot is None else str(robot.path)
    plant = SimulatedPlant("reduced", n_modules, 0, virtual_rig_config(), mesh=mesh, robot=design)

    def physics(applied_kpa: np.ndarray):
        res = plant.model.solve(np.clip(np.asarray(applied_kpa, float), 0.0, None))
        tip = plant.R_tilt @ res.tip
        mid = plant.R_tilt @ res.middle if res.middle is not None else None
        return tip, mid

    return physics


__all__ = ["Measurement", "Plant", "make_plant", "emulator_physics", "rig_file", "virtual_rig_config"]
