"""`softbot build`: mesh the robot and report its size (docs/design.md §4, §19)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from softbot_cli.cli.common import ROBOT_HELP, JsonOpt, emit, robot_and_modules
from softbot_cli.mesh.presets import PRESETS
from softbot_cli.mesh.summary import build_summary


def _human(r: dict[str, Any]) -> str:
    rows = [
        ("mesh", f"{r['mesh']} ({r['source']})"),
        *([("preset", ", ".join(f"{k}={v:g}" for k, v in r["preset"].items()))] if r["preset"] else []),
        *([("robot", r["robot"])] if r.get("robot") else []),
        ("modules", r["modules"]),
        ("nodes", r["nodes"]),
        ("tetrahedra", f"{r['tetrahedra']} ({'10-node quadratic' if r['order'] == 2 else 'linear'})"),
        ("cavities", r["cavities"]),
        ("pairs", r["pairs"]),
        ("frames", r["frames"]),
        ("fibers", r["fibers"]),
        ("fixed nodes", r["fixed_nodes"]),
        ("volume", f"{r['volume_mm3']:.1f} mm³"),
        ("quality", f"{r['quality_min']:.3f} … {r['quality_max']:.3f} (mean ratio, 1 = regular)"),
        ("time", f"{r['seconds']:.3f} s"),
        ("export", r["export"] or "-"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def register(app: typer.Typer) -> None:
    @app.command()
    def build(
        modules: Annotated[
            Optional[int], typer.Option("--modules", help="Number of 55 mm modules (1 or 2; default 1, or --robot's).")
        ] = None,
        robot: Annotated[Optional[str], typer.Option("--robot", help=ROBOT_HELP)] = None,
        mesh: Annotated[
            str,
            typer.Option(
                "--mesh",
                help=f"Mesh preset ({', '.join(PRESETS)}), a preset with overrides (e.g. 'default:dz=1.5', 'coarse:order=2' for quadratic tets), "
                "or a tetrahedral mesh file meshio reads (cavity triangles tagged by cell data 'chamber').",
            ),
        ] = "default",
        export: Annotated[
            Optional[Path],
            typer.Option("--export", help="Write the rest mesh with cavity triangles (VTU for ParaView)."),
        ] = None,
        force: Annotated[bool, typer.Option("--force", help="Let --export replace an existing file.")] = False,
        as_json: bool = JsonOpt,
    ) -> None:
        """Mesh the robot: nodes, tetrahedra, cavities, pairs, frames (and an optional VTU export)."""
        design, n = robot_and_modules(robot, modules)
        summary = build_summary(n, mesh, export, force, design.geometry if design else None)
        if design is not None:
            summary["robot"] = design.name
        emit(summary, as_json, _human)
