"""`softbot export-vtk LOG --out DIR`: a run log's 3D scene as a ParaView time series (.vtu per step, one .pvd)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from softbot_cli.cli.common import emit


def register(app: typer.Typer) -> None:
    @app.command("export-vtk")
    def export_vtk(
        log: Annotated[Path, typer.Argument(help="Run log (.mcap).", show_default=False)],
        out: Annotated[Path, typer.Option("--out", help="Output folder (created).", show_default=False)],
        force: Annotated[
            bool, typer.Option("--force", help="Overwrite an earlier export of this log in --out.")
        ] = False,
        as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
    ) -> None:
        """Backbones and tip points of every control step as .vtu files and a .pvd time series for ParaView."""
        from softbot_cli.reporting.vtk import export_vtk as export

        result = export(log, out, force=force)
        for warning in result.warnings:
            typer.echo(f"softbot: warning: {warning}", err=True)
        emit(
            {"pvd": str(result.pvd), "steps": result.steps, "warnings": result.warnings},
            as_json,
            lambda r: f"{r['steps']} steps: {r['pvd']} (open it in ParaView)",
        )
