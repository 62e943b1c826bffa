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


def solve_ramped(model, pressures_kpa, max_step_kpa: float = 50.0):
    """Solve at `pressures_kpa` from the model's current state in load steps of at most
    `max_step_kpa` (continuation: large single steps make the full model's Newton slow to converge).
    Returns the last StaticResult with iterations and seconds summed over the steps."""
    import numpy as np

    start = np.asarray(model.system.pressures_kpa, float).copy()
    target = np.asarray(pressures_kpa, float)
    n = max(1, int(np.ceil(np.max(np.abs(target - start)) / max_step_kpa - 1e-9)))
    iterations, seconds = 0, 0.0
    for i in range(1, n + 1):
        res = model.solve(start + (target - start) * (i / n))
        iterations += res.iterations
        seconds += res.seconds
    res.iterations, res.seconds = iterations, seconds
    return res


def solve_robust(model, pressures_kpa, min_step_kpa: float = 1.0):
    """model.solve(p); if Newton fails, go back to the last equilibrium and approach p in load steps,
    halving the step until `min_step_kpa` (then the ConvergenceError stands). Used for every solve in
    a run, where one hard step must not end a long experiment."""
    import numpy as np

    from .errors import ConvergenceError

    attr = "state" if hasattr(model, "beam") else "x"
    saved_state, saved_p = getattr(model, attr), np.asarray(model.system.pressures_kpa, float).copy()
    try:
        return model.solve(pressures_kpa)
    except ConvergenceError:
        pass
    step = float(np.max(np.abs(np.asarray(pressures_kpa, float) - saved_p))) / 2.0
    while step >= min_step_kpa:
        setattr(model, attr, saved_state)
        model.system.set_pressures(saved_p)
        try:
            return solve_ramped(model, pressures_kpa, max_step_kpa=step)
        except ConvergenceError:
            step /= 2.0
    setattr(model, attr, saved_state)
    model.system.set_pressures(saved_p)
    raise ConvergenceError(f"no equilibrium found at {np.round(pressures_kpa, 1).tolist()} kPa, "
                           f"even in load steps of {2 * step:.2g} kPa")
