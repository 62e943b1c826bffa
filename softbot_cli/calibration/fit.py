"""Young's-modulus calibration of the reduced model (paper §III-B-1, docs/design.md §8).

The reduced model's rigid sections add stiffness, so its E is fitted so that its tip matches the
full FEM (E = 100 kPa, fibers) in the paper's three static tests. Objective
Φ(E) = ½ Σ_tests ‖tip_r(E) − tip_full‖²; its gradient comes from implicit differentiation of the
reduced equilibrium (ReducedModel.tip_sensitivity_to_young). Step: Gauss–Newton in E with a
backtracking line search on Φ; stops when the relative step is below `tol` (default 1e-6).
"""

from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from softbot_cli import __version__
from softbot_cli.calibration.store import DEFAULT_KINEMATICS, robot_record, write_document
from softbot_cli.errors import ConvergenceError, UserError
from softbot_cli.mesh.presets import EXPERIMENT_MESH
from softbot_cli.models.base import FULL_YOUNG_KPA, StaticResult, solve_from_rest
from softbot_cli.models.loadcases import calibration_cases

if TYPE_CHECKING:
    from softbot_cli.mesh.tetmesh import TetMesh
    from softbot_cli.models.reduced.deformable import SectionModel
    from softbot_cli.models.reduced.model import ReducedModel


@dataclass
class CalibrationResult:
    young_kpa: float
    initial_young_kpa: float
    iterations: int
    converged: bool
    errors_before_mm: dict[str, float]
    errors_after_mm: dict[str, float]
    history: list[dict[str, float]] = field(default_factory=list)
    targets: dict[str, list[float]] = field(default_factory=dict)


TipFunction = Callable[[float, np.ndarray], np.ndarray]  # (E kPa, pressures) -> tip (3,)
SensFunction = Callable[[float, np.ndarray], tuple[np.ndarray, np.ndarray]]  # -> (tip, dtip/dE)


def fit_young(
    tip_and_sensitivity: SensFunction,
    cases: dict[str, np.ndarray],
    targets: dict[str, np.ndarray],
    young0: float,
    tol: float = 1e-6,
    max_iterations: int = 30,
    bounds: tuple[float, float] = (1.0, 10000.0),
    progress: Callable[[int, float, float], None] | None = None,
) -> CalibrationResult:
    """Gauss–Newton on E with a backtracking line search on Φ(E) = ½ Σ ‖tip(E) − target‖²."""

    def evaluate(E: float):
        res, jac = [], []
        for name, p in cases.items():
            tip, s = tip_and_sensitivity(E, p)
            res.append(tip - targets[name])
            jac.append(s)
        return np.concatenate(res), np.concatenate(jac)

    def errors(r):
        return {name: float(np.linalg.norm(r[3 * i : 3 * i + 3])) for i, name in enumerate(cases)}

    E = float(young0)
    r, s = evaluate(E)
    phi = 0.5 * float(r @ r)
    before = errors(r)
    history = [{"young_kpa": E, "objective": phi, "gradient": float(s @ r)}]
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):
        grad = float(s @ r)
        step = -grad / max(float(s @ s), 1e-300)
        step = float(np.clip(step, -0.5 * E, E))  # at most halve or double E per iteration
        alpha = 1.0
        while True:
            E_new = float(np.clip(E + alpha * step, *bounds))
            r_new, s_new = evaluate(E_new)
            phi_new = 0.5 * float(r_new @ r_new)
            if phi_new <= phi - 1e-4 * alpha * abs(grad * step) or alpha < 1e-3:
                break
            alpha *= 0.5
        rel = abs(E_new - E) / E
        E, r, s, phi = E_new, r_new, s_new, phi_new
        history.append({"young_kpa": E, "objective": phi, "gradient": float(s @ r), "step": alpha})
        if progress:
            progress(it, E, phi)
        if rel < tol:
            converged = True
            break
    return CalibrationResult(
        E,
        float(young0),
        it,
        converged,
        before,
        errors(r),
        history,
        {k: np.asarray(v).tolist() for k, v in targets.items()},
    )


