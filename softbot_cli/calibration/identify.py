"""Identification of the controller's model from an identification run's log
(docs/identification.md).

The data are the holds' samples of the log (calibration/identification_log.py), which reads only
what the plant shows anyone: commands, applied pressures, tracker positions.

Statics: the reduced model (docs/design.md §7) at Young's modulus E, with a gain g_k on each pair's
pressure, in a base mounted with rotation R(a) (two angles) and offset o, predicts each hold's
tracker positions y = R tip(E, g∘p, ĝ = Rᵀe_z) + o. The parameters
x = [ln E, g_1 … g_n, a_x, a_y, o_x, o_y, o_z] are fitted to the holds' mean positions by
scipy.optimize.least_squares (trust-region reflective, soft-L1 loss: a hold far off counts less),
once with the corotational linear and once with the Neo-Hookean material; the better one is kept
and both residuals are reported. The Jacobian is analytic: ∂tip/∂p from the model's
linearisation (W_ea), ∂tip/∂E and ∂tip/∂ĝ by implicit differentiation of the reduced equilibrium
(ReducedModel.load_sensitivities), ∂R/∂a by central differences of the rotation.

Actuator dynamics: a first-order lag and a dead time per channel (calibration/actuators.py).
"""

from __future__ import annotations

import datetime as _dt
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from softbot_cli import __version__
from softbot_cli.calibration.actuators import LagFit, fit_lag
from softbot_cli.calibration.fit import remember, solve_warm
from softbot_cli.calibration.identification_log import HoldSample, IdentificationData
from softbot_cli.calibration.mounting import EXPERIMENT_GRAVITY, Mounting, rotation_matrix
from softbot_cli.calibration.uncertainty import correlations, covariance, propagate
from softbot_cli.errors import UserError

if TYPE_CHECKING:
    from softbot_cli.robot.description import Design

MATERIALS: tuple[Literal["linear", "neohookean"], ...] = ("linear", "neohookean")
ROBUST_SCALE_MM = 1.0  # soft-L1 loss: residuals below this count quadratically


# --------------------------------------------------------------------------------------------
# statics
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StaticParams:
    young_kpa: float
    gains: NDArray[np.float64]
    rotation_rad: NDArray[np.float64]  # (2,)
    offset_mm: NDArray[np.float64]  # (3,)

    def pack(self) -> NDArray[np.float64]:
        return np.concatenate([[np.log(self.young_kpa)], self.gains, self.rotation_rad, self.offset_mm])

    @staticmethod
    def unpack(x: NDArray[np.float64], n_pairs: int) -> StaticParams:
        return StaticParams(float(np.exp(x[0])), x[1 : 1 + n_pairs], x[1 + n_pairs : 3 + n_pairs], x[3 + n_pairs :])

    def mounting(self) -> Mounting:
        a = np.rad2deg(self.rotation_rad)
        return Mounting(
            (float(a[0]), float(a[1])), (float(self.offset_mm[0]), float(self.offset_mm[1]), float(self.offset_mm[2]))
        )


