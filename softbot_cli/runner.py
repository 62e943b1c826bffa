"""The experiment loop (paper Fig. 5; SPEC §6–§10): per control step
measurement → controller (open loop or PI) → QP on the reduced model's linearisation → reduced model
advanced to the new pressures → command to the plant → log, flushed.

The plant is vented and the log closed in `finally:` on normal end, Ctrl-C, SIGTERM and any fault.
"""

from __future__ import annotations

import datetime as _dt
import signal
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from . import __version__
from .calibrate import calibrated_young, calibration_mesh, load_calibration
from .config import to_dict
from .errors import RuntimeFault, UserError
from .experiments import ExperimentFile, Exp1Config, count_steps, experiment_to_dict, make_controller, targets
from .fem.system import MechanicsConfig
from .inverse import solve_pressures
from .logs import LogWriter, new_log_path
from .mesh import resolve_mesh
from .models import FULL_YOUNG_KPA
from .plants.base import Plant


@dataclass
class RunOptions:
    loop: str = "closed"
    trajectory: str | None = None
    laps: int | None = None
    seed: int = 0
    out: Path | None = None
    force: bool = False
    mesh: str | None = None  # the controller model's mesh (None: the mesh its calibration was made on)
    progress: bool = True
    log_dir: Path = Path("logs")
    command: list[str] = field(default_factory=lambda: list(sys.argv))


@dataclass
class RunSummary:
    log: str
    experiment: str
    loop: str
    plant: str
    steps: int
    seconds: float
    interrupted: bool
    fault: str | None
    trajectories: dict[str, dict[str, float]]
    unreachable_steps: int
    points: list[dict[str, Any]] | None = None


def controller_model(n_modules: int, mesh: str | None = None):
    """The controller's model (SPEC §6): reduced, linear material, calibrated E, nominal geometry,
    on the mesh the calibration was made on unless `mesh` says otherwise (E depends on the mesh)."""
    from .reduced.model import ReducedModel

    E, source = calibrated_young(n_modules, FULL_YOUNG_KPA)
    model = ReducedModel(resolve_mesh(n_modules, mesh or calibration_mesh(n_modules)), MechanicsConfig(material="linear", young_kpa=E))
    return model, source


class _Progress:
    """One status line on stderr, refreshed at most 4× per second."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled = total, enabled and sys.stderr is not None
        self.t0 = time.perf_counter()
        self.last = 0.0

    def update(self, k: int, traj: str, lap: int, err_med: float | None, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self.last < 0.25:
            return
        self.last = now
        rate = (k + 1) / max(now - self.t0, 1e-9)
        frac = (k + 1) / max(self.total, 1)
        bar = "#" * int(24 * frac)
        eta = (self.total - k - 1) / rate if rate > 0 else 0
        err = f"{err_med:5.2f} mm" if err_med is not None else "   -   "
        lap_s = "lead-in" if lap < 0 else f"lap {lap + 1}"
        sys.stderr.write(f"\r[{bar:<24}] {k + 1}/{self.total} {traj} {lap_s:<7} median err {err} "
                         f"{rate:6.1f} steps/s eta {eta:5.0f} s ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM stops a run like Ctrl-C (vent, close the log)."""
    def handler(signum, frame):  # noqa: ANN001
        raise KeyboardInterrupt
    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _protocol_as_run(exp: ExperimentFile, laps: int | None) -> dict[str, Any]:
    """The protocol as it runs: the --laps override replaces the file's laps / repetitions."""
    proto = experiment_to_dict(exp)["protocol"]
    if laps is not None:
        proto["repetitions" if isinstance(exp.protocol, Exp1Config) else "laps"] = laps
    return proto