def _reduced_tip_function(model, cases: dict[str, np.ndarray]) -> SensFunction:
    """tip(E, p) and d tip/dE for the reduced model, warm-starting each case from its last state."""
    states: dict[Any, Any] = {}

    def f(E: float, p: np.ndarray):
        model.set_young(E)
        key = np.asarray(p).tobytes()
        res = solve_warm(model, states, key, p)
        sensitivity = model.tip_sensitivity_to_young()
        remember(model, states, key)
        return res.tip, sensitivity

    return f


def solve_warm(model: Any, states: dict[Any, Any], key: Any, p: np.ndarray) -> StaticResult:
    """The equilibrium at `p`, warm-started from case `key`'s last one in `states` (from rest in
    load steps when there is none, or Newton fails from it). The caller keeps the equilibrium for
    the next solve with `remember`, once it has read what it needs. A model with
    `snapshot`/`restore` (the rigid reduced model) keeps each case's element pass too, so the solve
    starts with its exact tangent."""
    res = None
    if key in states:
        if hasattr(model, "restore"):
            model.restore(states[key])
        else:
            model.state = states[key]
        try:
            res = model.solve(p)
        except ConvergenceError:
            res = None
    if res is None:
        res = solve_from_rest(model, p)
    return res


def remember(model: Any, states: dict[Any, Any], key: Any) -> None:
    """Keep case `key`'s equilibrium for its next `solve_warm`; after its linearisation, so that a
    model with `snapshot` keeps the element pass with the tangent."""
    states[key] = model.snapshot() if hasattr(model, "snapshot") else model.state


def _fit_reduced(
    reduced: Any,
    cases: dict[str, np.ndarray],
    targets: dict[str, np.ndarray],
    young0: float,
    tol: float,
    progress: Callable[[str], None] | None,
) -> CalibrationResult:
    """`fit_young` on the reduced model's tips, with one progress line per iteration."""
    say = (lambda it, E, phi: progress(f"iteration {it}: E = {E:.4f} kPa, Φ = {phi:.4e} mm²")) if progress else None
    return fit_young(_reduced_tip_function(reduced, cases), cases, targets, young0, tol=tol, progress=say)