def _rotation_derivatives(a: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    h = 1e-6
    return [(rotation_matrix(a + h * e) - rotation_matrix(a - h * e)) / (2 * h) for e in np.eye(2)]


@dataclass(frozen=True)
class _MountingDerivatives:
    R: NDArray[np.float64]
    dR: list[NDArray[np.float64]]  # ∂R/∂a_x, ∂R/∂a_y

    def rows(self, prm: StaticParams, kpa, y_r, W, dE, dG) -> NDArray[np.float64]:
        """∂y/∂x (3, len x) of one effector y = R y_r + o: y_r its robot-frame position, W = ∂y_r/∂p,
        dE = ∂y_r/∂E, dG = ∂y_r/∂ĝ."""
        n = len(prm.gains)
        J = np.zeros((3, 6 + n))
        J[:, 0] = self.R @ dE * prm.young_kpa  # x[0] = ln E
        J[:, 1 : 1 + n] = self.R @ W * kpa[None, :]  # the gains scale the pressures
        for i, dRi in enumerate(self.dR):  # the rotation moves the point and turns gravity
            J[:, 1 + n + i] = dRi @ y_r + self.R @ (dG @ (dRi.T @ EXPERIMENT_GRAVITY))
        J[:, 3 + n :] = np.eye(3)
        return J


class HoldPredictor:
    """The reduced model's predictions of every hold's tracker positions as a function of x, with
    their Jacobian; each hold warm-starts from its own last equilibrium."""

    def __init__(self, model: Any, holds: list[HoldSample], use_middle: bool):
        self.model, self.holds, self.use_middle = model, holds, use_middle
        model.extrapolate = False  # the holds are not a path: no extrapolation between them
        model.predictor = False
        self.n_pairs = len(holds[0].kpa)
        self.states: dict[int, Any] = {}

    def predict(self, x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(y, ∂y/∂x): the positions of all holds (tip, and middle on two modules) in the experiment frame."""
        prm = StaticParams.unpack(x, self.n_pairs)
        R = rotation_matrix(prm.rotation_rad)
        self.model.set_young(prm.young_kpa)
        self.model.set_gravity_direction(R.T @ EXPERIMENT_GRAVITY)
        frame = _MountingDerivatives(R, _rotation_derivatives(prm.rotation_rad))
        ys, jacs = [], []
        for h in self.holds:
            res = solve_warm(self.model, self.states, h.index, prm.gains * h.kpa)
            lin = self.model.linearization()
            sens = self.model.load_sensitivities()
            remember(self.model, self.states, h.index)
            outputs: list[tuple[str, Any, Any]] = [("tip", res.tip, lin.W_ea)]
            if self.use_middle:
                outputs.append(("middle", res.middle, lin.W_ea_middle))
            for key, y_r, W in outputs:
                ys.append(R @ y_r + prm.offset_mm)
                jacs.append(frame.rows(prm, h.kpa, y_r, W, *sens[key]))
        return np.concatenate(ys), np.concatenate(jacs)

    def observed(self) -> NDArray[np.float64]:
        rows = []
        for h in self.holds:
            rows.append(h.tip)
            if self.use_middle:
                assert h.middle is not None
                rows.append(h.middle)
        return np.concatenate(rows)


@dataclass
class StaticFit:
    material: str
    params: StaticParams
    x: NDArray[np.float64]
    residual: NDArray[np.float64]  # model − measured, (holds · rows,)
    jacobian: NDArray[np.float64]
    cost: float  # the robust objective at the solution
    evaluations: int
    status: str

    @property
    def rms_mm(self) -> float:
        return float(np.sqrt(np.mean(self.residual.reshape(-1, 3) ** 2) * 3))  # rms of the 3D distance


def fit_statics(
    make_model: Callable[[str, float], Any],
    holds: list[HoldSample],
    material: str,
    young0: float,
    use_middle: bool,
    progress: Callable[[str], None] | None = None,
) -> StaticFit:
    """Fit x for one material from E = young0, unit gains, no rotation, no offset."""
    pred = HoldPredictor(make_model(material, young0), holds, use_middle)
    n = pred.n_pairs
    x0 = StaticParams(young0, np.ones(n), np.zeros(2), np.zeros(3)).pack()
    target = pred.observed()
    cache: dict[bytes, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
    best = [np.inf]

    def evaluate(x: NDArray[np.float64]):
        key = np.asarray(x).tobytes()
        if key not in cache:
            cache.clear()
            y, J = pred.predict(np.asarray(x))
            cache[key] = (y - target, J)
            rms = float(np.sqrt(np.mean(((y - target).reshape(-1, 3) ** 2).sum(axis=1))))
            if progress and rms < best[0]:
                progress(f"{material}: E = {np.exp(x[0]):.3f} kPa, rms residual {rms:.4f} mm")
            best[0] = min(best[0], rms)
        return cache[key]

    lo = np.concatenate([[np.log(young0 / 20)], np.full(n, 0.2), np.full(2, -0.3), np.full(3, -30.0)])
    hi = np.concatenate([[np.log(young0 * 20)], np.full(n, 5.0), np.full(2, 0.3), np.full(3, 30.0)])
    sol = least_squares(
        lambda x: evaluate(x)[0],
        x0,
        jac=lambda x: evaluate(x)[1],
        bounds=(lo, hi),
        method="trf",
        loss="soft_l1",
        f_scale=ROBUST_SCALE_MM,
        x_scale="jac",
        xtol=1e-10,
        ftol=1e-12,
        gtol=1e-10,
        max_nfev=100,
    )
    r, J = evaluate(sol.x)
    return StaticFit(material, StaticParams.unpack(sol.x, n), sol.x, r, J, float(sol.cost), int(sol.nfev), sol.message)


def fit_materials(
    make_model: Callable[[str, float], Any],
    holds: list[HoldSample],
    young0: float,
    use_middle: bool,
    progress: Callable[[str], None] | None = None,
) -> dict[str, StaticFit]:
    """`fit_statics` for each of `MATERIALS`: independent fits, run at once in worker processes
    where there are the cores (so `make_model` and `progress` must pickle, e.g. `ModelFactory`)."""
    if _cores() < 2:
        return {m: fit_statics(make_model, holds, m, young0, use_middle, progress) for m in MATERIALS}
    with ProcessPoolExecutor(len(MATERIALS), mp_context=multiprocessing.get_context("spawn")) as pool:
        jobs = {m: pool.submit(fit_statics, make_model, holds, m, young0, use_middle, progress) for m in MATERIALS}
        return {m: job.result() for m, job in jobs.items()}


def _cores() -> int:
    """The cores this process may run on (a CPU affinity mask counts, as under taskset)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@dataclass(frozen=True)
class ModelFactory:
    """The controller's reduced model on `mesh` for a material and E, with a design's other
    mechanics (`mechanics`); a value, so a worker process can build its own."""

    mesh: Any
    mechanics: dict[str, Any] = field(default_factory=dict)

    def __call__(self, material: str, young_kpa: float) -> Any:
        from softbot_cli.models.reduced.model import ReducedModel
        from softbot_cli.models.system import MechanicsConfig

        return ReducedModel(self.mesh, MechanicsConfig(material=material, young_kpa=young_kpa, **self.mechanics))  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# what the data determine
# --------------------------------------------------------------------------------------------


def determined_parameters(fit: StaticFit) -> dict[str, Any]:
    """The statics in the form the data determine, with standard errors and correlations:
    E/ḡ (the modulus the pressures see), the gains relative to their mean, the mounting, and E
    itself (set apart from ḡ only by gravity: weakly)."""
    n = len(fit.params.gains)
    names = (
        ["young_over_mean_gain_kpa"]
        + [f"gain_ratio[{k}]" for k in range(n)]
        + ["rotation_deg[x]", "rotation_deg[y]", "offset_mm[x]", "offset_mm[y]", "offset_mm[z]", "young_kpa"]
    )

    def h(x: NDArray[np.float64]) -> NDArray[np.float64]:
        E, g = np.exp(x[0]), x[1 : 1 + n]
        return np.concatenate([[E / g.mean()], g / g.mean(), np.rad2deg(x[1 + n : 3 + n]), x[3 + n :], [E]])

    cov_x = covariance(fit.jacobian, fit.residual)
    values, cov = propagate(h, fit.x, cov_x)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    corr = correlations(cov)
    return {
        "values": {k: float(v) for k, v in zip(names, values)},
        "std": {k: float(s) for k, s in zip(names, std)},
        "correlations": {"names": names, "matrix": np.round(corr, 4).tolist()},
        "correlation_young_mean_gain": float(_young_gain_correlation(cov_x, n)),
    }


def _young_gain_correlation(cov_x: NDArray[np.float64], n: int) -> float:
    """corr(ln E, mean gain): near 1 when the data see only their ratio."""
    a = np.zeros(len(cov_x))
    a[1 : 1 + n] = 1.0 / n
    e = np.zeros(len(cov_x))
    e[0] = 1.0
    ve, va, c = e @ cov_x @ e, a @ cov_x @ a, e @ cov_x @ a
    return float(c / np.sqrt(ve * va)) if ve > 0 and va > 0 else 0.0


# --------------------------------------------------------------------------------------------
# the whole identification
# --------------------------------------------------------------------------------------------


@dataclass
class IdentificationResult:
    data: IdentificationData
    fits: dict[str, StaticFit]
    chosen: StaticFit
    determined: dict[str, Any]
    actuators: list[LagFit]
    model_settings: dict[str, Any]
    created: str = field(default_factory=lambda: _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"))

    def hold_residuals(self) -> list[dict[str, Any]]:
        rows = self.chosen.residual.reshape(len(self.data.holds), -1, 3)
        out = []
        for h, r in zip(self.data.holds, rows):
            d = {"hold": h.index, "kind": h.kind, "kpa": np.round(h.kpa, 3).tolist(), "samples": h.n}
            d["tip_mm"] = round(float(np.linalg.norm(r[0])), 4)
            if len(r) > 1:
                d["middle_mm"] = round(float(np.linalg.norm(r[1])), 4)
            out.append(d)
        return out


def identify(
    data: IdentificationData,
    make_model: Callable[[str, float], Any],
    young0: float,
    model_settings: dict[str, Any],
    progress: Callable[[str], None] | None = None,
) -> IdentificationResult:
    """Fit the statics with both materials (keeping the better) and the actuator dynamics."""
    if len(data.holds) < 4:
        raise UserError(f"{data.path}: {len(data.holds)} holds with tracker samples; the fit needs at least 4")
    use_middle = data.n_modules == 2 and all(h.middle is not None for h in data.holds)
    fits = fit_materials(make_model, data.holds, young0, use_middle, progress)
    chosen = min(fits.values(), key=lambda f: f.cost)
    actuators = [fit_lag(data.command[:, k], data.applied[:, k], data.dt) for k in range(data.command.shape[1])]
    return IdentificationResult(data, fits, chosen, determined_parameters(chosen), actuators, model_settings)


def identify_log(
    data: IdentificationData,
    mesh: str,
    young0: float,
    progress: Callable[[str], None] | None = None,
    robot: Design | None = None,
) -> IdentificationResult:
    """`identify` with the controller's reduced model on `mesh`, starting from E = young0;
    `robot`: a robot design (None: the paper's robot), its geometry, silicone and fibers."""
    from softbot_cli.calibration.store import robot_record
    from softbot_cli.mesh.resolve import resolve_mesh

    design = None if robot is None or robot.is_paper else robot
    m = resolve_mesh(data.n_modules, mesh, None if design is None else design.geometry)
    own = {} if design is None else {k: v for k, v in design.mechanics().items() if k not in ("young_kpa", "material")}
    make_model = ModelFactory(m, own)

    settings = {
        "against": str(data.path),
        "modules": data.n_modules,
        **({} if design is None else robot_record(design, m.n_pairs)),
        "mesh": mesh,
        "nodes": m.n_nodes,
        "tetrahedra": int(len(m.tets)),
        "frames": len(m.geometry.frame_z()),
        "initial_young_kpa": young0,
        "holds": len(data.holds),
        "fitted": ["young_kpa", "pair_gains", "mounting.rotation_deg", "mounting.offset_mm", "material", "actuators"],
        "solver": f"scipy.optimize.least_squares (trf, soft_l1 loss, f_scale {ROBUST_SCALE_MM} mm)",
        "gradients": "analytic: W_ea for the gains, implicit differentiation for E and gravity, "
        "central differences for the rotation matrix",
    }
    return identify(data, make_model, young0, settings, progress)


# --------------------------------------------------------------------------------------------
# its calibration file
# --------------------------------------------------------------------------------------------


def identification_document(result: IdentificationResult, command: list[str]) -> dict[str, Any]:
    """The calibration file of an identification: the controller model's fields, what the data
    determine (with standard errors and correlations), the residuals, the actuator dynamics and the
    provenance."""
    fit, data = result.chosen, result.data
    prm = fit.params
    mount = prm.mounting()
    r3 = fit.residual.reshape(-1, 3)
    det = result.determined
    acts = result.actuators
    return {
        "young_kpa": round(prm.young_kpa, 6),
        "material": fit.material,
        "pair_gains": [round(float(g), 6) for g in prm.gains],
        "mounting": {
            "rotation_deg": [round(a, 6) for a in mount.rotation_deg],
            "offset_mm": [round(o, 6) for o in mount.offset_mm],
        },
        "errors_after_mm": {f"hold {h['hold']}": h["tip_mm"] for h in result.hold_residuals()},
        "identification": {
            "determined": {k: {"value": _r(v), "std": _r(det["std"][k])} for k, v in det["values"].items()},
            "correlations": det["correlations"],
            "correlation_young_mean_gain": _r(det["correlation_young_mean_gain"]),
            "residual_rms_mm": _r(fit.rms_mm),
            "residual_max_mm": _r(float(np.linalg.norm(r3, axis=1).max())),
            "sample_scatter_mm": _r(data.sample_scatter_mm()),
            "materials": {
                m: {
                    "residual_rms_mm": _r(f.rms_mm),
                    "residual_max_mm": _r(float(np.linalg.norm(f.residual.reshape(-1, 3), axis=1).max())),
                    "robust_cost": _r(f.cost),
                    "young_kpa": _r(f.params.young_kpa),
                    "evaluations": f.evaluations,
                }
                for m, f in result.fits.items()
            },
            "holds": result.hold_residuals(),
            "skipped": data.skipped,
        },
        "actuators": {
            "model": "first-order lag with dead time, per channel",
            "tau_s": [_r(a.tau_s) for a in acts],
            "tau_std_s": [_r(a.tau_std_s) for a in acts],
            "dead_time_s": [_r(a.dead_time_s) for a in acts],
            "dead_time_std_s": [_r(a.dead_time_std_s) for a in acts],
            "residual_rms_kpa": [_r(a.residual_rms_kpa) for a in acts],
        },
        "provenance": {
            "log": str(data.path),
            "sha256": data.sha256,
            "created": result.created,
            "command": list(command),
            "softbot": __version__,
        },
        "settings": result.model_settings,
        "software": {"softbot": __version__},
        "created": result.created,
    }


def _r(v: float) -> float:
    return float(f"{v:.8g}")
