"""`softbot identify`: run the identification protocol on a plant, fit the controller's model to the
log, write an identified calibration (docs/identification.md)."""

from __future__ import annotations

import sys
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from softbot_cli.cli.common import ROBOT_HELP, emit, robot_and_modules


class PlantKind(str, Enum):
    virtual = "virtual"
    reduced = "reduced"
    hardware = "hardware"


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
        modules: Annotated[
            Optional[int], typer.Option("--modules", min=1, max=2, help="1 or 2 modules (default 1, or --robot's).")
        ] = None,
        robot: Annotated[Optional[str], typer.Option("--robot", help=ROBOT_HELP)] = None,
        out: Annotated[
            Optional[Path],
            typer.Option(
                "--out",
                help="Calibration file to write (default calibration/rig-<plant>.yaml; --robot DESIGN: rig-<plant>-<design>.yaml).",
            ),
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
        from softbot_cli.campaigns.identify import IdentifyOptions, identify_rig
        from softbot_cli.campaigns.parallel import stderr_say
        from softbot_cli.cli.common import check_seed
        from softbot_cli.outputs import check_output_file
        from softbot_cli.signals import interrupt_exit_code

        check_seed(seed)  # every value and output checked before minutes of running and fitting
        design, n_modules = robot_and_modules(robot, modules)
        for given, option, suffixes in ((out, "--out", (".yaml", ".yml")), (log, "--log", (".mcap",))):
            if given is not None:
                check_output_file(given, option, force=force, suffixes=suffixes)
        quiet = as_json or no_progress
        opts = IdentifyOptions(
            plant=plant.value,
            rig=rig,
            modules=n_modules,
            robot=design,
            out=out,
            force=force,
            log=log,
            from_log=from_log,
            protocol=config,
            calibration=calibration,
            mesh=mesh,
            model_mesh=model_mesh,
            seed=seed,
            progress=not quiet,
            command=tuple(sys.argv),
        )
        outcome = identify_rig(opts, None if quiet else stderr_say)
        if outcome.interrupted:
            assert outcome.run is not None
            typer.echo(
                f"softbot: interrupted; log {outcome.run.log} closed, pressures vented, nothing fitted", err=True
            )
            raise SystemExit(interrupt_exit_code())
        emit(outcome.summary(), as_json, _human)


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
