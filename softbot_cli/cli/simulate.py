"""`softbot simulate`: one static solve of the full or the reduced model."""

from __future__ import annotations

import sys
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from softbot_cli.cli.common import (
    DEFAULT_REDUCED_KINEMATICS,
    KINEMATICS_HELP,
    ROBOT_HELP,
    ReducedKinematics,
    actuator_count,
    check_number,
    emit,
    parse_pressures,
    robot_and_modules,
)
from softbot_cli.errors import UserError


class Model(str, Enum):
    full = "full"
    reduced = "reduced"


class Material(str, Enum):
    linear = "linear"
    neohookean = "neohookean"


def register(app: typer.Typer) -> None:
    @app.command()
    def simulate(
        pressure: Annotated[
            str,
            typer.Option(
                "--pressure",
                "-p",
                help="kPa per pair (actuator), comma-separated (3 per module; --robot: its actuators).",
            ),
        ],
        modules: Annotated[
            Optional[int], typer.Option("--modules", min=1, max=2, help="1 or 2 modules (default 1, or --robot's).")
        ] = None,
        robot: Annotated[Optional[str], typer.Option("--robot", help=ROBOT_HELP)] = None,
        model: Annotated[Model, typer.Option("--model", help="full FEM or beam-reduced FEM.")] = Model.full,
        young: Annotated[
            Optional[float], typer.Option("--young", help="Young's modulus, kPa (full: 100; reduced: calibration).")
        ] = None,
        material: Annotated[Material, typer.Option("--material")] = Material.linear,
        mesh: Annotated[
            Optional[str],
            typer.Option(
                "--mesh",
                help="Preset (coarse, medium, default, fine), preset spec or mesh file (default: 'default' for the full model, the calibration's mesh for the reduced one).",
            ),
        ] = None,
        frames: Annotated[
            Optional[float], typer.Option("--frames", help="Reduced model: frame spacing, mm (default 5).")
        ] = None,
        reduced_kinematics: Annotated[
            ReducedKinematics, typer.Option("--reduced-kinematics", help=KINEMATICS_HELP)
        ] = DEFAULT_REDUCED_KINEMATICS,
        no_gravity: Annotated[bool, typer.Option("--no-gravity", help="Switch gravity off.")] = False,
        max_pressure: Annotated[float, typer.Option("--max-pressure", help="Pressure limit, kPa.")] = 250.0,
        solver: Annotated[
            str, typer.Option("--solver", help="Full model linear solver: auto, superlu, superlu-colamd, pardiso.")
        ] = "auto",
        export: Annotated[Optional[Path], typer.Option("--export", help="Write the deformed mesh (VTU).")] = None,
        force: Annotated[bool, typer.Option("--force", help="Let --export replace an existing file.")] = False,
        calibration: Annotated[
            Optional[str],
            typer.Option("--calibration", help="Reduced model: calibration file (default: the search path, README)."),
        ] = None,
        as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
        quiet: Annotated[
            bool, typer.Option("--quiet", help="No progress lines (one per load step) on stderr.")
        ] = False,
    ) -> None:
        """Solve the static equilibrium for the given chamber pressures and print the tip."""
        from softbot_cli.calibration.setup import model_setup
        from softbot_cli.control.qp import REGULATOR_MAX_KPA
        from softbot_cli.experiment.static import solve_static
        from softbot_cli.numerics import linsolve
        from softbot_cli.outputs import check_output_file

        check_number(max_pressure, "--max-pressure", 0.0, REGULATOR_MAX_KPA)
        design, n_modules = robot_and_modules(robot, modules)
        p = parse_pressures(pressure, actuator_count(design, n_modules), max_pressure)
        if young is not None and not (0 < young <= 1e6):
            raise UserError(f"--young: must be a positive number of kPa (at most 1e6), got {young}")
        if frames is not None and reduced_kinematics is ReducedKinematics.sections:
            raise UserError("--frames: the deformable-section model has a frame at every mesh layer")
        if frames is not None and model is Model.full:
            raise UserError("--frames applies to --model reduced only")
        if frames is not None and not (0.5 <= frames <= 55.0):
            raise UserError(f"--frames: spacing must be in 0.5 … 55 mm, got {frames}")
        try:
            solver_name = linsolve.resolve(solver)
        except ValueError as e:
            raise UserError(f"--solver: {e}") from None
        if export is not None and export.suffix.lower() != ".vtu":
            raise UserError(f"--export: expected a .vtu file name, got {export}")
        if export is not None:
            check_output_file(export, "--export", force=force, create_folders=False)
        setup = model_setup(
            model.value,
            n_modules,
            young,
            material.value,
            not no_gravity,
            mesh,
            calibration,
            frame_spacing=frames,
            kinematics=reduced_kinematics.value,
            robot=design,
        )
        progress = None if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
        out = solve_static(setup, p, solver_name, export, progress, force)
        if design is not None:
            out["robot"] = design.name
        emit(out, as_json, _human)


def _human(r: dict) -> str:
    robot = f"robot {r['robot']}, " if r.get("robot") else ""
    lines = [
        f"{r['model']} model, {robot}{r['modules']} module(s), {r['material']}, E = {r['young_kpa']:.4g} kPa ({r['young_source']})",
        f"pressures [kPa]: {', '.join(f'{v:g}' for v in r['pressure_kpa'])}",
        f"tip [mm]:    {r['tip'][0]:9.4f} {r['tip'][1]:9.4f} {r['tip'][2]:9.4f}",
    ]
    if "middle" in r:
        lines.append(f"middle [mm]: {r['middle'][0]:9.4f} {r['middle'][1]:9.4f} {r['middle'][2]:9.4f}")
    lines.append(
        f"Newton: {r['iterations']} iterations, residual {r['residual']:.2e} (tol {r['tolerance']:.2e}), {r['seconds']:.2f} s"
    )
    if r["inverted_points"]:
        lines.append(
            f"warning: {r['inverted_points']} integration points inverted (min det F = {r['min_det_F']:.3g}): "
            "the mesh does not resolve this deformation"
        )
    if "export" in r:
        lines.append(f"deformed mesh: {r['export']}")
    return "\n".join(lines)