def calibrate_against_full(
    n_modules: int,
    mesh: str = EXPERIMENT_MESH,
    frame_spacing: float | None = None,
    young0: float = 100.0,
    tol: float = 1e-6,
    progress: Callable[[str], None] | None = None,
    kinematics: str = DEFAULT_KINEMATICS,
    robot: Any = None,
) -> tuple[CalibrationResult, dict[str, Any]]:
    """Fit the reduced model's E (rigid or deformable sections) to the full FEM (E = 100 kPa,
    fibers, linear) in the three tests. `robot`: a robot design (robot/description.py Design;
    None: the paper's robot), whose material the full FEM and the reduced model take."""
    from softbot_cli.mesh.resolve import resolve_mesh
    from softbot_cli.models.full import FullModel
    from softbot_cli.models.system import MechanicsConfig

    t0 = time.perf_counter()
    name = f"{n_modules}-module paper robot" if robot is None or robot.is_paper else f"robot {robot.name}"
    if progress:
        progress(f"stage 1/4: meshing the {name} ({mesh})")
    m = resolve_mesh(n_modules, mesh, _geometry(n_modules, frame_spacing, robot))
    cases = calibration_cases(n_modules, m.n_pairs)
    material = {} if robot is None or robot.is_paper else robot.mechanics()
    if progress:
        progress(
            f"  {m.n_nodes} nodes, {len(m.tets)} tetrahedra, {m.n_pairs} actuators ({time.perf_counter() - t0:.1f} s)"
        )
        progress(f"stage 2/4: the full FEM (E = {FULL_YOUNG_KPA:g} kPa) in the {len(cases)} tests")
    full = FullModel(m, MechanicsConfig(**{"young_kpa": FULL_YOUNG_KPA, **material}))
    targets, full_info = {}, {}
    for name, p in cases.items():
        res = solve_from_rest(full, p)
        targets[name] = res.tip
        full_info[name] = {"iterations": res.iterations, "seconds": round(res.seconds, 3)}
        if progress:
            progress(
                f"full FEM {name}: tip {np.round(res.tip, 3).tolist()} ({res.iterations} Newton iterations, {res.seconds:.1f} s)"
            )
    if progress:
        progress(
            f"stage 3/4: building the {'rigid' if kinematics == 'rigid' else 'deformable'}-section reduced model ({time.perf_counter() - t0:.1f} s)"
        )
    reduced = reduced_model(
        m, young0, kinematics, frame_spacing, **{k: v for k, v in material.items() if k != "young_kpa"}
    )
    if progress:
        progress(f"stage 4/4: fitting E from {young0:g} kPa ({time.perf_counter() - t0:.1f} s)")
    result = _fit_reduced(reduced, cases, targets, young0, tol, progress)
    if progress:
        progress(f"done: E = {result.young_kpa:.4f} kPa ({time.perf_counter() - t0:.1f} s)")
    settings = {
        "against": "full",
        "modules": n_modules,
        **_robot_settings(robot, m.n_pairs),
        "mesh": mesh,
        "nodes": m.n_nodes,
        "tetrahedra": int(len(m.tets)),
        "frames": int(len(reduced.frame_z)),
        "frame_spacing_mm": (
            None
            if kinematics == "sections"
            else float(m.geometry.frame_spacing if frame_spacing is None else frame_spacing)
        ),  # sections: a frame at every mesh layer
        "full_model": {
            "young_kpa": full.config.young_kpa,
            "material": full.config.material,
            "fibers_n_per_mm": full.config.fiber_stiffness_n_per_mm,
            "solves": full_info,
        },
        "reduced_model": {"material": "linear", "gravity": True},
        "cases_kpa": {k: v.tolist() for k, v in cases.items()},
        "tolerance": tol,
        **_kinematics_settings(reduced),
    }
    return result, settings


def reduced_model(
    mesh: TetMesh,
    young_kpa: float,
    kinematics: str = DEFAULT_KINEMATICS,
    frame_spacing: float | None = None,
    **mechanics: Any,
) -> ReducedModel | SectionModel:
    """The reduced model to calibrate: rigid sections (ReducedModel) or deformable ones
    (SectionModel, its section modes cached under hyper.cache_dir()); `mechanics`: the
    MechanicsConfig fields of a robot design's material."""
    from softbot_cli.models.system import MechanicsConfig

    config = MechanicsConfig(**{**mechanics, "young_kpa": young_kpa})
    if kinematics == "sections":
        from softbot_cli.models.reduced.deformable import SectionModel
        from softbot_cli.models.reduced.hyper import cache_dir

        return SectionModel(mesh, config, cache=cache_dir())
    from softbot_cli.models.reduced.model import ReducedModel

    return ReducedModel(mesh, config, frame_spacing=frame_spacing)


def _robot_settings(robot: Any, n_actuators: int) -> dict[str, Any]:
    """What a calibration records of a robot design other than the paper's (store.Calibration
    reads `robot` back and refuses the file for any other design)."""
    return {} if robot is None or robot.is_paper else robot_record(robot, n_actuators)


def _kinematics_settings(model: Any) -> dict[str, Any]:
    """What a calibration file records of the model's kinematics (read back by store.Calibration)."""
    if getattr(model, "kinematics", "rigid") == "sections":
        return {"kinematics": "sections", "basis": list(model.basis)}
    return {"kinematics": "rigid"}


def _geometry(n_modules: int, frame_spacing: float | None, robot: Any = None):
    """The geometry to mesh: the design `robot` (None: the paper's robot), at `frame_spacing`."""
    from dataclasses import replace

    from softbot_cli.robot.geometry import RobotGeometry

    if robot is not None:
        geom = robot.geometry
        return geom if frame_spacing is None else replace(geom, frame_spacing=frame_spacing)
    if frame_spacing is None:
        return RobotGeometry(n_modules=n_modules)
    return RobotGeometry(n_modules=n_modules, frame_spacing=frame_spacing)


