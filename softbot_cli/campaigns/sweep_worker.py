"""The sweep's worker: one run, a pure function of its RunSpec (`execute_run`), returning a plain
result dict and never raising; the same function runs in the local pool's processes and as a Ray
task (campaigns/sweep_backends.py)."""

from __future__ import annotations

import socket
import tempfile
import time
from pathlib import Path
from typing import Any

from softbot_cli.campaigns.sweep_runs import RunSpec
from softbot_cli.config import from_dict
from softbot_cli.errors import SoftbotError

ERROR_CHARS = 500  # error messages in the index are one line of at most this many characters

# controller models of this worker process and their setups (the models are reset every run)
_MODELS: dict[tuple[int, str, float, str | None, str], tuple[Any, Any]] = {}


def _controller_model(spec: RunSpec, n_modules: int) -> tuple[Any, Any]:
    """(model, setup): `softbot run`'s controller model (calibration/setup.py controller_setup) of
    the spec's kind and mesh, with the spec's E when this process reads another calibration; built
    once per process and kept."""
    key = (n_modules, spec.mesh, spec.young_kpa, spec.controller_model, spec.reduced_kinematics)
    if key not in _MODELS:
        from softbot_cli.calibration.setup import controller_setup

        setup = controller_setup(
            n_modules, spec.mesh, None, spec.controller_model, spec.reduced_kinematics, young_kpa=spec.young_kpa
        )
        _MODELS[key] = (setup.build(), setup)
    return _MODELS[key]


def prepare_design(spec: RunSpec, folder: Path | None = None) -> tuple[str, str]:
    """(robot file, calibration file) of a design sweep's point: the description written (where
    the spec says, or in `folder` when the run ships its log), and calibrated against its full FEM
    on the spec's mesh when its calibration does not exist yet (written atomically: runs of the
    same point may make it at once)."""
    import yaml

    from softbot_cli.calibration.fit import calibrate_against_full, write_calibration
    from softbot_cli.campaigns.sweep_index import atomic_write
    from softbot_cli.robot.description import load_design

    assert spec.robot is not None and spec.calibration is not None
    robot = Path(spec.robot_file) if folder is None else folder / Path(spec.robot_file).name
    cal = Path(spec.calibration) if folder is None else folder / Path(spec.calibration).name
    text = yaml.safe_dump(spec.robot, sort_keys=False)
    if not robot.is_file() or robot.read_text() != text:
        robot.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(robot, text)
    if not cal.is_file():
        design = load_design(robot)
        young0 = design.spec.material.young_kpa
        result, settings = calibrate_against_full(
            design.geometry.n_modules, spec.mesh, None, young0, 1e-6, None, spec.reduced_kinematics, design
        )
        cal.parent.mkdir(parents=True, exist_ok=True)
        write_calibration(result, cal, settings, force=True)
    return str(robot), str(cal)


def _design_model(spec: RunSpec, exp: Any, calibration: str | None) -> tuple[Any, Any]:
    """The controller model of a run on a robot design (as run_experiment builds it)."""
    from softbot_cli.experiment.runner import controller_model
    from softbot_cli.robot.description import resolve_design

    robot = resolve_design(exp.robot, exp.protocol.modules)
    return controller_model(
        exp.protocol.modules, spec.mesh, calibration, spec.controller_model, spec.reduced_kinematics, robot=robot
    )


def reach(model: Any, exp: Any, trajectory: str | None, rays: int = 8) -> dict[str, Any]:
    """The controller model's reach as `softbot workspace` maps it: the tip's height on the axis
    with no pressure and with every actuator at p_max, and at the height of the run's trajectory
    (its first, for Exp 1 the first point's) the outer radius reached in `rays` directions."""
    import math

    from softbot_cli.experiment.protocol import TrajectoryExperimentConfig, select_trajectories
    from softbot_cli.experiment.reachability import axis_range, workspace_slice

    qp, n = exp.controller.qp, model.mesh.n_pairs
    low, high = axis_range(model, qp, n)
    proto = exp.protocol
    if isinstance(proto, TrajectoryExperimentConfig):
        z = float(proto.samples(select_trajectories(exp, trajectory)[0]).points[0][2])
    else:
        z = float(proto.points[0][2])
    outer = [r for r in workspace_slice(model, z, qp, n, rays=rays).r_outer_mm if not math.isnan(r)]
    model.reset()
    return {
        "axis_low_mm": low,
        "axis_high_mm": high,
        "z_mm": z,
        "r_outer_min_mm": min(outer) if outer else 0.0,
        "r_outer_max_mm": max(outer) if outer else 0.0,
        "directions": len(outer),
    }


