"""A run of one experiment protocol on one plant: the log, the control loop, the stop.

`run_experiment` opens the log (its /meta says everything needed to reproduce the run), drives
`ControlLoop` over the protocol's targets, writes every step through `StepLog` and scores it. Every
stop — normal end, fault, Ctrl-C, SIGTERM, an unexpected exception — vents the plant, writes a
final vent record (`/pressure/command` at 0, `/pressure/applied` at 0 where the plant confirmed
the vent, an `/events` `vented` entry with `confirmed`) and, last, the reason (`experiment_end`,
`fault`, `interrupted` or `error`), then closes the log.
"""

from __future__ import annotations

import sys
import time
import traceback
from collections.abc import Callable
from contextlib import suppress
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from softbot_cli import __version__
from softbot_cli.calibration.setup import ModelSetup, controller_setup
from softbot_cli.calibration.store import DEFAULT_KINEMATICS
from softbot_cli.config import to_dict
from softbot_cli.errors import RuntimeFault, UserError
from softbot_cli.experiment.loop import ControlLoop
from softbot_cli.experiment.progress import ProgressLine
from softbot_cli.experiment.protocol import (
    Exp1Config,
    ExperimentFile,
    count_steps,
    experiment_to_dict,
    make_controller,
    targets,
)
from softbot_cli.experiment.reachability import check_trajectories, refuse_unreachable
from softbot_cli.experiment.scene import Scene
from softbot_cli.experiment.scoring import Scorer
from softbot_cli.experiment.steplog import StepLog, run_channels
from softbot_cli.experiment.timing import LoopTiming
from softbot_cli.logs.live import LiveServer
from softbot_cli.logs.mcap import LogWriter, new_log_path
from softbot_cli.plants.base import Measurement, Plant
from softbot_cli.robot.description import Design, resolve_design
from softbot_cli.signals import deferred, shielded, sigterm_as_interrupt

__all__ = ["RunOptions", "RunSummary", "controller_model", "drive_and_stop", "raise_on_failure", "run_experiment"]


@dataclass
class RunOptions:
    loop: str = "closed"
    trajectory: str | None = None
    laps: int | None = None
    seed: int = 0
    out: Path | None = None
    force: bool = False
    mesh: str | None = None  # the controller model's mesh (None: the mesh its calibration was made on)
    calibration: str | None = None  # the controller model's calibration file (None: the search path)
    controller_model: str | None = None  # hyper or plain (None: calibration/setup.py's default)
    reduced_kinematics: str = DEFAULT_KINEMATICS  # its cross-sections: rigid or deformable ("sections")
    progress: bool = True
    log_dir: Path = Path("logs")
    command: list[str] = field(default_factory=lambda: list(sys.argv))
    live_port: int | None = None  # stream the log live to Foxglove on this port (None: off; 0: any free port)
    live_host: str = "127.0.0.1"
    # the paths' reachability before the first command (experiment/reachability.py): "refuse" (a
    # UserError naming the first unreachable sample), "allow" (checked, reported, run anyway), "off"
    reachability: str = "off"
    # the input files the run read, as /meta records them (resources.file_record: absolute path
    # and SHA-256): "experiment" (the experiment file), "rig" (the rig file), "sweep" (the sweep
    # file of a sweep's run); {}: not known
    inputs: dict[str, Any] = field(default_factory=dict)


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
    timing: dict[str, Any] | None = None  # experiment/timing.py: control step, fixed-rate periods
    controller: str | None = None  # the closed loop's controller kind (ilc, pi); None in open loop
    calibration: dict[str, Any] | None = None  # the controller model's calibration (file, sha256, found, E)
    reachability: list[dict[str, Any]] | None = None  # per trajectory (experiment/reachability.py); None: unchecked
    correction: dict[str, Any] | None = None  # the ilc's parts of the correction (LearningController.usage)


