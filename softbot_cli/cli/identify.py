"""`softbot identify`: run the identification protocol on a plant, fit the controller's model to the
log, write an identified calibration (docs/identification.md)."""

from __future__ import annotations

import sys
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from softbot_cli.cli.common import emit


class PlantKind(str, Enum):
    virtual = "virtual"
    reduced = "reduced"
    hardware = "hardware"


def default_out(plant: str, n_modules: int) -> Path:
    """./calibration/rig-<plant>.yaml (two modules: rig-<plant>-2module.yaml)."""
    return Path("calibration") / (f"rig-{plant}.yaml" if n_modules == 1 else f"rig-{plant}-2module.yaml")


def register(app: typer.Typer) -> None:
    @app.command()
    def identify(
        plant: Annotated[
            PlantKind, typer.Option("--plant", help="virtual (full FEM robot), reduced (fast), hardware (real rig).")
        ] = PlantKind.virtual,
        rig: Annotated[
            Optional[str],
            typer.Option("--rig", help="Rig file: a hardware rig, or a virtual-rig file replacing rig-virtual."),
        ] = None,
        modules: Annotated[int, typer.Option("--modules", min=1, max=2, help="1 or 2 modules.")] = 1,
        out: Annotated[
            Optional[Path],
            typer.Option("--out", help="Calibration file to write (default calibration/rig-<plant>.yaml)."),
        ] = None,
        force: Annotated[bool, typer.Option("--force", help="Overwrite --out and --log if they exist.")] = False,
        log: Annotated[
            Optional[Path], typer.Option("--log", help="Log of the run (default: a new file in logs/).")
        ] = None,
        from_log: Annotated[
            Optional[Path], typer.Option("--from-log", help="Fit an existing identification log; run nothing.")
        ] = None,
        config: Annotated[
            str, typer.Option("--config", help="Identification protocol file or shipped name.")
        ] = "identify",
        calibration: Annotated[
            Optional[str],
            typer.Option(
                "--calibration", help="Calibration the fit starts from (its E and mesh; default: the search path)."
            ),
        ] = None,
        mesh: Annotated[
            Optional[str], typer.Option("--mesh", help="Mesh of the simulated plant (default: the rig file's).")
        ] = None,
        model_mesh: Annotated[
            Optional[str],
            typer.Option("--model-mesh", help="Mesh of the fitted reduced model (default: its calibration's)."),
        ] = None,
        seed: Annotated[int, typer.Option("--seed", help="Seed of the tracker noise.")] = 0,
        no_progress: Annotated[bool, typer.Option("--no-progress", help="No progress on stderr.")] = False,
        as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
    ) -> None:
        """Identify the rig: static holds and pressure steps, then fit E, pair gains, mounting,
        material and actuator dynamics; writes a calibration for `softbot run --calibration`."""
        from softbot_cli.calibration.identification_log import read_identification
        from softbot_cli.calibration.identify import identification_document, identify_log
        from softbot_cli.calibration.setup import model_setup
        from softbot_cli.calibration.store import write_document
        from softbot_cli.errors import UserError

        say = None if (as_json or no_progress) else (lambda msg: print(msg, file=sys.stderr, flush=True))
        if log is not None and log.suffix.lower() != ".mcap":
            raise UserError(f"--log: expected a .mcap file name, got {log}")
        run = None
        if from_log is not None:
            data = read_identification(from_log)
            path = out or default_out(data.plant, data.n_modules)
            _refuse_existing(path, force, "--out")
            start = model_setup("reduced", data.n_modules, mesh=model_mesh, calibration=calibration)
        else:  # every input checked before the run
            path = out or default_out(plant.value, modules)
            _refuse_existing(path, force, "--out")
            if log is not None:
                _refuse_existing(log, force, "--log")
            start = model_setup("reduced", modules, mesh=model_mesh, calibration=calibration)
            run = _run(plant.value, modules, seed, rig, mesh, log, force, config, not (as_json or no_progress))
            if run.interrupted:
                typer.echo(f"softbot: interrupted; log {run.log} closed, pressures vented, nothing fitted", err=True)
                raise SystemExit(130)
            data = read_identification(run.log)
        result = identify_log(data, start.mesh, start.mechanics.young_kpa, say)
        doc = identification_document(result, list(sys.argv))
        write_document(doc, path, force=force)
        emit(_payload(doc, path, run), as_json, _human)


def _refuse_existing(path: Path, force: bool, flag: str) -> None:
    from softbot_cli.errors import UserError

    if path.exists() and not force:
        raise UserError(f"{flag}: {path} exists (use --force to overwrite)")


def _run(
    kind: str,
    modules: int,
    seed: int,
    rig: str | None,
    mesh: str | None,
    log: Path | None,
    force: bool,
    config: str,
    progress: bool,
) -> Any:
    from softbot_cli.experiment.identification import IdentifyRunOptions, load_identify_protocol, run_identification
    from softbot_cli.plants import make_plant

    load_identify_protocol(config)  # a bad protocol file stops here, before the plant starts
    plant = make_plant(kind, modules, seed, rig, mesh=mesh)
    opts = IdentifyRunOptions(seed=seed, out=log, force=force, progress=progress, protocol_file=config)
    return run_identification(plant, opts)


def _payload(doc: dict[str, Any], path: Path, run: Any) -> dict[str, Any]:
    ident = doc["identification"]
    return {
        "file": str(path),
        "log": doc["provenance"]["log"],
        "run_seconds": None if run is None else round(run.seconds, 1),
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


def _human(r: dict[str, Any]) -> str:
    lines = []
    if r["run_seconds"] is not None:
        lines.append(f"identification run: {r['log']} ({r['run_seconds']:.0f} s)")
    mats = ", ".join(f"{m} {v['residual_rms_mm']:.3f} mm" for m, v in r["materials"].items())
    lines.append(f"material: {r['material']} (rms residual per hold: {mats})")
    lines.append(f"{'parameter':<28}{'value':>12}{'std':>10}")
    for k, v in r["determined"].items():
        lines.append(f"{k:<28}{v['value']:12.4f}{v['std']:10.4f}")
    lines.append(
        f"corr(E, mean gain) = {r['correlation_young_mean_gain']:.3f}; residual rms {r['residual_rms_mm']:.3f} mm, "
        f"max {r['residual_max_mm']:.3f} mm; sample scatter {r['sample_scatter_mm']:.3f} mm"
    )
    a = r["actuators"]
    for k, (tau, d, res) in enumerate(zip(a["tau_s"], a["dead_time_s"], a["residual_rms_kpa"])):
        lines.append(f"channel {k}: tau {tau:.4f} s, dead time {d:.4f} s, residual {res:.3f} kPa")
    lines.append(f"written: {r['file']}")
    return "\n".join(lines)
