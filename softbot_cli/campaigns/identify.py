"""The identification workflow (`softbot identify`, docs/identification.md): run the
identification protocol on a plant (or take the log of one), read the log, fit the controller's
model to it, write the identified calibration.

The fit starts from the controller model the resolver gives (calibration/setup.py
controller_setup: its calibration's E and mesh) and fits the reduced model with every element
(calibration/identify.py identify_log). Every input is checked before the plant starts: an
existing calibration or log is refused without `force`, a bad protocol file stops the workflow
before the run. An interrupted run fits nothing and writes nothing; its log is closed and the
pressures vented (experiment/identification.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from softbot_cli.calibration.identification_log import IDENTIFY
from softbot_cli.errors import UserError

if TYPE_CHECKING:
    from softbot_cli.experiment.identification import IdentifyRunSummary
    from softbot_cli.robot.description import Design

Say = Callable[[str], None]


@dataclass(frozen=True)
class IdentifyOptions:
    """What `softbot identify` is asked to do."""

    plant: str = "virtual"  # virtual | reduced | hardware
    rig: str | None = None  # a hardware rig file, or a virtual-rig file replacing rig-virtual
    modules: int = 1
    robot: Design | None = None  # the robot design (None: the paper's robot of `modules`)
    out: Path | None = None  # the calibration to write (None: default_out)
    force: bool = False  # overwrite `out` and `log`
    log: Path | None = None  # the run's log (None: a new file in logs/)
    from_log: Path | None = None  # fit this identification log; run nothing
    protocol: str = IDENTIFY  # the identification protocol file or shipped name
    calibration: str | None = None  # the calibration the fit starts from (None: the search path)
    mesh: str | None = None  # the simulated plant's mesh (None: the rig file's)
    model_mesh: str | None = None  # the fitted model's mesh (None: its calibration's)
    seed: int = 0  # the tracker noise's
    progress: bool = True  # the run's progress line on stderr
    command: tuple[str, ...] = ()  # recorded in the log's /meta and the calibration's provenance


@dataclass(frozen=True)
class IdentifyOutcome:
    """What the workflow did: the calibration written to `path` (`document`; None when the run
    was interrupted and nothing was fitted) and the run (None with `from_log`)."""

    path: Path
    document: dict[str, Any] | None
    run: IdentifyRunSummary | None

    @property
    def interrupted(self) -> bool:
        return self.run is not None and self.run.interrupted

    def summary(self) -> dict[str, Any]:
        """The result as `softbot identify --json` prints it."""
        doc = self.document
        assert doc is not None, "an interrupted identification has no result"
        ident = doc["identification"]
        return {
            "file": str(self.path),
            "log": doc["provenance"]["log"],
            "run_seconds": None if self.run is None else round(self.run.seconds, 1),
            "material": doc["material"],
            "materials": ident["materials"],
            "young_kpa": doc["young_kpa"],
            "pair_gains": doc["pair_gains"],
            "mounting": doc["mounting"],
            "determined": ident["determined"],
            "correlation_young_mean_gain": ident["correlation_young_mean_gain"],
            "residual_rms_mm": ident["residual_rms_mm"],
            "residual_max_mm": ident["residual_max_mm"],
            "sample_scatter_mm": ident["sample_scatter_mm"],
            "actuators": doc["actuators"],
            "holds": ident["holds"],
        }


def default_out(plant: str, n_modules: int, robot: Design | None = None) -> Path:
    """./calibration/rig-<plant>.yaml (two modules: rig-<plant>-2module.yaml; a design other than
    the paper's robot: rig-<plant>-<design>.yaml)."""
    if robot is not None and not robot.is_paper:
        return Path("calibration") / f"rig-{plant}-{robot.name}.yaml"
    return Path("calibration") / (f"rig-{plant}.yaml" if n_modules == 1 else f"rig-{plant}-2module.yaml")


def _same_robot(logged: str | None, n_modules: int, robot: Design | None, log: Path) -> None:
    """An identification log is fitted with the model of the robot it ran (its /meta plant.robot)."""
    from softbot_cli.calibration.store import paper_name

    ran = None if logged in (None, paper_name(n_modules)) else logged
    asked = None if robot is None or robot.is_paper else robot.name
    if ran != asked:
        flag = f"--robot {ran}" if ran else "no --robot"
        raise UserError(
            f"--from-log: {log} ran {ran or 'the paper robot'}, not {asked or 'the paper robot'}; fit it with {flag}"
        )


def _check_protocol(opts: IdentifyOptions) -> None:
    """The protocol's holds give one pressure per actuator of the robot (UserError before the run)."""
    from softbot_cli.experiment.identification import load_identify_protocol

    proto, path = load_identify_protocol(opts.protocol)  # a bad protocol file stops here, before the plant starts
    robot = opts.robot
    if robot is None:
        return
    if opts.modules not in (1, 2):
        raise UserError(
            f"--robot: {robot.name} has {opts.modules} modules; the identification protocol has holds for 1 or 2"
        )
    per_hold = len(proto.holds(opts.modules).holds_kpa[0])
    if robot.geometry.n_actuators != per_hold:
        raise UserError(
            f"--robot: {robot.name} has {robot.geometry.n_actuators} actuators, the identification protocol "
            f"{path} {per_hold} pressures per hold ({'one' if opts.modules == 1 else 'two'}_module"
            f"{'' if opts.modules == 1 else 's'}.holds_kpa)"
        )


def identify_rig(opts: IdentifyOptions, say: Say | None = None) -> IdentifyOutcome:
    """Run → read → fit → write (see the module docstring); `say` gets the fit's progress.
    UserError for a bad input (nothing run, nothing written), RuntimeFault for a plant fault."""
    from softbot_cli.calibration.identification_log import read_identification
    from softbot_cli.calibration.identify import identification_document, identify_log
    from softbot_cli.calibration.setup import controller_setup
    from softbot_cli.calibration.store import write_document

    if opts.log is not None and opts.log.suffix.lower() != ".mcap":
        raise UserError(f"--log: expected a .mcap file name, got {opts.log}")
    run = None
    robot = opts.robot
    if opts.from_log is not None:
        data = read_identification(opts.from_log)
        _same_robot(data.robot, data.n_modules, robot, opts.from_log)
        path = opts.out or default_out(data.plant, data.n_modules, robot)
        _refuse_existing(path, opts.force, "--out")
        start = controller_setup(
            data.n_modules, opts.model_mesh, opts.calibration, controller_model="plain", robot=robot
        )
    else:  # every input checked before the run
        _check_protocol(opts)
        path = opts.out or default_out(opts.plant, opts.modules, robot)
        _refuse_existing(path, opts.force, "--out")
        if opts.log is not None:
            _refuse_existing(opts.log, opts.force, "--log")
        start = controller_setup(opts.modules, opts.model_mesh, opts.calibration, controller_model="plain", robot=robot)
        run = _run(opts)
        if run.interrupted:
            return IdentifyOutcome(path, None, run)
        data = read_identification(run.log)
    result = identify_log(data, start.mesh, start.mechanics.young_kpa, say, robot)
    doc = identification_document(result, list(opts.command))
    write_document(doc, path, force=opts.force)
    return IdentifyOutcome(path, doc, run)


def _refuse_existing(path: Path, force: bool, flag: str) -> None:
    if path.exists() and not force:
        raise UserError(f"{flag}: {path} exists (use --force to overwrite)")


def _run(opts: IdentifyOptions) -> IdentifyRunSummary:
    """The identification run on a new plant of `opts.plant`."""
    from softbot_cli.experiment.identification import IdentifyRunOptions, load_identify_protocol, run_identification
    from softbot_cli.plants import make_plant, rig_file

    load_identify_protocol(opts.protocol)  # a bad protocol file stops here, before the plant starts
    robot = None if opts.robot is None else str(opts.robot.path)
    plant = make_plant(opts.plant, opts.modules, opts.seed, opts.rig, mesh=opts.mesh, robot=robot)
    run_opts = IdentifyRunOptions(
        seed=opts.seed,
        out=opts.log,
        force=opts.force,
        progress=opts.progress,
        protocol_file=opts.protocol,
        command=list(opts.command),
        rig_file=None if (rig := rig_file(opts.plant, opts.rig)) is None else str(rig),
    )
    return run_identification(plant, run_opts)