def controller_model(
    n_modules: int,
    mesh: str | None = None,
    calibration: str | None = None,
    kind: str | None = None,
    kinematics: str = DEFAULT_KINEMATICS,
    robot: Design | None = None,
):
    """The controller's model (docs/design.md §10) and its setup (calibration/setup.py
    controller_setup): reduced (`kind` hyper or plain, None: the default; `kinematics` rigid or
    deformable sections), linear material, calibrated E, nominal geometry (the design `robot`'s;
    None: the paper's robot), on the mesh the calibration was made on unless `mesh` says otherwise."""
    setup = controller_setup(n_modules, mesh, calibration, kind, kinematics, robot=robot)
    return setup.build(), setup


def _protocol_as_run(exp: ExperimentFile, laps: int | None) -> dict[str, Any]:
    """The protocol as it runs: the --laps override replaces the file's laps / repetitions."""
    proto = experiment_to_dict(exp)["protocol"]
    if laps is not None:
        proto["repetitions" if isinstance(exp.protocol, Exp1Config) else "laps"] = laps
    return proto


def run_meta(
    exp: ExperimentFile, plant_desc: dict[str, Any], opts: RunOptions, model: Any, setup: ModelSetup | None, total: int
) -> dict[str, Any]:
    """The log's /meta: everything needed to reproduce the run."""
    if setup is not None:
        model_desc = setup.describe(model.mesh, model)
        calibration = setup.calibration.meta() if setup.calibration else {}
    else:
        model_desc = {"kind": "reduced", "young_kpa": model.system.young_kpa, "young_source": "given"}
        calibration = {"young_kpa": model.system.young_kpa, "source": "given"}
    return {
        "softbot_version": __version__,
        "command": opts.command,
        "experiment": exp.experiment,
        "experiment_file": opts.inputs.get("experiment"),
        "loop": opts.loop,
        "plant": plant_desc,
        "rig_file": opts.inputs.get("rig"),
        **({"sweep_file": opts.inputs["sweep"]} if "sweep" in opts.inputs else {}),  # a sweep's run
        "n_modules": exp.protocol.modules,
        "robot": resolve_design(exp.robot, exp.protocol.modules).meta(),
        "seed": opts.seed,
        "dt": exp.protocol.dt,
        "trajectory": opts.trajectory,
        "laps": opts.laps,
        "protocol": _protocol_as_run(exp, opts.laps),
        "controller": {
            "loop": opts.loop,
            "kp": list(exp.controller.gains.kp),
            "ki": list(exp.controller.gains.ki),
            **to_dict(exp.controller),
        },
        "calibration": calibration,
        "model": {
            **model_desc,
            "material": model.config.material,
            "nodes": model.mesh.n_nodes,
            "frames": len(model.frame_z),
        },
        "steps": total,
    }


def log_path(exp: ExperimentFile, opts: RunOptions, plant_desc: dict[str, Any]) -> Path:
    """`opts.out` (refused if it exists, unless --force), else a fresh name under `opts.log_dir`."""
    if opts.out is not None:
        path = Path(opts.out)
        if path.exists() and not opts.force:
            raise UserError(f"{path}: exists (use --force to overwrite)")
        path.parent.mkdir(parents=True, exist_ok=True)
        return path
    stem = f"{exp.experiment}-{opts.loop}-{plant_desc.get('kind', 'plant')}"
    if opts.trajectory:
        stem += f"-{opts.trajectory}"
    return new_log_path(opts.log_dir, stem)


@dataclass
class _Position:
    """Where the run is (for the stop records)."""

    step: int = -1
    t_end: float = 0.0  # end of the last period started
    done: int = 0  # steps completed and logged (an interrupted step is not one)