def one_line(text: str) -> str:
    """`text` on one line of at most ERROR_CHARS characters."""
    s = " ".join(str(text).split())
    return s if len(s) <= ERROR_CHARS else s[: ERROR_CHARS - 1] + "…"


def failed_result(spec: RunSpec, error: str, status: str = "failed") -> dict[str, Any]:
    """The result of a run that produced nothing (worker lost, cancelled)."""
    return {
        "id": spec.id,
        "status": status,
        "error": one_line(error),
        "errors": {},
        "steps": 0,
        "unreachable_steps": 0,
        "seconds": None,
        "host": None,
    }


def execute_run(spec: RunSpec) -> dict[str, Any]:
    """Run `spec`; return {id, status, error, errors (per trajectory), steps, unreachable_steps,
    seconds, host[, log_bytes]}. Never raises: a bad value, a solver failure or a plant fault is
    status 'failed' with its message, Ctrl-C / SIGTERM 'interrupted'."""
    t0 = time.perf_counter()
    result: dict[str, Any] = {
        "id": spec.id,
        "status": "failed",
        "error": None,
        "errors": {},
        "steps": 0,
        "unreachable_steps": 0,
        "seconds": None,
        "host": socket.gethostname(),
    }
    tmp: tempfile.TemporaryDirectory[str] | None = None
    log = Path(spec.log)
    try:
        from softbot_cli.experiment.protocol import experiment_from_dict
        from softbot_cli.experiment.runner import RunOptions, run_experiment
        from softbot_cli.plants.simulated import SimulatedPlant, VirtualRigConfig

        if spec.ship_log:
            tmp = tempfile.TemporaryDirectory(prefix="softbot-sweep-")
            log = Path(tmp.name) / log.name
        calibration = spec.calibration
        experiment = spec.experiment
        if spec.robot is not None:  # a design sweep's point: its file and its calibration first
            folder = None if tmp is None else Path(tmp.name)
            robot_file, calibration = prepare_design(spec, folder)
            experiment = {**experiment, "robot": robot_file}
        exp = experiment_from_dict(experiment, spec.id)
        rig = from_dict(VirtualRigConfig, spec.plant, spec.id, prefix="plant")
        n_modules = exp.protocol.modules
        plant = SimulatedPlant(
            spec.plant_kind,  # type: ignore[arg-type]
            n_modules,
            spec.seed,
            rig,
            calibration=calibration if spec.robot is not None else None,
            robot=exp.robot,
        )
        # a robot design's run builds its own controller model (runner.controller_model, the design's calibration)
        shared = not spec.standalone and exp.robot is None
        model, setup = _controller_model(spec, n_modules) if shared else (None, None)
        if spec.reach and model is None:
            model, setup = _design_model(spec, exp, calibration)
        opts = RunOptions(
            loop=spec.loop or exp.controller.loop,
            trajectory=spec.trajectory,
            laps=spec.laps,
            seed=spec.seed,
            out=log,
            force=spec.force,
            mesh=spec.mesh,
            calibration=calibration,
            controller_model=spec.controller_model,
            reduced_kinematics=spec.reduced_kinematics,
            progress=False,
            command=list(spec.command),
            inputs=dict(spec.inputs),
        )
        summary = run_experiment(exp, plant, opts, model=model, setup=setup)
        result.update(
            status="interrupted" if summary.interrupted else "ok",
            errors=summary.trajectories,
            steps=summary.steps,
            unreachable_steps=summary.unreachable_steps,
            error="interrupted" if summary.interrupted else None,
        )
        if spec.reach and not summary.interrupted:
            result["reach"] = reach(model, exp, spec.trajectory)
    except KeyboardInterrupt:
        result.update(status="interrupted", error="interrupted")
    except SoftbotError as e:
        result["error"] = one_line(str(e) or type(e).__name__)
    except Exception as e:  # a bug or a numerical failure in one run must not stop the sweep
        result["error"] = one_line(f"{type(e).__name__}: {e}")
    finally:
        result["seconds"] = time.perf_counter() - t0
        if tmp is not None:
            if log.is_file():
                result["log_bytes"] = log.read_bytes()
            tmp.cleanup()
    return result
