"""`softbot workspace`: the region the controller's model can reach, at a height or as a stack of
heights, to pick a path that fits."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from softbot_cli.cli.common import ROBOT_HELP, actuator_count, emit, robot_and_modules


def register(app: typer.Typer) -> None:
    @app.command()
    def workspace(
        modules: Annotated[
            Optional[int],
            typer.Option("--modules", help="Modules of the paper's robot (1 or 2; default 1, or --robot's)."),
        ] = None,
        robot: Annotated[Optional[str], typer.Option("--robot", help=ROBOT_HELP)] = None,
        z: Annotated[
            Optional[float],
            typer.Option("--z", help="Height of the slice, mm (default: slices from the rest height up)."),
        ] = None,
        rays: Annotated[int, typer.Option("--rays", help="Directions from the axis per slice.")] = 24,
        plot: Annotated[Optional[Path], typer.Option("--plot", help="Figure file (.png, .svg, .pdf).")] = None,
        calibration: Annotated[
            Optional[str], typer.Option("--calibration", help="Calibration of the controller's model.")
        ] = None,
        model_mesh: Annotated[
            Optional[str],
            typer.Option("--model-mesh", help="Mesh of the controller's model (default: the mesh of its calibration)."),
        ] = None,
        as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
    ) -> None:
        """The controller model's reachable region: per direction, the radii where it starts and ends."""
        from dataclasses import asdict

        from softbot_cli.cli.common import check_number
        from softbot_cli.errors import UserError
        from softbot_cli.experiment.protocol import default_controller
        from softbot_cli.experiment.reachability import axis_range, workspace_slice
        from softbot_cli.experiment.runner import controller_model

        design, modules = robot_and_modules(robot, modules)
        if design is None and modules not in (1, 2):
            raise UserError(f"--modules: must be 1 or 2, got {modules}")
        check_number(z, "--z", -1000.0, 1000.0)
        check_number(rays, "--rays", 4, 360)
        if plot is not None and plot.suffix.lower() not in (".png", ".svg", ".pdf"):
            raise UserError(f"--plot: expected a .png, .svg or .pdf file name, got {plot}")
        if plot is not None:  # writable before the slices are computed (a figure file is replaced)
            from softbot_cli.outputs import check_output_file

            check_output_file(plot, "--plot", force=True, create_folders=True)
        qp = default_controller("exp2" if modules == 1 else "exp3").qp  # Exp 3's QP for every longer robot
        model, _ = controller_model(modules, model_mesh, calibration, "hyper", robot=design)
        n_pairs = actuator_count(design, modules)
        low, high = axis_range(model, qp, n_pairs)
        heights = [z] if z is not None else [low + (high - low) * k / 4 for k in range(5)]
        slices = [asdict(workspace_slice(model, h, qp, n_pairs, rays=rays)) for h in heights]
        result: dict[str, Any] = {
            "modules": modules,
            **({} if design is None else {"robot": design.name}),
            "axis_z_mm": [low, high],
            "slices": slices,
        }
        if plot is not None:
            from softbot_cli.reporting.workspace import workspace_figure

            plot.parent.mkdir(parents=True, exist_ok=True)
            workspace_figure(result, plot)
            result["plot"] = str(plot)
        emit(result, as_json, _human)


def _human(r: dict[str, Any]) -> str:
    import math

    lines = [f"robot: {r['robot']}"] if r.get("robot") else []
    lines += [
        f"axis: tip from z = {r['axis_z_mm'][0]:.1f} (no pressure) to {r['axis_z_mm'][1]:.1f} mm (all pairs at p_max)"
    ]
    for sl in r["slices"]:
        outer = [v for v in sl["r_outer_mm"] if not math.isnan(v)]
        inner = [v for v in sl["r_inner_mm"] if not math.isnan(v)]
        if not outer:
            lines.append(f"z = {sl['z']:.1f} mm: nothing reachable")
            continue
        lines.append(
            f"z = {sl['z']:.1f} mm: reachable out to {min(outer):.1f}–{max(outer):.1f} mm from the axis"
            + (f", from {min(inner):.1f}–{max(inner):.1f} mm" if max(inner) > 0 else "")
            + f" ({len(outer)} of {len(sl['angle_deg'])} directions)"
        )
    if r.get("plot"):
        lines.append(f"figure: {r['plot']}")
    return "\n".join(lines)