def _drive(
    exp: ExperimentFile,
    plant: Plant,
    opts: RunOptions,
    loop: ControlLoop,
    log: StepLog,
    scorer: Scorer,
    progress: ProgressLine,
    pos: _Position,
    timing: LoopTiming,
) -> None:
    """The protocol's targets, one control step each."""
    dt = exp.protocol.dt
    loop.start()  # the model's first solve (and any compilation) before the plant runs in wall time
    meas: Measurement = plant.start()
    log.event(0.0, 0, "experiment_start", experiment=exp.experiment, loop=opts.loop)
    current: tuple[Any, Any] = (None, None)
    current_point: tuple[Any, Any] = (None, None)
    for tg in targets(exp, opts.trajectory, opts.laps):
        pos.step, pos.t_end = tg.step, tg.t + dt
        if (tg.trajectory, tg.lap) != current:
            if tg.trajectory != current[0]:
                log.event(tg.t, tg.step, "trajectory_start", trajectory=tg.trajectory)
            log.event(tg.t, tg.step, "lap_start", trajectory=tg.trajectory, lap=tg.lap)
            current = (tg.trajectory, tg.lap)
        if scorer.points and (tg.lap, tg.index) != current_point:
            log.event(tg.t, tg.step, "point_start", point=tg.index, lap=tg.lap, desired=tg.desired.tolist())
            current_point = (tg.lap, tg.index)
        for ev in meas.events:
            log.writer.write("/events", tg.t, {"t": tg.t, "step": tg.step, **ev})
        rec, meas = loop.step(tg, meas, plant, dt)
        with deferred():  # a signal waits until the step is logged whole and counted
            log.write(rec)
            pos.done += 1
            scorer.add(tg, rec.measured)
        timing.add(rec.solver)
        progress.update(tg.step, tg.trajectory, tg.lap, scorer.running(tg.trajectory))
    last = scorer.running(current[0]) if current[0] else None  # the final line keeps the last error
    progress.update(max(pos.step, 0), current[0] or "", current[1] or 0, last, force=True)


def _stop(plant: Plant, log: StepLog, n_pairs: int, pos: _Position, reason: str, message: str | None) -> bool:
    """Vent, then the vent record and the reason as the log's last events; never raises.
    Returns whether the plant confirmed the vent."""
    confirmed = False
    try:
        plant.close()
        confirmed = getattr(plant, "vent_confirmed", True) is True
    except Exception:  # close() must not raise; if it does, the vent is not confirmed
        confirmed = False
    step = max(pos.step, 0)
    with suppress(Exception):  # a log that cannot be written any more must not mask the reason
        log.vent(pos.t_end, step, n_pairs, confirmed)
        log.event(pos.t_end, step, reason, **({"message": message} if message else {}))
        log.writer.flush()
    log.writer.close()
    return confirmed


