"""`softbot calibrate`: fit the reduced model's Young's modulus (to the full FEM, or to a logged run)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from softbot_cli.cli.common import (
    DEFAULT_REDUCED_KINEMATICS,
    KINEMATICS_HELP,
    ROBOT_HELP,
    ReducedKinematics,
    emit,
    robot_and_modules,
)
from softbot_cli.mesh.presets import EXPERIMENT_MESH


def register(app: typer.Typer) -> None:
    @app.command()
    def calibrate(
        modules: Annotated[
            Optional[int],
            typer.Option(
                "--modules",
                min=1,
                max=2,
                help="1 or 2 modules (default 1, or --robot's; ignored with a log: read from it).",
            ),
        ] = None,
        robot: Annotated[Optional[str], typer.Option("--robot", help=ROBOT_HELP)] = None,
        against: Annotated[
            str, typer.Option("--against", help="'full' (the full FEM, E = 100 kPa) or a run log LOG.mcap.")
        ] = "full",
        out: Annotated[
            Optional[Path],
            typer.Option(
                "--out",
                help="Calibration file to write (default calibration/reduced-<n>module.yaml, with --reduced-kinematics sections reduced-sections-<n>module.yaml; --robot DESIGN: calibration/<design>-<kinematics>.yaml; when --against full; an existing file is kept unless --force).",
            ),
        ] = None,
        mesh: Annotated[
            str, typer.Option("--mesh", help="Mesh preset or file (default: medium, the experiments' mesh).")
        ] = EXPERIMENT_MESH,
        frames: Annotated[
            Optional[float], typer.Option("--frames", help="Frame spacing of the reduced model, mm (default 5).")
        ] = None,
        young0: Annotated[Optional[float], typer.Option("--young0", help="Starting E, kPa.")] = None,
        reduced_kinematics: Annotated[
            ReducedKinematics, typer.Option("--reduced-kinematics", help=KINEMATICS_HELP)
        ] = DEFAULT_REDUCED_KINEMATICS,
        tol: Annotated[float, typer.Option("--tol", help="Stop when the relative change of E is below this.")] = 1e-6,
        force: Annotated[bool, typer.Option("--force", help="Replace the calibration file if it exists.")] = False,
        as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
    ) -> None:
        """Gradient-based (Gauss–Newton, implicit derivative) fit of E; prints tip errors before and after."""
        import sys

        from softbot_cli.calibration.fit import calibrate_against_full, calibrate_against_log, write_calibration
        from softbot_cli.cli.common import check_number
        from softbot_cli.errors import UserError
        from softbot_cli.outputs import check_output_file
        from softbot_cli.resources import user_calibration_path

        if not (0 < tol < 1e-1):
            raise UserError(f"--tol: must be in (0, 0.1), got {tol}")
        check_number(young0, "--young0", 1e-3, 1e6)
        if frames is not None and not (0.5 <= frames <= 55.0):
            raise UserError(f"--frames: spacing must be in 0.5 … 55 mm, got {frames}")
        kinematics = reduced_kinematics.value
        if kinematics == "sections" and frames is not None:
            raise UserError("--frames: the deformable-section model has a frame at every mesh layer")
        design, n_modules = robot_and_modules(robot, modules)
        own = design is not None and not design.is_paper  # a design with calibrations of its own
        log = None
        if against != "full":
            log = Path(against)
            if not log.is_file():
                raise UserError(f"--against: {against}: neither 'full' nor an existing log file")
            if own:
                raise UserError("--robot: a calibration against a log is made for the paper's robot only")
        path = (
            out
            if out is not None or log is not None
            else user_calibration_path(n_modules, kinematics, design.name if own and design else None)
        )
        if path is not None:  # before the fit: a path that cannot be written fails now, not after it
            check_output_file(
                Path(path),
                "--out" if out is not None else "calibration file",
                force=force,
                create_folders=out is None,  # the default ./calibration/ is created; a named folder must exist
                suffixes=(".yaml", ".yml"),
            )
        say = None if as_json else (lambda msg: print(msg, file=sys.stderr, flush=True))
        if log is None:
            result, settings = calibrate_against_full(
                n_modules,
                mesh,
                frames,
                young0 or (design.spec.material.young_kpa if own and design else 100.0),
                tol,
                say,
                kinematics,
                design,
            )
        else:
            result, settings = calibrate_against_log(log, mesh, young0, tol=tol, progress=say, kinematics=kinematics)
        if path is not None:
            write_calibration(result, Path(path), settings, force=force)
        payload = {
            "young_kpa": result.young_kpa,
            "initial_young_kpa": result.initial_young_kpa,
            "iterations": result.iterations,
            "converged": result.converged,
            "errors_before_mm": result.errors_before_mm,
            "errors_after_mm": result.errors_after_mm,
            "file": str(path) if path else None,
            "settings": settings,
        }
        emit(payload, as_json, _human)
        if not result.converged:
            raise SystemExit(1)


def _human(r: dict) -> str:
    lines = [
        f"calibrated E = {r['young_kpa']:.3f} kPa (from {r['initial_young_kpa']:g} kPa, {r['iterations']} iterations"
        + ("" if r["converged"] else ", NOT converged")
        + ")",
        f"{'case':<32}{'before [mm]':>12}{'after [mm]':>12}",
    ]
    for k in r["errors_after_mm"]:
        lines.append(f"{k:<32}{r['errors_before_mm'][k]:12.3f}{r['errors_after_mm'][k]:12.3f}")
    if r["file"]:
        lines.append(f"written: {r['file']}")
    return "\n".join(lines)
