"""Building the two static models from user choices (one place for defaults)."""

from __future__ import annotations

from dataclasses import replace
from typing import Literal

from .calibrate import calibrated_young
from .fem.system import MechanicsConfig
from .full import FullModel
from .mesh import TetMesh

ModelKind = Literal["full", "reduced"]
FULL_YOUNG_KPA = 100.0  # the paper's equivalent modulus of Ecoflex 00-50 for the full FEM


def mechanics_for(kind: ModelKind, n_modules: int, young_kpa: float | None = None,
                  material: str = "linear", gravity: bool = True, **extra) -> tuple[MechanicsConfig, str]:
    """Mechanics of a model; the reduced model's E defaults to the committed calibration."""
    if young_kpa is not None:
        E, source = young_kpa, "command line"
    elif kind == "full":
        E, source = FULL_YOUNG_KPA, "paper (full FEM)"
    else:
        E, source = calibrated_young(n_modules, FULL_YOUNG_KPA)
    cfg = MechanicsConfig(material=material, young_kpa=E, gravity=gravity)  # type: ignore[arg-type]
    return (replace(cfg, **extra) if extra else cfg), source


def make_model(kind: ModelKind, mesh: TetMesh, mechanics: MechanicsConfig, frame_spacing: float | None = None,
               solver: str = "auto"):
    if kind == "full":
        return FullModel(mesh, mechanics, solver=solver)
    from .reduced.model import ReducedModel

    return ReducedModel(mesh, mechanics, frame_spacing=frame_spacing)


def solve_ramped(model, pressures_kpa, max_step_kpa: float = 50.0, progress=None):
    """Solve at `pressures_kpa` from the model's current state in load steps of at most
    `max_step_kpa` (continuation: large single steps make the full model's Newton slow to converge).
    Returns the last StaticResult with iterations and seconds summed over the steps; `progress`
    (a str callback) gets one line per load step."""
    import numpy as np

    from .solve import ramp

    start = np.asarray(model.system.pressures_kpa, float).copy()
    target = np.asarray(pressures_kpa, float)
    n = max(1, int(np.ceil(np.max(np.abs(target - start)) / max_step_kpa - 1e-9)))
    return ramp(model.solve, start, target, n, progress)