def _xyz(t: float, step: int, p: np.ndarray) -> dict[str, Any]:
    return {"t": t, "step": step, "x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def summarize(errors: dict[str, list[float]], exp1: list[tuple[int, int, float]] | None):
    traj = {}
    for name, e in errors.items():
        if not e:
            continue
        a = np.asarray(e)
        traj[name] = {"median_mm": float(np.median(a)), "p25_mm": float(np.percentile(a, 25)),
                      "p75_mm": float(np.percentile(a, 75)), "max_mm": float(a.max()), "n": int(len(a))}
    points = None
    if exp1:
        by_point: dict[int, list[float]] = {}
        for _, j, e in exp1:
            by_point.setdefault(j, []).append(e)
        points = [{"point": j, "mean_mm": float(np.mean(v)), "max_mm": float(np.max(v)), "n": len(v)}
                  for j, v in sorted(by_point.items())]
        allv = np.array([e for _, _, e in exp1])
        traj["points"] = {"mean_mm": float(allv.mean()), "max_mm": float(allv.max()),
                          "median_mm": float(np.median(allv)), "n": int(len(allv))}
    return traj, points


def run_experiment(exp: ExperimentFile, plant: Plant, opts: RunOptions, model=None) -> RunSummary:
    """Run protocol `exp` on `plant`; returns the summary. Raises RuntimeFault on plant faults (after
    venting and closing the log); KeyboardInterrupt ends the run cleanly with interrupted=True."""
    proto = exp.protocol
    n_modules = proto.modules
    dt = proto.dt
    if model is None:
        model, young_source = controller_model(n_modules, opts.mesh)
    else:
        young_source = "given"
    controller = make_controller(exp.controller, dt, opts.loop)
    qp_settings = exp.controller.qp
    total = count_steps(exp, opts.trajectory, opts.laps)
    plant_desc = plant.describe()
    calib = load_calibration(n_modules) or {}
    meta = {
        "softbot_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": opts.command,
        "experiment": exp.experiment, "loop": opts.loop, "plant": plant_desc, "n_modules": n_modules,
        "seed": opts.seed, "dt": dt, "trajectory": opts.trajectory, "laps": opts.laps,
        "protocol": _protocol_as_run(exp, opts.laps),
        "controller": {"loop": opts.loop, "kp": list(exp.controller.gains.kp), "ki": list(exp.controller.gains.ki),
                       **to_dict(exp.controller)},
        "calibration": {"young_kpa": model.system.young_kpa, "source": young_source,
                        **{k: v for k, v in calib.items() if k in ("errors_after_mm", "settings", "created")}},
        "model": {"kind": "reduced", "material": model.config.material, "young_kpa": model.system.young_kpa,
                  "mesh": opts.mesh or "calibration", "nodes": model.mesh.n_nodes, "frames": len(model.frame_z)},
        "steps": total,
    }
    if opts.out is not None:
        path = Path(opts.out)
        if path.exists() and not opts.force:
            raise UserError(f"{path}: exists (use --force to overwrite)")
        path.parent.mkdir(parents=True, exist_ok=True)
    else:
        stem = f"{exp.experiment}-{opts.loop}-{plant_desc.get('kind', 'plant')}"
        if opts.trajectory:
            stem += f"-{opts.trajectory}"
        path = new_log_path(opts.log_dir, stem)
    writer = LogWriter(path, meta, force=opts.force)
    progress = _Progress(total, opts.progress)
    errors: dict[str, list[float]] = {}
    exp1_errors: list[tuple[int, int, float]] = []
    interrupted, fault = False, None
    lam = np.zeros(3 * n_modules)
    saturated = False
    unreachable_steps = 0
    k = -1
    t_start = time.perf_counter()
    try:
        with _sigterm_as_interrupt():
            meas = plant.start()
            model.reset()
            model.solve(lam)
            writer.write("/events", 0.0, {"t": 0.0, "step": 0, "event": "experiment_start",
                                          "experiment": exp.experiment, "loop": opts.loop})
            current, current_point = (None, None), (None, None)
            for tg in targets(exp, opts.trajectory, opts.laps):
                k = tg.step
                t = tg.t
                ts = time.perf_counter()
                if (tg.trajectory, tg.lap) != current:
                    if tg.trajectory != current[0]:
                        writer.write("/events", t, {"t": t, "step": k, "event": "trajectory_start",
                                                    "trajectory": tg.trajectory})
                    writer.write("/events", t, {"t": t, "step": k, "event": "lap_start", "trajectory": tg.trajectory,
                                                "lap": tg.lap})
                    current = (tg.trajectory, tg.lap)
                if isinstance(proto, Exp1Config) and (tg.lap, tg.index) != current_point:
                    writer.write("/events", t, {"t": t, "step": k, "event": "point_start", "point": tg.index,
                                                "lap": tg.lap, "desired": tg.desired.tolist()})
                    current_point = (tg.lap, tg.index)
                for ev in meas.events:
                    writer.write("/events", t, {"t": t, "step": k, **ev})
                y_u = controller.update(tg.desired, meas.tip, saturated)
                t_ctrl = time.perf_counter()
                lin = model.linearization()
                qp = solve_pressures(lin.tip, lin.W_ea, lin.W_aa, lam, y_u, qp_settings)
                t_qp = time.perf_counter()
                lam = qp.pressures
                saturated = qp.saturated
                sim = model.solve(lam)
                t_model = time.perf_counter()
                meas = plant.step(lam, dt)
                t_plant = time.perf_counter()
                t_log = t + dt  # the measurement is taken at the end of the period
                writer.write("/desired", t_log, {**_xyz(t_log, k, tg.desired), "trajectory": tg.trajectory,
                                                 "lap": tg.lap, "point": tg.index, "scored": tg.scored,
                                                 "phase": tg.phase, "hold_last": tg.hold_last})
                writer.write("/input", t_log, _xyz(t_log, k, y_u))
                writer.write("/simulated", t_log, _xyz(t_log, k, sim.tip))
                if sim.middle is not None:
                    writer.write("/simulated/middle", t_log, _xyz(t_log, k, sim.middle))
                if meas.tip is not None:
                    writer.write("/measured", t_log, _xyz(t_log, k, meas.tip))
                if meas.middle is not None:
                    writer.write("/measured/middle", t_log, _xyz(t_log, k, meas.middle))
                if meas.truth_tip is not None:
                    writer.write("/truth", t_log, _xyz(t_log, k, meas.truth_tip))
                if meas.truth_middle is not None:
                    writer.write("/truth/middle", t_log, _xyz(t_log, k, meas.truth_middle))
                writer.write("/pressure/command", t_log, {"t": t_log, "step": k, "kpa": lam.tolist()})
                writer.write("/pressure/applied", t_log, {"t": t_log, "step": k, "kpa": meas.applied_kpa.tolist()})
                if qp.unreachable:
                    unreachable_steps += 1
                    writer.write("/events", t_log, {"t": t_log, "step": k, "event": "unreachable",
                                                    "residual_mm": qp.bounded_residual_mm})
                writer.write("/solver", t_log, {
                    "t": t_log, "step": k, "newton_iterations": sim.iterations, "residual": sim.residual,
                    "qp_status": qp.status, "saturated": qp.saturated, "unreachable": qp.unreachable,
                    "predicted_residual_mm": qp.residual_mm,
                    **({"plant_newton_iterations": meas.solver["newton_iterations"]} if meas.solver else {}),
                    "step_ms": {"controller": 1e3 * (t_ctrl - ts), "qp": 1e3 * (t_qp - t_ctrl),
                                "model": 1e3 * (t_model - t_qp), "plant": 1e3 * (t_plant - t_model)}})
                writer.flush()
                if meas.tip is not None and tg.scored:
                    e = float(np.linalg.norm(meas.tip - tg.desired))
                    if isinstance(proto, Exp1Config):
                        exp1_errors.append((tg.lap, tg.index, e))
                    else:
                        errors.setdefault(tg.trajectory, []).append(e)
                med = errors.get(tg.trajectory)
                progress.update(k, tg.trajectory, tg.lap,
                                float(np.median(med)) if med else (float(np.mean([e for *_, e in exp1_errors]))
                                                                   if exp1_errors else None))
            progress.update(max(k, 0), current[0] or "", current[1] or 0, None, force=True)
    except KeyboardInterrupt:
        interrupted = True
        _safe_event(writer, k, {"event": "interrupted"})
    except RuntimeFault as e:
        fault = str(e)
        _safe_event(writer, k, {"event": "fault", "message": fault})
    finally:
        try:
            plant.close()
        finally:
            if not interrupted and fault is None:
                _safe_event(writer, k, {"event": "experiment_end"})
            writer.close()
            progress.close()
    traj, points = summarize(errors, exp1_errors)
    summary = RunSummary(str(path), exp.experiment, opts.loop, str(plant_desc.get("kind")), k + 1,
                         time.perf_counter() - t_start, interrupted, fault, traj, unreachable_steps, points)
    if fault is not None:
        vented = getattr(plant, "vent_confirmed", True)
        state = "pressures vented" if vented else "vent not confirmed by the plant"
        raise RuntimeFault(f"{fault} ({state}; log {path} closed)")
    return summary


def _safe_event(writer: LogWriter, k: int, msg: dict[str, Any]) -> None:
    try:
        t = max(k + 1, 0) * 0.1
        writer.write("/events", t, {"t": t, "step": max(k, 0), **msg})
        writer.flush()
    except Exception:  # the log is closed below anyway; never mask the original error
        pass