def run_experiment(
    exp: ExperimentFile, plant: Plant, opts: RunOptions, model: Any = None, setup: ModelSetup | None = None
) -> RunSummary:
    """Run protocol `exp` on `plant`; returns the summary. The controller's model is `model` (built
    from `setup`, which /meta then records; a model without one is recorded as given), else the one
    `opts` resolves. A plant fault raises RuntimeFault, an unexpected exception RuntimeFault naming
    a traceback file next to the log (both after venting and closing the log); Ctrl-C / SIGTERM end
    the run cleanly with interrupted=True."""
    proto = exp.protocol
    if model is None:
        robot = None if exp.robot is None else resolve_design(exp.robot, proto.modules)
        model, setup = controller_model(
            proto.modules, opts.mesh, opts.calibration, opts.controller_model, opts.reduced_kinematics, robot
        )
    n_pairs = model.mesh.n_pairs
    loop = ControlLoop(make_controller(exp.controller, proto.dt, opts.loop), model, exp.controller.qp, n_pairs)
    total = count_steps(exp, opts.trajectory, opts.laps)
    reach = None
    if opts.reachability != "off":
        reach = [asdict(r) for r in check_trajectories(exp, model, opts.trajectory, opts.laps)]
        refuse_unreachable(reach, opts.reachability == "refuse")
    plant_desc = plant.describe()
    path = log_path(exp, opts, plant_desc)
    scene = Scene.for_run(exp, plant_desc, model)
    live = _start_live(opts, run_channels(scene))
    meta = run_meta(exp, plant_desc, opts, model, setup, total)
    if reach:
        meta["reachability"] = reach
    try:
        writer = LogWriter(path, meta, force=opts.force, tap=live)
    except BaseException:
        _stop_live(live)
        raise
    log = StepLog(writer, scene)
    scorer = Scorer(points=isinstance(proto, Exp1Config))
    progress = ProgressLine(total, opts.progress)
    pos = _Position()
    timing = LoopTiming()
    t_start = time.perf_counter()
    reason, message, confirmed = drive_and_stop(
        lambda: _drive(exp, plant, opts, loop, log, scorer, progress, pos, timing), plant, log, n_pairs, pos, path
    )
    progress.close()
    _stop_live(live)
    traj, points = scorer.summary()
    summary = RunSummary(
        str(path),
        exp.experiment,
        opts.loop,
        str(plant_desc.get("kind")),
        pos.done,
        time.perf_counter() - t_start,
        reason == "interrupted",
        message if reason == "fault" else None,
        traj,
        loop.unreachable_steps,
        points,
        timing.summary(),
        exp.controller.kind if opts.loop == "closed" else None,
        setup.calibration.summary() if setup is not None and setup.calibration is not None else None,
        reach,
        loop.controller.usage() if hasattr(loop.controller, "usage") else None,
    )
    raise_on_failure(reason, message, confirmed, path)
    return summary


def drive_and_stop(
    drive: Callable[[], None], plant: Plant, log: StepLog, n_pairs: int, pos: _Position, path: Path
) -> tuple[str, str | None, bool]:
    """Run `drive` (SIGTERM raised as an interrupt); however it ends, stop through `_stop`.
    Returns (reason, message, vent confirmed); an unexpected exception leaves a traceback file."""
    reason, message = "experiment_end", None
    try:
        with sigterm_as_interrupt():
            drive()
    except KeyboardInterrupt:
        reason = "interrupted"
    except RuntimeFault as e:
        reason, message = "fault", str(e)
    except Exception as e:  # a bug or an unforeseen input: logged as such, never as a normal end
        reason, message = "error", f"{type(e).__name__}: {' '.join(str(e).split())}"
        _write_traceback(path)
    finally:
        with shielded():  # a second Ctrl-C / SIGTERM cannot cut the vent and the log's close short
            confirmed = _stop(plant, log, n_pairs, pos, reason, message)
    return reason, message, confirmed


def raise_on_failure(reason: str, message: str | None, confirmed: bool, path: Path, what: str = "") -> None:
    """RuntimeFault for a run stopped by a fault or an error, naming the vent state and the log."""
    state = "pressures vented" if confirmed else "vent not confirmed by the plant"
    if reason == "fault":
        raise RuntimeFault(f"{what}{message} ({state}; log {path} closed)")
    if reason == "error":
        raise RuntimeFault(
            f"{what}unexpected error: {message} ({state}; log {path} closed; traceback in {_traceback_path(path)})"
        )


def _start_live(opts: RunOptions, channels: list[tuple[str, str, bytes]]) -> LiveServer | None:
    """The live view's server (softbot_cli/logs/live.py) with the run's channels, or None without --live."""
    if opts.live_port is None:
        return None
    live = LiveServer(opts.live_host, opts.live_port, channels=channels)
    sys.stderr.write(f"softbot: live view on {live.url} (Foxglove: Open connection, Foxglove WebSocket)\n")
    return live


def _stop_live(live: LiveServer | None) -> None:
    if live is not None:
        live.close()


def _traceback_path(log: Path) -> Path:
    return log.with_name(log.name + ".traceback.txt")


def _write_traceback(log: Path) -> None:
    with suppress(OSError):
        _traceback_path(log).write_text(traceback.format_exc())
