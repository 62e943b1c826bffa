"""Young's-modulus calibration of the reduced model (paper §III-B-1, SPEC §12).

The reduced model's rigid sections add stiffness, so its E is fitted so that its tip matches the
full FEM (E = 100 kPa, fibers) in the paper's three static tests. Objective
Φ(E) = ½ Σ_tests ‖tip_r(E) − tip_full‖²; its gradient comes from implicit differentiation of the
reduced equilibrium (ReducedModel.tip_sensitivity_to_young). Step: Gauss–Newton in E with a
backtracking line search on Φ; stops when the relative step is below `tol` (default 1e-6).
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

from . import __version__
from .errors import UserError

CALIBRATION_DIR = Path(__file__).resolve().parent.parent / "calibration"


def calibration_cases(n_modules: int) -> dict[str, np.ndarray]:
    """The paper's three static tests (kPa per pair). Two modules: the same pattern in each module."""
    base = {
        "elongation_all_pairs_100kpa": [100.0, 100.0, 100.0],
        "one_pair_200kpa": [200.0, 0.0, 0.0],
        "two_pairs_150kpa": [150.0, 150.0, 0.0],
    }
    return {k: np.tile(np.asarray(v), n_modules) for k, v in base.items()}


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


def fit_young(tip_and_sensitivity: SensFunction, cases: dict[str, np.ndarray], targets: dict[str, np.ndarray],
              young0: float, tol: float = 1e-6, max_iterations: int = 30,
              bounds: tuple[float, float] = (1.0, 10000.0),
              progress: Callable[[int, float, float], None] | None = None) -> CalibrationResult:
    """Gauss–Newton on E with a backtracking line search on Φ(E) = ½ Σ ‖tip(E) − target‖²."""

    def evaluate(E: float):
        res, jac = [], []
        for name, p in cases.items():
            tip, s = tip_and_sensitivity(E, p)
            res.append(tip - targets[name])
            jac.append(s)
        return np.concatenate(res), np.concatenate(jac)

    def errors(r):
        return {name: float(np.linalg.norm(r[3 * i:3 * i + 3])) for i, name in enumerate(cases)}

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
    return CalibrationResult(E, float(young0), it, converged, before, errors(r), history,
                             {k: np.asarray(v).tolist() for k, v in targets.items()})


def calibration_path(n_modules: int) -> Path:
    return CALIBRATION_DIR / f"reduced-{n_modules}module.yaml"


def load_calibration(n_modules: int, path: str | Path | None = None) -> dict[str, Any] | None:
    """The committed calibration for `n_modules` (or `path`); None when there is none."""
    p = Path(path) if path else calibration_path(n_modules)
    if not p.is_file():
        if path:
            raise UserError(f"{p}: no such calibration file")
        return None
    try:
        data = yaml.safe_load(p.read_text())
        float(data["young_kpa"])
    except (yaml.YAMLError, KeyError, TypeError, ValueError):
        raise UserError(f"{p}: not a softbot calibration file (needs young_kpa)") from None
    return data


def calibrated_young(n_modules: int, default: float = 100.0) -> tuple[float, str]:
    """(E kPa, source) for the controller's reduced model: the committed calibration if present."""
    data = load_calibration(n_modules)
    if data is None:
        return default, "default (no calibration file)"
    return float(data["young_kpa"]), str(calibration_path(n_modules).name)


def write_calibration(result: CalibrationResult, path: Path, settings: dict[str, Any]) -> None:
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
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