def calibrate_against_log(
    path: str | Path,
    mesh: str = EXPERIMENT_MESH,
    young0: float | None = None,
    max_samples: int = 40,
    tol: float = 1e-6,
    progress: Callable[[str], None] | None = None,
    kinematics: str = DEFAULT_KINEMATICS,
) -> tuple[CalibrationResult, dict[str, Any]]:
    """Fit the reduced model's E to the measured tip positions and applied pressures of a logged run.

    Samples: the scored steps (exp1: the last step of each hold, where the robot is static), at most
    `max_samples` spread evenly over the run; the pressures are the logged applied pressures (the
    command where no applied pressure was logged). Only E is fitted: pair efficiencies and mounting
    tilt would need more parameters and richer data than one protocol gives (documented choice).
    """
    from softbot_cli.calibration.setup import model_setup
    from softbot_cli.logs.mcap import read_log
    from softbot_cli.mesh.resolve import resolve_mesh

    log = read_log(path)
    n_modules = int(log.meta.get("n_modules", 1))
    desired = {m["step"]: m for m in log.messages.get("/desired", [])}
    measured = {m["step"]: np.array([m["x"], m["y"], m["z"]]) for m in log.messages.get("/measured", [])}
    press = {m["step"]: np.asarray(m["kpa"], float) for m in log.messages.get("/pressure/applied", [])}
    if not press:
        press = {m["step"]: np.asarray(m["kpa"], float) for m in log.messages.get("/pressure/command", [])}
    steps = [
        s
        for s, d in sorted(desired.items())
        if (d.get("hold_last") if log.meta.get("experiment") == "exp1" else d.get("scored"))
        and s in measured
        and s in press
    ]
    if len(steps) < 1:
        raise UserError(f"{path}: no scored steps with measured positions and pressures to fit")
    pick = np.unique(np.linspace(0, len(steps) - 1, min(max_samples, len(steps))).round().astype(int))
    cases = {f"step {steps[i]}": press[steps[i]] for i in pick}
    targets = {f"step {steps[i]}": measured[steps[i]] for i in pick}
    E0 = model_setup("reduced", n_modules, young0, mesh=mesh, kinematics=kinematics).mechanics.young_kpa
    m = resolve_mesh(n_modules, mesh)
    reduced = reduced_model(m, E0, kinematics)
    result = _fit_reduced(reduced, cases, targets, E0, tol, progress)
    settings = {
        "against": str(path),
        "modules": n_modules,
        "mesh": mesh,
        "samples": len(cases),
        "experiment": log.meta.get("experiment"),
        "plant": log.meta.get("plant"),
        "fitted": ["young_kpa"],
        "not_fitted": ["pair efficiencies", "mounting tilt", "tracker offset"],
        "tolerance": tol,
        **_kinematics_settings(reduced),
    }
    return result, settings


def write_calibration(result: CalibrationResult, path: Path, settings: dict[str, Any], *, force: bool = False) -> None:
    """Write the calibration file of an E fit (temporary name, then renamed into place); an
    existing file is replaced only with `force` (UserError otherwise)."""
    doc = {
        "young_kpa": round(result.young_kpa, 6),
        "initial_young_kpa": result.initial_young_kpa,
        "iterations": result.iterations,
        "converged": result.converged,
        "errors_before_mm": {k: round(v, 6) for k, v in result.errors_before_mm.items()},
        "errors_after_mm": {k: round(v, 6) for k, v in result.errors_after_mm.items()},
        "targets_mm": result.targets,
        "history": [{k: float(f"{v:.8g}") for k, v in h.items()} for h in result.history],
        "settings": settings,
        "software": {"softbot": __version__},
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    write_document(doc, path, force=force)
