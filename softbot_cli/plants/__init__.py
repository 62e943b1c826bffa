"""Plants: what produces the measured position (virtual rig, reduced rig, real hardware)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..config import load
from ..errors import UserError
from .base import Measurement, Plant

VIRTUAL_RIG_FILE = Path(__file__).resolve().parent.parent.parent / "experiments" / "rig-virtual.yaml"


def virtual_rig_config(path: str | Path | None = None):
    """The simulated rigs' frozen differences: from `path`, else experiments/rig-virtual.yaml, else
    the built-in defaults (identical to that file)."""
    from .simulated import VirtualRigConfig

    if path is not None:
        return load(VirtualRigConfig, path)
    if VIRTUAL_RIG_FILE.is_file():
        return load(VirtualRigConfig, VIRTUAL_RIG_FILE)
    return VirtualRigConfig()


def make_plant(kind: str, n_modules: int, seed: int = 0, rig: str | Path | None = None,
               mesh: str | None = None) -> Plant:
    """`virtual` (full FEM robot), `reduced` (reduced-model robot) or `hardware` (needs `rig`)."""
    if kind in ("virtual", "reduced"):
        from .simulated import SimulatedPlant

        return SimulatedPlant(kind, n_modules, seed, virtual_rig_config(rig), mesh=mesh)  # type: ignore[arg-type]
    if kind == "hardware":
        if rig is None:
            raise UserError("--plant hardware needs --rig FILE (see experiments/rig-example.yaml)")
        from .hardware import make_hardware_plant

        return make_hardware_plant(str(rig), n_modules)
    raise UserError(f"unknown plant {kind!r} (valid: virtual, reduced, hardware)")


def emulator_physics(n_modules: int, mesh: str = "coarse") -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray | None]]:
    """Physics for the hardware emulators: applied pressures (kPa) -> (tip, middle) in the
    experiment frame, from the reduced-model rig (tilt and pair efficiencies included, no noise:
    the emulated tracker adds its own)."""
    from .simulated import SimulatedPlant

    plant = SimulatedPlant("reduced", n_modules, 0, virtual_rig_config(), mesh=mesh)

    def physics(applied_kpa: np.ndarray):
        res = plant.model.solve(np.clip(np.asarray(applied_kpa, float), 0.0, None))
        tip = plant.R_tilt @ res.tip
        mid = plant.R_tilt @ res.middle if res.middle is not None else None
        return tip, mid

    return physics


__all__ = ["Measurement", "Plant", "make_plant", "emulator_physics", "virtual_rig_config"]
